"""Online use of a parametric h-ROM: the stepping session with changing inputs (NumPy or compiled engine)."""
