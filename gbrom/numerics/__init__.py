"""Time integration (BDF/NDF with a mass matrix), damped Newton and the BLAS thread policy."""
