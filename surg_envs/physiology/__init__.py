"""Physiological signals: heart-surface motion (SE(3)), breathing and heartbeat timing, ECG, recordings."""
