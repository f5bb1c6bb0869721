"""The application layer: the ``surg-envs`` CLI, the throughput bench and the paper reproductions. The only floor of
the suite that imports ``baselines`` (the controllers) and ``agents`` (RL training)."""
