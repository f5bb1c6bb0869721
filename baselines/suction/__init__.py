"""Reference controllers of CleaningSuction-v0."""
