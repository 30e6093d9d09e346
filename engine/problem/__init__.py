"""The problem: input tables validated into typed arrays in the block frame, the observation keys, the estimates."""
