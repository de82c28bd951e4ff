"""Finite differences of the film equations: grid operators and the terms of eq. (5) as objects."""
