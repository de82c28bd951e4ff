"""Narrow-groove-theory coefficient functions, clearance and eccentricity maps, the rigid rotor."""
