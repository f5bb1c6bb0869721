"""Training wall time through the native vector env's SB3 adapter against SB3's DummyVecEnv and SubprocVecEnv, with
the env's share of it (time inside ``step_wait``/``reset``) and SB3's own (policy, buffers, updates).

``python -m agents.vec_training_compare --env SurgEnvs/TrocarTeleop-v1 --n-envs 8 --ppo-steps 16384 --sac-steps 3000``
prints a table and writes JSON (``--json``). Short budgets: the per-step costs, not the learning, are compared.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper


class EnvTimer(VecEnvWrapper):
    """Accumulates the wall time spent in the wrapped VecEnv's ``reset`` and ``step_wait`` (for SubprocVecEnv
    that includes waiting on the workers and the pipes)."""

    def __init__(self, venv):
        super().__init__(venv)
        self.env_time_s = 0.0

    def reset(self):
        t0 = time.perf_counter()
        obs = self.venv.reset()
        self.env_time_s += time.perf_counter() - t0
        return obs

    def step_async(self, actions):
        t0 = time.perf_counter()
        self.venv.step_async(actions)
        self.env_time_s += time.perf_counter() - t0

    def step_wait(self):
        t0 = time.perf_counter()
        out = self.venv.step_wait()
        self.env_time_s += time.perf_counter() - t0
        return out


def make(kind: str, env_id: str, n_envs: int, seed: int):
    import surg_envs  # noqa: F401

    if kind == "native":
        from agents.vec_adapter import make_native_vec_env

        return make_native_vec_env(env_id, n_envs, seed)
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    return make_vec_env(f"surg_envs:{env_id}", n_envs=n_envs, seed=seed,  # workers import surg_envs
                        vec_env_cls=SubprocVecEnv if kind == "subproc" else DummyVecEnv)


def run_one(algo: str, kind: str, env_id: str, n_envs: int, steps: int, seed: int = 0) -> dict:
    import torch
    from stable_baselines3 import PPO, SAC

    torch.set_num_threads(1)
    venv = EnvTimer(make(kind, env_id, n_envs, seed))
    if algo == "ppo":
        model = PPO("MlpPolicy", venv, n_steps=max(32, 2048 // n_envs), batch_size=256, n_epochs=5, seed=seed,
                    device="cpu")
    else:
        model = SAC("MlpPolicy", venv, learning_starts=200, batch_size=256, train_freq=1, gradient_steps=1,
                    seed=seed, device="cpu")
    t0 = time.perf_counter()
    model.learn(steps)
    wall = time.perf_counter() - t0
    venv.close()
    return {"algo": algo, "vec": kind, "n_envs": n_envs, "steps": int(model.num_timesteps), "wall_s": wall,
            "env_s": venv.env_time_s, "learn_s": wall - venv.env_time_s,
            "wall_s_per_100k": wall / model.num_timesteps * 1e5}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="SurgEnvs/TrocarTeleop-v1")
    p.add_argument("--n-envs", type=int, default=8)
    p.add_argument("--ppo-steps", type=int, default=16384)
    p.add_argument("--sac-steps", type=int, default=3000)
    p.add_argument("--vecs", nargs="*", default=["dummy", "subproc", "native"])
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    rows = []
    for algo, steps in (("ppo", a.ppo_steps), ("sac", a.sac_steps)):
        for kind in a.vecs:
            r = run_one(algo, kind, a.env, a.n_envs, steps)
            rows.append(r)
            print(f"| {algo} | {kind} | {r['n_envs']} | {r['steps']} | {r['wall_s']:.1f} | {r['env_s']:.1f} | "
                  f"{r['learn_s']:.1f} | {r['wall_s_per_100k']:.0f} |", flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"env_id": a.env, "rows": rows, "machine_load": list(np.round(__import__("os").getloadavg(), 2))},
                      fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
