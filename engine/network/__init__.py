"""Adjustment of geodetic networks without photos."""
