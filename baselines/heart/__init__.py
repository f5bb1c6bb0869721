"""Reference controllers of the beating-heart family (Duindam & Sastry): motion estimator, synchronizing controller, policies."""
