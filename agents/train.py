"""``surg-envs train``: Stable-Baselines3 training from the zoo-format configs, with checkpoints and resume.

A run directory holds::

    run.json            env id, algorithm, seed, target and completed steps, versions, status
    config.yml          the exact hyperparameters and env kwargs used
    final_model.zip     the trained model             vecnormalize.pkl   its observation/reward statistics
    checkpoints/        rl_model_<steps>_steps.zip (+ _vecnormalize_, _replay_buffer_ for off-policy)
    monitor/            per-worker episode logs (Monitor CSV), the learning curve
    tb/                 TensorBoard logs
"""

from __future__ import annotations

import json
import re
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from agents.callbacks import EnvScalarsCallback
from agents.zoo_config import ConfigError, algo_class, load_hyperparameters, parse_policy_kwargs


class RunError(ValueError):
    pass


def _versions() -> dict:
    from surg_envs.results import machine_info, package_versions

    return {"versions": package_versions(), "machine": machine_info()}


def _make_venv(env_id: str, n_envs: int, seed: int, env_kwargs: dict, monitor_dir: Path,
               residual: dict | None = None):
    from stable_baselines3.common.env_util import make_vec_env

    import surg_envs  # noqa: F401  (registers the ids)

    monitor_dir.mkdir(parents=True, exist_ok=True)
    wrapper = dict(wrapper_class=_residual_wrapper, wrapper_kwargs={"spec": residual}) if residual else {}
    return make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=dict(env_kwargs), monitor_dir=str(monitor_dir),
                        **wrapper)


def _residual_wrapper(env, spec):
    from agents.residual import ResidualWrapper

    return ResidualWrapper(env, spec)


def _learning_rate(value):
    if isinstance(value, str) and value.startswith("lin_"):
        start = float(value[4:])
        return lambda progress: progress * start
    return value


def _action_noise(hp: dict, venv):
    noise_type = hp.pop("noise_type", None)
    noise_std = float(hp.pop("noise_std", 0.1))
    if noise_type is None:
        return None
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    n = venv.action_space.shape[0]
    if noise_type == "normal":
        return NormalActionNoise(np.zeros(n), noise_std * np.ones(n))
    if noise_type == "ornstein-uhlenbeck":
        return OrnsteinUhlenbeckActionNoise(np.zeros(n), noise_std * np.ones(n))
    raise ConfigError(f"noise_type must be 'normal' or 'ornstein-uhlenbeck', got {noise_type!r}")


class ProgressCallback:
    """Prints steps, throughput and the recent mean episode return to stderr every ``every_s`` seconds."""

    def __new__(cls, total: int, every_s: float = 10.0, enabled: bool = True):
        from stable_baselines3.common.callbacks import BaseCallback

        class _Progress(BaseCallback):
            def _on_training_start(self):
                self.t0 = time.perf_counter()
                self.last = self.t0
                self.start_steps = self.num_timesteps

            def _on_step(self) -> bool:
                now = time.perf_counter()
                # one line every every_s seconds, plus one when the target is first reached (on-policy
                # algorithms then finish their rollout: that is not reported step by step)
                crossed = self.num_timesteps >= total and not getattr(self, "reported_target", False)
                if enabled and (now - self.last >= every_s or crossed):
                    self.last = now
                    self.reported_target = getattr(self, "reported_target", False) or crossed
                    rate = (self.num_timesteps - self.start_steps) / max(now - self.t0, 1e-9)
                    buf = getattr(self.model, "ep_info_buffer", None) or []
                    ret = f", mean episode return {np.mean([e['r'] for e in buf]):.4g}" if buf else ""
                    if self.num_timesteps < total:
                        left = (total - self.num_timesteps) / max(rate, 1e-9)
                        where = f"{self.num_timesteps:,}/{total:,} steps ({100 * self.num_timesteps / total:.0f}%)"
                        eta = f", ~{left:.0f} s left"
                    else:
                        where, eta = f"{self.num_timesteps:,} steps (target {total:,} reached)", ""
                    print(f"[train] {where}, {rate:,.0f} steps/s{eta}{ret}", file=sys.stderr, flush=True)
                return True

        return _Progress()


def _latest_checkpoint(ckpt_dir: Path) -> tuple[int, Path] | None:
    best = None
    for p in ckpt_dir.glob("rl_model_*_steps.zip"):
        m = re.fullmatch(r"rl_model_(\d+)_steps\.zip", p.name)
        if m and (best is None or int(m.group(1)) > best[0]):
            best = (int(m.group(1)), p)
    return best


def read_run(run_dir: str | Path) -> dict:
    path = Path(run_dir) / "run.json"
    if not path.is_file():
        raise RunError(f"{run_dir} is not a surg-envs training run (no run.json)")
    return json.loads(path.read_text())


