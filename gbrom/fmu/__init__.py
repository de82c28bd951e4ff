"""The FMU stack: the one table of FMU variables, the co-simulation backend, building and running FMUs."""
