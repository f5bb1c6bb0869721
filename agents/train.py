"""``surg-envs train``: Stable-Baselines3 training from the zoo-format configs, with checkpoints and resume.

The run directory's layout and which files are ours: ``agents/run_files.py``; checkpoints (atomic, retention,
replay buffer only with the newest, fallback to the newest intact one): ``agents/checkpoints.py``.

Nothing the user made is deleted or rolled back:

* ``overwrite=True`` removes only what a previous run wrote (the manifest, :func:`agents.run_files.owned_paths`).
* Resuming a finished run is a no-op with a message, unless ``timesteps`` asks for more: then it continues from
  ``final_model.zip``. An unfinished run continues from its newest intact checkpoint (with its normalisation
  statistics), saying which one and why newer ones were skipped.
* ``--resume`` refuses arguments that conflict with the run (seed, n_envs, env kwargs, config): one line.
* Monitor logs of each segment go to their own ``monitor/segment_<k>/``, so nothing is overwritten; ``run.json``
  (steps, wall time) is rewritten atomically at every checkpoint, so the wall time of a killed segment is kept.
"""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from agents import checkpoints as ckpt
from agents.callbacks import EnvScalarsCallback
from agents.run_files import RunError, read_run, remove_run, write_json_atomic
from agents.zoo_config import ConfigError, algo_class, load_hyperparameters, parse_policy_kwargs


def _versions() -> dict:
    from surg_envs.results import machine_info, package_versions

    return {"versions": package_versions(), "machine": machine_info()}


VEC_KINDS = ("dummy", "subproc", "native")


def _make_venv(env_id: str, n_envs: int, seed: int, env_kwargs: dict, monitor_dir: Path, vec: str = "dummy",
               residual: dict | None = None):
    """The training envs: SB3's ``DummyVecEnv`` or ``SubprocVecEnv`` of Monitor-wrapped single envs (each in a
    :class:`agents.residual.ResidualWrapper` for a residual run), or the env's native vector env through
    :class:`agents.vec_adapter.NativeVecEnv` with a ``VecMonitor``."""
    from stable_baselines3.common.env_util import make_vec_env

    import surg_envs  # noqa: F401  (registers the ids)

    from stable_baselines3.common.vec_env import SubprocVecEnv, VecCheckNan, VecMonitor

    if vec not in VEC_KINDS:
        raise ValueError(f"vec must be one of {list(VEC_KINDS)}, got {vec!r}")
    monitor_dir.mkdir(parents=True, exist_ok=True)
    if vec == "native" and residual:
        raise ValueError("a residual run trains on single envs: --vec native does not take --residual-on")
    if vec == "native":
        from agents.vec_adapter import make_native_vec_env

        venv = VecMonitor(make_native_vec_env(env_id, n_envs, seed, env_kwargs), str(monitor_dir / "native"))
    else:
        wrapper = dict(wrapper_class=_residual_wrapper, wrapper_kwargs={"spec": residual}) if residual else {}
        venv = make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=dict(env_kwargs),
                            monitor_dir=str(monitor_dir), vec_env_cls=SubprocVecEnv if vec == "subproc" else None,
                            **wrapper)
    # a NaN action must fail here, with a message, not kill a SubprocVecEnv worker (EOFError, then close() hangs)
    return VecCheckNan(venv, raise_exception=True, check_inf=True)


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


def _next_segment(run_dir: Path) -> Path:
    """``monitor/segment_<k>`` for the next training segment (each start or resume writes its own logs)."""
    mon = run_dir / "monitor"
    used = [int(p.name.split("_")[1]) for p in mon.glob("segment_*") if p.name.split("_")[1].isdigit()] \
        if mon.is_dir() else []
    return mon / f"segment_{max(used, default=-1) + 1}"


def _check_steps(name: str, value) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise RunError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _check_seed(seed) -> int | None:
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**32:
        raise RunError(f"seed must be an integer in [0, 2**32 - 1], got {seed!r}")
    return int(seed)


