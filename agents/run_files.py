"""A training run directory: what it holds, which of its files are ours (the manifest), ``run.json`` read and
written atomically, and removal of only our own files on ``--overwrite``.

A run directory holds::

    run.json            env id, algorithm, seed, target and completed steps, wall time, status, versions
    config.yml          the exact hyperparameters and env kwargs used
    final_model.zip     the trained model             vecnormalize.pkl   its observation/reward statistics
    checkpoints/        rl_model_<steps>_steps.zip (+ rl_model_vecnormalize_<steps>_steps.pkl; the replay buffer
                        rl_model_replay_buffer_<steps>_steps.pkl of off-policy agents only with the newest)
    monitor/segment_<k>/  per-worker episode logs (Monitor CSV) of the k-th training segment (one per resume)
    tb/                 TensorBoard logs (<ALGO>_<n>/)

The manifest (:func:`owned_paths`) is that list: ``--overwrite`` deletes exactly those paths and nothing else, so
files a user keeps in the directory survive.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

#: top-level files a run writes
RUN_FILES = ("run.json", "config.yml", "final_model.zip", "vecnormalize.pkl")
CHECKPOINT_RE = re.compile(r"rl_model_(?:(?:vecnormalize|replay_buffer)_)?\d+_steps\.(?:zip|pkl)(?:\.tmp)?")
MONITOR_SEGMENT_RE = re.compile(r"segment_\d+")
TB_RUN_RE = re.compile(r"(?:PPO|SAC|TD3|ppo|sac|td3)_\d+")
REQUIRED_KEYS = ("env_id", "algo")


class RunError(ValueError):
    pass


def write_json_atomic(path: Path, data: dict) -> None:
    """Write JSON through a temporary file and ``os.replace``: a kill leaves the old or the new file, never half."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, path)


def read_run(run_dir: str | Path) -> dict:
    """The run's ``run.json``; a one-line ``RunError`` if it is missing, unreadable or lacks env_id/algo."""
    path = Path(run_dir) / "run.json"
    if not path.is_file():
        raise RunError(f"{run_dir} is not a surg-envs training run (no run.json)")
    try:
        run = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise RunError(f"{path} is not valid JSON ({e}); the run directory is damaged") from None
    if not isinstance(run, dict):
        raise RunError(f"{path} must hold a JSON object")
    missing = [k for k in REQUIRED_KEYS if not isinstance(run.get(k), str)]
    if missing:
        raise RunError(f"{path} lacks {', '.join(missing)}: not a run written by surg-envs train")
    return run


def owned_paths(run_dir: str | Path) -> list[Path]:
    """Every path in ``run_dir`` that a run of ours wrote (the manifest; see the module docstring)."""
    root = Path(run_dir)
    out = [root / name for name in RUN_FILES + tuple(n + ".tmp" for n in RUN_FILES) if (root / name).exists()]
    out += [p for p in sorted(root.glob("final_model.tmp*"))]
    for sub, pattern in (("checkpoints", CHECKPOINT_RE), ("monitor", MONITOR_SEGMENT_RE), ("tb", TB_RUN_RE)):
        d = root / sub
        if d.is_dir():
            out += [p for p in sorted(d.iterdir()) if pattern.fullmatch(p.name)]
    # monitor logs of runs made before segments existed
    if (root / "monitor").is_dir():
        out += sorted((root / "monitor").glob("*.monitor.csv"))
    return out


def remove_run(run_dir: str | Path) -> list[Path]:
    """Delete what a previous run wrote (:func:`owned_paths`), then our sub-directories if they are left empty.
    The user's own files are kept. Returns what was deleted."""
    root = Path(run_dir)
    removed = owned_paths(root)
    for p in removed:
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()
    for sub in ("checkpoints", "monitor", "tb"):
        d = root / sub
        if d.is_dir() and not any(d.iterdir()):
            d.rmdir()
    return removed
