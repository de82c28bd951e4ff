"""The dynamical-system contract shared by FOM and h-ROM, the full-order model, the transient driver, results."""