def _resume_conflicts(saved: dict, *, seed, n_envs, env_kwargs, config) -> list[str]:
    """Arguments given to a resume that differ from the run's own (``None`` means not given)."""
    out = []
    if seed is not None and seed != saved["seed"]:
        out.append(f"--seed {seed} (the run has {saved['seed']})")
    workers = int(saved["hyperparameters"].get("n_envs", 1))
    if n_envs is not None and n_envs != workers:
        out.append(f"--n-envs {n_envs} (the run has {workers})")
    if env_kwargs is not None and dict(env_kwargs) != dict(saved["env_kwargs"] or {}):
        out.append(f"--env-kwargs {json.dumps(env_kwargs)} (the run has {json.dumps(saved['env_kwargs'])})")
    if config is not None and str(config) != str(saved.get("source_config")):
        out.append(f"--config {config} (the run used {saved.get('source_config')})")
    return out


def _load_saved_config(run_dir: Path) -> dict:
    path = run_dir / "config.yml"
    if not path.is_file():
        raise RunError(f"{run_dir} has no config.yml: cannot resume it (the run directory is damaged)")
    try:
        saved = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise RunError(f"{path} is not valid YAML ({getattr(e, 'problem', e)})") from None
    keys = ("hyperparameters", "env_kwargs", "seed", "source_config")
    if not isinstance(saved, dict) or any(k not in saved for k in keys):
        raise RunError(f"{path} must hold {', '.join(keys)}: the run directory is damaged")
    return saved


def _build_model(cls, policy, venv, seed, tb, policy_kwargs, kwargs, source, device):
    try:
        return cls(policy, venv, seed=seed, device=device, verbose=0, tensorboard_log=tb,
                   policy_kwargs=policy_kwargs or None, **kwargs)
    except (TypeError, ValueError, AssertionError, KeyError) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ConfigError(f"{source}: {cls.__name__} rejects these hyperparameters: {msg}") from None


