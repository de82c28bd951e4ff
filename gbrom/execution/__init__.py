"""The executor seam (serial, processes, Dask), progress reports and import closures of sources (cache keys)."""
