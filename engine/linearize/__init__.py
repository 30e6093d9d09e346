"""Linearization of all observations and the normal equations by blocks."""
