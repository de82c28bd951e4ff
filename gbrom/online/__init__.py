"""Online use of a parametric h-ROM: the stepping session with changing inputs and the compiled C core."""