def train(env_id: str, algo: str, *, config: str | None = None, seed: int = 0, timesteps: int | None = None,
          n_envs: int | None = None, out: str | None = None, resume: str | None = None, overwrite: bool = False,
          env_kwargs: dict | None = None, checkpoint_freq: int | None = None, progress: bool = True,
          tensorboard: bool = True, device: str | None = None, residual: dict | None = None) -> dict:
    """Train (or resume) and return the run's ``run.json`` content.

    ``device``: ``auto``, ``cpu`` or ``cuda`` (None: the config's ``device:``, else ``auto``); the one used is
    recorded in ``run.json``. ``residual``: a :func:`agents.residual.residual_spec` record: the agent learns a
    correction to that reference controller's action (:mod:`agents.residual`); recorded in ``run.json`` and
    ``config.yml``. On-policy algorithms train whole rollouts (``n_steps`` x ``n_envs``), so
    ``timesteps_done`` may exceed the target; ``run.json`` and the returned record hold the steps trained."""
    import torch
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.vec_env import VecNormalize

    from surg_envs.registration import env_ids

    if env_id not in env_ids():
        raise RunError(f"unknown env {env_id!r}; registered: {', '.join(env_ids())}")
    cls = algo_class(algo)
    torch.set_num_threads(1)
    run_dir = Path(resume or out or f"runs/{env_id.split('/')[-1]}_{algo}_s{seed}")
    previous = None
    if resume:
        previous = read_run(run_dir)
        if previous["env_id"] != env_id or previous["algo"] != algo:
            raise RunError(f"{run_dir} holds a {previous['algo']} run on {previous['env_id']}, not {algo} on {env_id}")
        saved = yaml.safe_load((run_dir / "config.yml").read_text())
        hp, source = dict(saved["hyperparameters"]), saved["source_config"]
        env_kwargs = saved["env_kwargs"]
        seed = saved["seed"]
        residual = saved.get("residual")
        target = int(timesteps or previous["target_timesteps"])
    else:
        if (run_dir / "run.json").exists():
            if not overwrite:
                raise RunError(f"{run_dir} already holds a run; pass --resume {run_dir} to continue it or "
                               f"--overwrite to replace it")
            shutil.rmtree(run_dir)
        hp, source = load_hyperparameters(algo, env_id, config)
        source = str(source)
        env_kwargs = dict(env_kwargs or {})
        if residual:  # the env kwargs the base controller needs (e.g. privileged=True), the user's win
            env_kwargs = {**residual.get("env_kwargs", {}), **env_kwargs}
        check_env_kwargs(env_id, env_kwargs)  # before the run directory exists
        target = int(timesteps or hp["n_timesteps"])
        if n_envs is not None:
            hp["n_envs"] = int(n_envs)
    run_dir.mkdir(parents=True, exist_ok=True)
    used = dict(hp)
    work = dict(hp)
    work.pop("n_timesteps")
    policy = work.pop("policy")
    normalize = work.pop("normalize", False)
    norm_kwargs = dict(norm_obs=True, norm_reward=True) if normalize is True else (
        dict(normalize) if isinstance(normalize, dict) else {})
    norm_kwargs.update(work.pop("normalize_kwargs", {}) or {})
    workers = int(work.pop("n_envs", 1))
    policy_kwargs = parse_policy_kwargs(work.pop("policy_kwargs", None))
    device = resolve_device(device or work.pop("device", None) or "auto")
    work.pop("device", None)
    venv = _make_venv(env_id, workers, seed, env_kwargs, run_dir / "monitor", residual)
    action_noise = _action_noise(work, venv)
    if "learning_rate" in work:
        work["learning_rate"] = _learning_rate(work["learning_rate"])
    ckpt_dir = run_dir / "checkpoints"
    tb = str(run_dir / "tb") if tensorboard else None
    latest = _latest_checkpoint(ckpt_dir) if resume else None
    if resume and latest is None and not (run_dir / "final_model.zip").exists():
        raise RunError(f"{run_dir} has no checkpoint to resume from")
    if latest is not None or (resume and (run_dir / "final_model.zip").exists()):
        steps, path = latest if latest is not None else (previous["timesteps_done"], run_dir / "final_model.zip")
        vn_path = path.with_name(path.name.replace("rl_model_", "rl_model_vecnormalize_").replace(".zip", ".pkl")) \
            if latest is not None else run_dir / "vecnormalize.pkl"
        if normalize and vn_path.exists():
            venv = VecNormalize.load(str(vn_path), venv)
        model = cls.load(str(path), env=venv, device=device, tensorboard_log=tb)
        rb = path.with_name(path.name.replace("rl_model_", "rl_model_replay_buffer_").replace(".zip", ".pkl"))
        if latest is not None and rb.exists() and hasattr(model, "load_replay_buffer"):
            model.load_replay_buffer(str(rb))
    else:
        if normalize:
            venv = VecNormalize(venv, **norm_kwargs)
        kwargs = dict(work)
        if action_noise is not None:
            kwargs["action_noise"] = action_noise
        model = cls(policy, venv, seed=seed, device=device, verbose=0, tensorboard_log=tb,
                    policy_kwargs=policy_kwargs or None, **kwargs)
    with open(run_dir / "config.yml", "w") as fh:
        yaml.safe_dump({"env_id": env_id, "algo": algo, "seed": seed, "timesteps": target, "env_kwargs": env_kwargs,
                        "hyperparameters": used, "source_config": source,
                        **({"residual": residual} if residual else {})}, fh, sort_keys=False)
    info = {"env_id": env_id, "algo": algo, "seed": seed, "target_timesteps": target, "status": "running",
            "timesteps_done": int(model.num_timesteps), "device": device, **_versions(),
            **({"residual": residual} if residual else {})}
    (run_dir / "run.json").write_text(json.dumps(info, indent=2))
    freq = checkpoint_freq or max(100, target // 10)
    callbacks = CallbackList([
        CheckpointCallback(save_freq=max(1, freq // workers), save_path=str(ckpt_dir), save_vecnormalize=True,
                           save_replay_buffer=hasattr(model, "replay_buffer")),
        ProgressCallback(target, enabled=progress)] + ([EnvScalarsCallback()] if tensorboard else []))
    t0 = time.perf_counter()
    start_steps = int(model.num_timesteps)
    remaining = target - start_steps
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=callbacks, reset_num_timesteps=False,
                    tb_log_name=f"{algo}")
    wall = time.perf_counter() - t0
    model.save(str(run_dir / "final_model.zip"))
    if isinstance(model.get_env(), VecNormalize):
        model.get_env().save(str(run_dir / "vecnormalize.pkl"))
    venv.close()
    info.update(status="done", timesteps_done=int(model.num_timesteps),
                wall_time_s=wall + (previous or {}).get("wall_time_s", 0.0),
                steps_per_s=(int(model.num_timesteps) - start_steps) / max(wall, 1e-9))
    (run_dir / "run.json").write_text(json.dumps(info, indent=2))
    return info | {"run_dir": str(run_dir)}


def resolve_device(device: str) -> str:
    """``auto`` (CUDA if available, else CPU), ``cpu`` or ``cuda[:N]`` -> the torch device string; one-line
    ``RunError`` for anything else or for ``cuda`` on a machine without it."""
    import torch

    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cpu":
        return "cpu"
    if re.fullmatch(r"cuda(:\d+)?", str(device)):
        if not torch.cuda.is_available():
            raise RunError(f"--device {device}: CUDA is not available on this machine (torch {torch.__version__}); "
                           f"use auto or cpu")
        return str(device)
    raise RunError(f"--device must be auto, cpu or cuda[:N], got {device!r}")


def check_env_kwargs(env_id: str, env_kwargs: dict) -> None:
    """Build the env once with ``env_kwargs``; a one-line ``RunError`` naming the bad kwarg(s) and listing the
    valid ones (or the env's own range error) instead of a traceback from inside the vector env."""
    import gymnasium as gym

    from surg_envs.registration import env_kwarg_names

    valid = env_kwarg_names(env_id)
    unknown = sorted(set(env_kwargs) - set(valid))
    if unknown:
        raise RunError(f"--env-kwargs: {env_id} has no kwarg(s) {unknown}; valid: {', '.join(valid)}")
    try:
        gym.make(env_id, **env_kwargs).close()
    except (TypeError, ValueError) as e:
        raise RunError(f"--env-kwargs: {env_id}: {e}") from None


def learning_curve(run_dir: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(cumulative env steps, episode return) from the run's Monitor logs, episodes in time order."""
    rows = []
    for f in sorted(Path(run_dir, "monitor").glob("*.monitor.csv")):
        with open(f) as fh:
            fh.readline()  # JSON header
            header = fh.readline().strip().split(",")
            ir, il, it = header.index("r"), header.index("l"), header.index("t")
            for line in fh:
                parts = line.strip().split(",")
                if len(parts) >= len(header):
                    rows.append((float(parts[it]), float(parts[ir]), int(float(parts[il]))))
    if not rows:
        return np.zeros(0), np.zeros(0)
    rows.sort()
    steps = np.cumsum([r[2] for r in rows])
    return steps, np.array([r[1] for r in rows])

