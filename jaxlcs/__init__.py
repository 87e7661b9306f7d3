"""jaxlcs: neural learning classifier systems (spiking and MLP N-XCSF, TCS) in JAX."""
