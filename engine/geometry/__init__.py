"""Frames, rotations and the observation equations with their Jacobians; approximations by intersection and resection."""
