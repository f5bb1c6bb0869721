"""Golden rollouts: the recorded behaviour of every frozen env id, and the code that records and replays it.

A golden file holds, for each (policy, seed), the observations, rewards, termination flags and the scalar
``info`` entries of a seeded rollout (``STEPS`` control steps, with a seeded reset whenever an episode ends).
``tests/test_golden.py`` replays them and compares flags exactly and numbers to a tolerance far below any
behaviour change (``GOLDEN_RTOL`` of each value plus ``GOLDEN_RANGE_TOL`` of the array's largest magnitude, plus a
floor for quantities that are solver round-off by nature, ``GOLDEN_ABS_FLOOR``). Bit-for-bit comparison does not
survive dependency upgrades: measured, MuJoCo 4.0.1 -> 4.1.0 and a NumPy upgrade move observations by up to ~1e-7
(a float32 ulp), rewards by 1 ulp and contact forces of ~1e-4 N by ~1e-9 N; the trocar closure error, itself
solver noise at ~1e-9 m, changes entirely. A behaviour change of an env (a gain, a limit, a model parameter)
moves them by orders of magnitude more (``test_golden_tolerance_catches_a_behaviour_change``).
A deliberate change of an env's behaviour gets a new ``-vN``
id and a new golden file; the old file is never re-recorded.

Record (only for a new id): ``python -m tests.golden SurgEnvs/Name-vN``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

DATA = Path(__file__).parent / "data"
STEPS = 300
SEEDS = (0, 1, 2)
#: the policies recorded per env id: zero, random and the paper's reference controller
POLICIES = {
    "SurgEnvs/TrocarTeleop-v0": ("zero", "random", "hybrid_ls"),
    "SurgEnvs/TrocarTeleop-v1": ("zero", "random", "hybrid_ls"),
    "SurgEnvs/BeatingHeart-v0": ("zero", "random", "duindam_sastry"),
    "SurgEnvs/CleaningSuction-v0": ("zero", "random", "sweep_and_suction"),
    "SurgEnvs/CleaningSuction-v1": ("zero", "random", "sweep_and_suction"),
    "SurgEnvs/BeatingHeart-v1": ("zero", "random", "duindam_sastry"),
    "SurgEnvs/VesselClamping-v0": ("zero", "random", "visual_servo_staged"),
    "SurgEnvs/BeatingHeart-v2": ("zero", "random", "duindam_sastry"),
    "SurgEnvs/BeatingHeart-v3": ("zero", "random", "duindam_sastry"),
    "SurgEnvs/VesselClamping-v1": ("zero", "random", "visual_servo_staged"),
    "SurgEnvs/VesselClamping-v2": ("zero", "random", "visual_servo_staged"),
    "SurgEnvs/CleaningSuction-v2": ("zero", "random", "sweep_and_suction"),
}
#: policy parameters a recorded id needs to replay its reference exactly (the parameters' defaults changed later)
#: (the trust gate's noise floor, hysteresis and respiratory basis size of issue 14 came after v0-v2 were recorded;
#: their first 300 steps are feedback alone either way, so these only pin what the defaults were)
_HEART_GATE_V1 = {"noise_floor": False, "keep_ratio": 0.8, "n_basis_d": None, "rotation_gate": False}
POLICY_KWARGS = {
    ("SurgEnvs/BeatingHeart-v0", "duindam_sastry"): {"robust": False, "n_basis_d": None, "rotation_gate": False},
    ("SurgEnvs/BeatingHeart-v1", "duindam_sastry"): _HEART_GATE_V1,
    ("SurgEnvs/BeatingHeart-v2", "duindam_sastry"): _HEART_GATE_V1,
    ("SurgEnvs/CleaningSuction-v0", "sweep_and_suction"): {"aim": "centre"},
    ("SurgEnvs/VesselClamping-v0", "visual_servo_staged"): {"hold_when_closed": False},
}


GOLDEN_RTOL = 1e-6
GOLDEN_RANGE_TOL = 1e-4
#: absolute floors (SI units) for recorded quantities that are round-off by nature
GOLDEN_ABS_FLOOR = {"info.closure_error_m": 1e-7}


def golden_path(env_id: str) -> Path:
    return DATA / ("golden_" + env_id.replace("/", "_").replace("-", "_") + ".npz")


def rollout(env_id: str, policy_name: str, seed: int, steps: int = STEPS) -> dict[str, np.ndarray]:
    """Run ``steps`` control steps; return arrays keyed ``obs``, ``reward``, ``terminated``, ``truncated`` and
    ``info.<key>`` for every scalar (number or bool) info entry."""
    import surg_envs  # noqa: F401
    from baselines.registry import make_policy

    env = gym.make(env_id)
    try:
        policy = make_policy(policy_name, env_id, env.observation_space, env.action_space,
                             env.unwrapped.policy_params(), **POLICY_KWARGS.get((env_id, policy_name), {}))
        obs, info = env.reset(seed=seed)
        policy.reset(seed=seed)
        rec: dict[str, list] = {"obs": [obs], "reward": [], "terminated": [], "truncated": []}
        infos: list[dict] = [info]
        episode = 0
        for _ in range(steps):
            obs, reward, terminated, truncated, info = env.step(policy.act(obs))
            rec["obs"].append(obs)
            rec["reward"].append(reward)
            rec["terminated"].append(terminated)
            rec["truncated"].append(truncated)
            infos.append(info)
            if terminated or truncated:
                episode += 1
                obs, info = env.reset(seed=seed + 1000 * episode)
                policy.reset(seed=seed + 1000 * episode)
                rec["obs"].append(obs)
                infos.append(info)
        out = {k: np.asarray(v) for k, v in rec.items()}
        keys = sorted({k for i in infos for k, v in i.items() if isinstance(v, (bool, int, float, np.number))})
        for k in keys:
            out["info." + k] = np.asarray([float(i.get(k, np.nan)) for i in infos])
        return out
    finally:
        env.close()


def record(env_id: str) -> Path:
    import mujoco

    arrays = {"meta/mujoco_version": np.asarray(mujoco.__version__)}
    for name in POLICIES[env_id]:
        for seed in SEEDS:
            for k, v in rollout(env_id, name, seed).items():
                arrays[f"{name}/{seed}/{k}"] = v
    path = golden_path(env_id)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)
    return path


if __name__ == "__main__":
    for env_id in sys.argv[1:]:
        print(record(env_id))
