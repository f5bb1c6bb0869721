"""Simulated sensors that are pure functions of geometry (no MuJoCo state): laser-pointer image features."""
