"""gbrom: parametric hyper-reduced order model of a rigid rotor on two herringbone-grooved gas bearings."""

__version__ = "0.1.0"