def train(env_id: str, algo: str, *, config: str | None = None, seed: int | None = None,
          timesteps: int | None = None, n_envs: int | None = None, out: str | None = None,
          resume: str | None = None, overwrite: bool = False, env_kwargs: dict | None = None,
          checkpoint_freq: int | None = None, keep_checkpoints: int | None = ckpt.DEFAULT_KEEP,
          progress: bool = True, tensorboard: bool = True, log=None, device: str | None = None,
          vec: str | None = None, residual: dict | None = None) -> dict:
    """Train (or resume) and return the run's ``run.json`` content (plus ``run_dir``).

    ``device``: ``auto``, ``cpu`` or ``cuda`` (None: the config's ``device:``, else ``auto``); the one used is
    recorded in ``run.json``. On-policy algorithms train whole rollouts (``n_steps`` x ``n_envs``), so
    ``timesteps_done`` may exceed the target; ``run.json`` and the returned record hold the steps trained.

    ``seed`` defaults to 0 for a new run; on ``resume`` every argument left ``None`` comes from the run, and one
    that differs from it is refused (``RunError``). ``keep_checkpoints``: how many checkpoints to keep (None: all).
    ``vec``: ``dummy`` (default), ``subproc`` or ``native`` (the env's native vector env, :mod:`agents.vec_adapter`).
    ``residual``: a :func:`agents.residual.residual_spec` record: the agent learns a correction to that reference
    controller's action (:mod:`agents.residual`); recorded in ``run.json`` and ``config.yml`` and kept on resume.
    """
    import torch
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import VecNormalize

    from surg_envs.registration import env_ids

    log = log or (lambda m: print(m, file=sys.stderr, flush=True))
    if env_id not in env_ids():
        raise RunError(f"unknown env {env_id!r}; registered: {', '.join(env_ids())}")
    cls = algo_class(algo)
    timesteps, n_envs, seed = _check_steps("timesteps", timesteps), _check_steps("n_envs", n_envs), _check_seed(seed)
    checkpoint_freq = _check_steps("checkpoint_freq", checkpoint_freq)
    if keep_checkpoints is not None:
        keep_checkpoints = _check_steps("keep_checkpoints", keep_checkpoints)
    if env_kwargs is not None and not isinstance(env_kwargs, dict):
        raise RunError(f"env_kwargs must be a mapping, got {env_kwargs!r}")
    torch.set_num_threads(1)
    run_dir = Path(resume or out or f"runs/{env_id.split('/')[-1]}_{algo}_s{seed or 0}")
    previous = None
    if resume:
        previous = read_run(run_dir)
        if previous["env_id"] != env_id or previous["algo"] != algo:
            raise RunError(f"{run_dir} holds a {previous['algo']} run on {previous['env_id']}, not {algo} on {env_id}")
        saved = _load_saved_config(run_dir)
        conflicts = _resume_conflicts(saved, seed=seed, n_envs=n_envs, env_kwargs=env_kwargs, config=config)
        if conflicts:
            raise RunError(f"--resume {run_dir} conflicts with the run: {'; '.join(conflicts)}; leave them out "
                           f"to continue the run as it was, or start a new run with --out")
        hp, source = dict(saved["hyperparameters"]), saved["source_config"]
        env_kwargs, seed = saved["env_kwargs"] or {}, int(saved["seed"])
        vec = vec or saved.get("vec", "dummy")
        residual = saved.get("residual")
        target = int(timesteps or previous.get("target_timesteps") or hp["n_timesteps"])
        done_steps = int(previous.get("timesteps_done", 0))
        if previous.get("status") == "done" and target <= done_steps:
            log(f"[train] {run_dir} is already finished ({done_steps:,} steps >= {target:,}); nothing to do "
                f"(pass --timesteps N > {done_steps:,} to train it further)")
            return previous | {"run_dir": str(run_dir), "resumed": "finished"}
    else:
        seed = seed or 0
        if (run_dir / "run.json").exists():
            if not overwrite:
                raise RunError(f"{run_dir} already holds a run; pass --resume {run_dir} to continue it or "
                               f"--overwrite to replace it")
            remove_run(run_dir)  # only what a previous run wrote: the user's own files stay
        hp, source = load_hyperparameters(algo, env_id, config)
        source = str(source)
        # the config's env kwargs, then those the base controller needs (e.g. privileged=True); the user's win
        env_kwargs = {**dict(hp.get("env_kwargs") or {}), **(residual.get("env_kwargs", {}) if residual else {}),
                      **dict(env_kwargs or {})}
        check_env_kwargs(env_id, env_kwargs)  # before the run directory exists
        target = int(timesteps or hp["n_timesteps"])
        if n_envs is not None:
            hp["n_envs"] = int(n_envs)
    run_dir.mkdir(parents=True, exist_ok=True)
    used = dict(hp)
    work = dict(hp)
    work.pop("n_timesteps")
    policy = work.pop("policy")
    work.pop("env_kwargs", None)
    eval_env_kwargs = dict(work.pop("eval_env_kwargs", None) or {})
    normalize = work.pop("normalize", False)
    norm_kwargs = dict(norm_obs=True, norm_reward=True) if normalize is True else (
        dict(normalize) if isinstance(normalize, dict) else {})
    norm_kwargs.update(work.pop("normalize_kwargs", {}) or {})
    workers = int(work.pop("n_envs", 1))
    policy_kwargs = parse_policy_kwargs(work.pop("policy_kwargs", None))
    device = resolve_device(device or work.pop("device", None) or "auto")
    work.pop("device", None)
    segment = _next_segment(run_dir)
    vec = vec or "dummy"

    def make_venv():
        return _make_venv(env_id, workers, seed, env_kwargs, segment, vec, residual)

    tb = str(run_dir / "tb") if tensorboard else None
    if resume:
        loaded = ckpt.load_latest_intact(cls, run_dir, normalize=bool(normalize), make_venv=make_venv, tb=tb,
                                         device=device,
                                         final_first=previous.get("status") == "done", log=log)
        if loaded is None:
            raise RunError(f"{run_dir} has no intact checkpoint to resume from"
                           + (" (normalisation statistics missing or damaged)" if normalize else ""))
        model, venv = loaded.model, loaded.venv
        log(f"[train] resuming {run_dir} from {loaded.source.name} ({loaded.steps:,} steps)"
            + (f"; skipped {len(loaded.skipped)} damaged: {'; '.join(loaded.skipped)}" if loaded.skipped else ""))
    else:
        venv = make_venv()
        action_noise = _action_noise(work, venv)
        if "learning_rate" in work:
            work["learning_rate"] = _learning_rate(work["learning_rate"])
        if normalize:
            venv = VecNormalize(venv, **norm_kwargs)
        kwargs = dict(work)
        if action_noise is not None:
            kwargs["action_noise"] = action_noise
        try:
            model = _build_model(cls, policy, venv, seed, tb, policy_kwargs, kwargs, source, device)
        except ConfigError:
            venv.close()
            raise
        with open(run_dir / "config.yml", "w") as fh:
            yaml.safe_dump({"env_id": env_id, "algo": algo, "seed": seed, "timesteps": target,
                            "env_kwargs": env_kwargs, "hyperparameters": used, "source_config": source,
                            "vec": vec, **({"residual": residual} if residual else {})}, fh,
                           sort_keys=False)
    wall_before = float((previous or {}).get("wall_time_s", 0.0))
    t0 = time.perf_counter()
    info = {"env_id": env_id, "algo": algo, "seed": seed, "target_timesteps": target, "status": "running",
            "timesteps_done": int(model.num_timesteps), "wall_time_s": wall_before,
            "segments": int((previous or {}).get("segments", 0)) + 1, "device": device,
            "env_kwargs": env_kwargs, "eval_env_kwargs": eval_env_kwargs,
            **({"residual": residual} if residual else {}), **_versions()}

    def record(m=None, **extra):
        info.update(timesteps_done=int((m or model).num_timesteps), wall_time_s=wall_before + time.perf_counter() - t0,
                    **extra)
        write_json_atomic(run_dir / "run.json", info)

    record()
    freq = checkpoint_freq or max(100, target // 10)
    callbacks = CallbackList([ckpt.checkpoint_callback(run_dir / "checkpoints", freq, keep_checkpoints, record),
                              ProgressCallback(target, enabled=progress)]
                             + ([EnvScalarsCallback()] if tensorboard else []))
    start_steps = int(model.num_timesteps)
    remaining = target - start_steps
    try:
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=callbacks, reset_num_timesteps=False,
                        tb_log_name=f"{algo}")
        wall = time.perf_counter() - t0
        ckpt.save_model(model, run_dir / "final_model.zip")
        if isinstance(model.get_env(), VecNormalize):
            ckpt.save_vecnormalize(model.get_env(), run_dir / "vecnormalize.pkl")
    finally:
        venv.close()
    native = getattr(getattr(venv, "venv", None), "venv", None)  # VecCheckNan -> VecMonitor -> NativeVecEnv
    extra = {"env_time_s": native.env_time_s} if hasattr(native, "env_time_s") else {}  # the rest is SB3's time
    record(status="done", steps_per_s=(int(model.num_timesteps) - start_steps) / max(wall, 1e-9), vec=vec, **extra)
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


