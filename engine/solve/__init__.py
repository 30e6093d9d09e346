"""The Gauss-Newton solver, the datum check, divergence diagnostics and the result record."""
