"""Reference controllers of CleaningSuction-v0 and -v1."""
