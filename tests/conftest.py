import os

# headless rendering: must be set before mujoco is first imported
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import gymnasium as gym  # noqa: E402
import pytest  # noqa: E402

import surg_envs  # noqa: E402,F401


@pytest.fixture
def make():
    """Make envs and close them at the end of the test."""
    envs = []

    def _make(env_id, **kwargs):
        env = gym.make(env_id, **kwargs)
        envs.append(env)
        return env

    yield _make
    for env in envs:
        env.close()
