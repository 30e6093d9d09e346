"""The reduced camera system: point elimination (Schur complement), its structure, the block factorization and selected inverse."""
