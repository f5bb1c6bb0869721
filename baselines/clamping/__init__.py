"""Reference controllers of the vessel-clamping task (Krupa et al., Sec. 2): image-Jacobian identification
(Eq. 8), staged and direct visual servoing (Eq. 9), laser-spot extraction from images. Pure NumPy / OpenCV,
independent of any env."""
