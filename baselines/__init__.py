"""Reference controllers as policies (NumPy only)."""
