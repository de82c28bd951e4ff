"""rom stage."""
