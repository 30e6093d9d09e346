"""Readers and writers: state files (validated as untrusted input), the problem as arrays, Gama input, outputs and the report."""