def evaluation_env_kwargs(run: dict) -> dict:
    """The env kwargs a trained run is evaluated with: those it trained with (``run.json`` ``env_kwargs``) with
    the config's ``eval_env_kwargs`` on top (e.g. a training curriculum switched off)."""
    return {**dict(run.get("env_kwargs") or {}), **dict(run.get("eval_env_kwargs") or {})}


def learning_curve(run_dir: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(cumulative env steps, episode return) from the run's Monitor logs (every segment: each start and
    resume), episodes in time order. The steps count every simulated env step, those of a killed segment after
    its last checkpoint included."""
    rows = []
    for f in sorted(Path(run_dir, "monitor").rglob("*.monitor.csv")):
        with open(f) as fh:
            try:
                t_start = float(json.loads(fh.readline().lstrip("#")).get("t_start", 0.0))  # JSON header
            except (json.JSONDecodeError, AttributeError, ValueError):
                continue
            header = fh.readline().strip().split(",")
            if not {"r", "l", "t"} <= set(header):
                continue
            ir, il, it = header.index("r"), header.index("l"), header.index("t")
            for line in fh:
                parts = line.strip().split(",")
                try:  # a line cut short by a kill is skipped
                    if len(parts) >= len(header):
                        rows.append((t_start + float(parts[it]), float(parts[ir]), int(float(parts[il]))))
                except ValueError:
                    continue
    if not rows:
        return np.zeros(0), np.zeros(0)
    rows.sort()
    steps = np.cumsum([r[2] for r in rows])
    return steps, np.array([r[1] for r in rows])

