"""The sequential engine: observations switched and added by low-rank updates of the factorized system."""
