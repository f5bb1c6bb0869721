"""Sensor models on top of MuJoCo sensors: noise, bias, saturation (F/T), cameras, laser spots."""
