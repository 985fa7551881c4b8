"""Quasi-2D DEM of the SGI scene."""
