"""parametric stage."""
