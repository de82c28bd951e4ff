"""fmu stage."""
