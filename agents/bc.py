"""Behaviour cloning from a Minari dataset (``surg-envs train --algo bc --dataset ID``), on the SB3 policy network.

The ``imitation`` library's BC would be the natural choice, but imitation 1.0.1 (the current release) pins
``gymnasium~=0.29`` and ``stable-baselines3~=2.2.1``, so it cannot be installed beside this suite. This is the same
algorithm, small enough to read:

* the policy is an SB3 ``ActorCriticPolicy`` (``MlpPolicy``, diagonal Gaussian actions), built by a PPO model on
  the dataset's recovered env, so the result is an ordinary SB3 model that ``--policy sb3:DIR``, SB3's
  ``PPO.load`` and rl-zoo3 load;
* observations are normalised with the dataset's mean and variance (a ``VecNormalize`` saved as
  ``vecnormalize.pkl``, exactly what a PPO run with ``normalize: true`` leaves);
* the loss is imitation's BC loss: the negative log-likelihood of the demonstrated actions under the policy's
  Gaussian, minus ``ent_weight`` times its entropy, plus ``l2_weight`` times the squared parameter norm,
  minimised with Adam over ``epochs`` passes of shuffled minibatches. The deterministic action (the Gaussian's
  mean) is what evaluation uses; ``action_mse`` reports its mean squared error to the demonstrations.

A run directory holds ``run.json`` (``algo: bc``, ``sb3_class: ppo``, the dataset id and how many episodes and
transitions were used), ``config.yml``, ``final_model.zip`` and ``vecnormalize.pkl``.
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from agents.datasets import DatasetError, load, surg_envs_metadata, transitions

DEFAULTS = {"epochs": 20, "batch_size": 256, "learning_rate": 1e-3, "net_arch": [256, 256], "ent_weight": 1e-3,
            "l2_weight": 0.0}


def _device(device: str) -> str:
    from stable_baselines3.common.utils import get_device

    return str(get_device(device))


def train_bc(dataset_id: str, *, out: str | None = None, n_episodes: int | None = None, seed: int = 0,
             device: str = "auto", overwrite: bool = False, progress: bool = True, **hparams) -> dict:
    """Clone the dataset's policy from its first ``n_episodes`` episodes (all if None); returns ``run.json``."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    unknown = set(hparams) - set(DEFAULTS)
    if unknown:
        raise DatasetError(f"unknown BC hyperparameter(s) {sorted(unknown)}; valid: {sorted(DEFAULTS)}")
    hp = {**DEFAULTS, **{k: v for k, v in hparams.items() if v is not None}}
    for key in ("epochs", "batch_size"):
        if int(hp[key]) < 1:
            raise DatasetError(f"--{key.replace('_', '-')} must be a positive integer, got {hp[key]}")
    ds = load(dataset_id)
    obs, act = transitions(ds, n_episodes)
    used_episodes = ds.total_episodes if n_episodes is None else int(n_episodes)
    env_id = ds.spec.env_spec.id
    meta = surg_envs_metadata(ds)
    run_dir = Path(out or f"runs/{env_id.split('/')[-1]}_bc_{dataset_id.replace('/', '_')}_n{used_episodes}")
    if (run_dir / "run.json").exists():
        if not overwrite:
            raise DatasetError(f"{run_dir} already holds a run; pass --overwrite to replace it")
        shutil.rmtree(run_dir)
    dev = _device(device)
    torch.manual_seed(seed)
    env = ds.recover_environment()
    venv = VecNormalize(DummyVecEnv([lambda: env]), norm_obs=True, norm_reward=False, training=False)
    venv.obs_rms.mean = obs.mean(axis=0).astype(np.float64)
    venv.obs_rms.var = obs.var(axis=0).astype(np.float64)
    venv.obs_rms.count = float(len(obs))
    model = PPO("MlpPolicy", venv, seed=seed, device=dev, verbose=0,
                policy_kwargs={"net_arch": list(hp["net_arch"])})
    policy = model.policy
    policy.set_training_mode(True)
    optimizer = torch.optim.Adam(policy.parameters(), lr=float(hp["learning_rate"]))
    x_all = torch.as_tensor(venv.normalize_obs(obs), dtype=torch.float32, device=dev)
    y_all = torch.as_tensor(act, dtype=torch.float32, device=dev)
    rng = np.random.default_rng(seed)
    n, bs, epochs = len(x_all), int(hp["batch_size"]), int(hp["epochs"])
    log = (lambda m: print(m, file=sys.stderr, flush=True)) if progress else (lambda m: None)
    log(f"[bc] {dataset_id}: {used_episodes} episode(s), {n:,} transitions of {env_id}; {epochs} epochs on {dev}")
    t0 = time.perf_counter()
    history = []
    for epoch in range(epochs):
        order = rng.permutation(n)
        total = 0.0
        for start in range(0, n, bs):
            idx = torch.as_tensor(order[start:start + bs], device=dev)
            dist = policy.get_distribution(x_all[idx])
            nll = -dist.log_prob(y_all[idx]).mean()
            loss = nll - float(hp["ent_weight"]) * dist.entropy().mean()
            if hp["l2_weight"]:
                loss = loss + float(hp["l2_weight"]) * sum((p ** 2).sum() for p in policy.parameters())
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(idx)
        mse = action_mse(policy, x_all, y_all)
        history.append({"epoch": epoch + 1, "loss": total / n, "action_mse": mse})
        elapsed = time.perf_counter() - t0
        log(f"[bc] epoch {epoch + 1}/{epochs}: loss {total / n:.4g}, action MSE {mse:.4g}; {elapsed:.0f} s "
            f"elapsed, ~{elapsed / (epoch + 1) * (epochs - epoch - 1):.0f} s left")
    wall = time.perf_counter() - t0
    policy.set_training_mode(False)
    run_dir.mkdir(parents=True, exist_ok=True)
    model.save(str(run_dir / "final_model.zip"))
    venv.save(str(run_dir / "vecnormalize.pkl"))
    venv.close()
    from surg_envs.results import machine_info, package_versions

    env_kwargs = dict(ds.spec.env_spec.kwargs or {})
    with open(run_dir / "config.yml", "w") as fh:
        yaml.safe_dump({"env_id": env_id, "algo": "bc", "seed": seed, "dataset_id": dataset_id,
                        "n_episodes": used_episodes, "env_kwargs": env_kwargs, "hyperparameters": hp}, fh,
                       sort_keys=False)
    info = {"env_id": env_id, "algo": "bc", "sb3_class": "ppo", "seed": seed, "dataset_id": dataset_id,
            "demonstrator": meta.get("policy") or {"name": ds.storage.metadata.get("algorithm_name")},
            "n_episodes": used_episodes, "n_transitions": n, "epochs": epochs, "env_kwargs": env_kwargs,
            "device": dev, "status": "done", "target_timesteps": 0, "timesteps_done": 0, "wall_time_s": wall,
            "final_loss": history[-1]["loss"], "final_action_mse": history[-1]["action_mse"],
            "history": history, "versions": package_versions(), "machine": machine_info()}
    (run_dir / "run.json").write_text(json.dumps(info, indent=2))
    return info | {"run_dir": str(run_dir)}


