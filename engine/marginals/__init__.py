"""Covariances from the factorized system: marginals of points and photos, full and relative covariances."""
