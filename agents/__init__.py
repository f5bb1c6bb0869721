"""Learned agents (Stable-Baselines3); importing this package needs the ``rl`` extra."""