def action_mse(policy, x, y) -> float:
    """Mean squared error of the policy's deterministic (mean) action to the demonstrated actions."""
    import torch

    with torch.no_grad():
        pred = policy.get_distribution(x).distribution.mean
        return float(((pred.clamp(-1, 1) - y) ** 2).mean())


def bc_rows(env_id: str, ns=(1, 10, 100), *, out_dir: str, episodes: int = 5, seed: int = 0,
            eval_seed: int = 10_000, device: str = "auto", progress: bool = True, env_kwargs: dict | None = None,
            **hparams) -> dict:
    """Benchmark rows: how close BC from N demonstration episodes gets to the reference it imitates.

    Records ``max(ns)`` episodes of the env's reference policy (seeds ``seed``..) into a Minari dataset under
    ``out_dir/datasets``, clones from the first N of them for each N, and evaluates the reference and every clone
    on ``episodes`` episodes with seeds ``eval_seed``.. (disjoint from the demonstrations)."""
    from agents.datasets import collect, datasets_path, reference_policy_factory
    from agents.sb3_policy import SB3Policy
    from baselines import registry
    from surg_envs.evaluation import evaluate
    from surg_envs.registration import entry

    reference = entry(env_id).reference_policy
    env_kwargs = {**registry.env_kwargs_for(reference, env_id), **dict(env_kwargs or {})}
    ds_id = f"surgenvs/{env_id.split('/')[-1].lower()}-{reference}-bench-v0"
    rows = {"reference_policy": reference, "dataset_id": ds_id, "demonstrations": max(ns), "rows": []}
    with datasets_path(Path(out_dir) / "datasets"):
        collect(env_id, reference_policy_factory(reference), ds_id, episodes=max(ns), seed=seed,
                env_kwargs=env_kwargs, policy_name=reference, overwrite=True, progress=progress)
        ref = evaluate(env_id, reference_policy_factory(reference), episodes=episodes, seed=eval_seed,
                       env_kwargs=env_kwargs, policy_name=reference, progress=progress, keep_traces=0)
        rows["reference"] = ref["aggregate"]
        for n in ns:
            run_dir = Path(out_dir) / "runs" / f"{env_id.split('/')[-1]}_bc_n{n}"
            info = train_bc(ds_id, out=str(run_dir), n_episodes=n, seed=seed, device=device, overwrite=True,
                            progress=progress, **hparams)

            def factory(env, run_dir=run_dir):
                return SB3Policy(env.observation_space, env.action_space, run_dir=str(run_dir), env_id=env_id,
                                 device=info["device"])

            res = evaluate(env_id, factory, episodes=episodes, seed=eval_seed, env_kwargs=env_kwargs,
                           policy_name=f"bc(n={n})", progress=progress, keep_traces=0)
            rows["rows"].append({"n_episodes": n, "n_transitions": info["n_transitions"], "epochs": info["epochs"],
                                 "device": info["device"], "train_wall_time_s": info["wall_time_s"],
                                 "action_mse": info["final_action_mse"], "run_dir": str(run_dir),
                                 "aggregate": res["aggregate"]})
    return rows
