"""A reduced-order model of the intruder (docs/ROM.md): a rigid disk under resistive stresses
fitted to the project's own DEM, about a thousand times faster than real time."""
