"""Checkpoints of a training run: atomic saving with retention, and loading the newest intact one.

A checkpoint at ``N`` env steps is ``rl_model_N_steps.zip`` with, when the run normalises, its statistics
``rl_model_vecnormalize_N_steps.pkl``, and for off-policy agents the replay buffer
``rl_model_replay_buffer_N_steps.pkl``, kept only with the newest checkpoint (a SAC buffer of 1M transitions is
~80 MB; keeping it with every checkpoint cost ~10 GB per default benchmark). Files are written to a temporary name
and renamed, so a kill leaves complete files or none. Only the newest ``keep`` checkpoints are kept
(``keep=None``: all).

Loading (:func:`load_latest_intact`) walks the checkpoints newest first and takes the first whose model loads and
whose normalisation statistics exist and load (a run that normalises never resumes without them); the ones it
skipped are reported with the reason.
"""

from __future__ import annotations

import os
import pickle
import re
import sys
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

MODEL_RE = re.compile(r"rl_model_(\d+)_steps\.zip")
DEFAULT_KEEP = 3
#: what a damaged file raises when SB3/pickle/zip read it
LOAD_ERRORS = (zipfile.BadZipFile, EOFError, pickle.UnpicklingError, ValueError, KeyError, RuntimeError, OSError,
               AttributeError, TypeError, IndexError)


def model_path(ckpt_dir: Path, steps: int) -> Path:
    return ckpt_dir / f"rl_model_{steps}_steps.zip"


def vecnormalize_path(ckpt_dir: Path, steps: int) -> Path:
    return ckpt_dir / f"rl_model_vecnormalize_{steps}_steps.pkl"


def replay_buffer_path(ckpt_dir: Path, steps: int) -> Path:
    return ckpt_dir / f"rl_model_replay_buffer_{steps}_steps.pkl"


def list_checkpoints(ckpt_dir: Path) -> list[int]:
    """Step counts of the model checkpoints in ``ckpt_dir``, newest first."""
    if not ckpt_dir.is_dir():
        return []
    steps = [int(m.group(1)) for p in ckpt_dir.iterdir() if (m := MODEL_RE.fullmatch(p.name))]
    return sorted(steps, reverse=True)


def _atomic(save, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    save(str(tmp))
    # SB3's save() appends ".zip" to a name without that suffix
    written = tmp if tmp.exists() else tmp.with_name(tmp.name + ".zip")
    os.replace(written, path)


def save_model(model, path: Path) -> None:
    _atomic(model.save, path)


def save_vecnormalize(venv, path: Path) -> None:
    _atomic(venv.save, path)


def save_checkpoint(model, ckpt_dir: Path, keep: int | None) -> int:
    """Save the model (and normalisation, and replay buffer) at ``model.num_timesteps``; prune to ``keep``
    checkpoints; drop replay buffers of every older checkpoint. Returns the step count."""
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    steps = int(model.num_timesteps)
    vn = model.get_vec_normalize_env()
    if vn is not None:  # statistics first: a model file without them is not a usable checkpoint
        save_vecnormalize(vn, vecnormalize_path(ckpt_dir, steps))
    if getattr(model, "replay_buffer", None) is not None and hasattr(model, "save_replay_buffer"):
        _atomic(model.save_replay_buffer, replay_buffer_path(ckpt_dir, steps))
    save_model(model, model_path(ckpt_dir, steps))
    all_steps = list_checkpoints(ckpt_dir)
    for old in all_steps[1:]:
        replay_buffer_path(ckpt_dir, old).unlink(missing_ok=True)
    if keep is not None:
        for old in all_steps[keep:]:
            for p in (model_path(ckpt_dir, old), vecnormalize_path(ckpt_dir, old), replay_buffer_path(ckpt_dir, old)):
                p.unlink(missing_ok=True)
    return steps


def checkpoint_callback(ckpt_dir: Path, every_steps: int, keep: int | None, on_save=None):
    """An SB3 callback saving a checkpoint every ``every_steps`` env steps (all workers counted)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Checkpoint(BaseCallback):
        def _on_training_start(self):
            self.next_at = (self.num_timesteps // every_steps + 1) * every_steps

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_at:
                save_checkpoint(self.model, ckpt_dir, keep)
                self.next_at = (self.num_timesteps // every_steps + 1) * every_steps
                if on_save is not None:
                    on_save(self.model)
            return True

    return _Checkpoint()


@dataclass
class Loaded:
    model: object
    venv: object
    steps: int
    source: Path
    skipped: list[str] = field(default_factory=list)
    replay_buffer: bool = False


def _try_load(cls, path: Path, vn_path: Path | None, normalize: bool, make_venv, tb, device):
    from stable_baselines3.common.vec_env import VecNormalize

    venv = make_venv()
    try:
        if normalize:
            if vn_path is None or not vn_path.is_file():
                raise FileNotFoundError(f"no normalisation statistics ({vn_path.name if vn_path else 'none'})")
            venv = VecNormalize.load(str(vn_path), venv)
        model = cls.load(str(path), env=venv, device=device, tensorboard_log=tb)
    except BaseException:
        venv.close()
        raise
    return model, venv


def load_latest_intact(cls, run_dir: Path, *, normalize: bool, make_venv, tb, final_first: bool, device="cpu",
                       log=lambda m: print(m, file=sys.stderr, flush=True)) -> Loaded | None:
    """The newest loadable model of a run: ``final_model.zip`` first when ``final_first`` (a finished run), then
    the checkpoints newest first. A candidate counts only if its model loads and, when ``normalize``, its
    statistics exist and load. Returns None if there is none; reports each skipped candidate through ``log``."""
    ckpt_dir = run_dir / "checkpoints"
    candidates = []
    if final_first and (run_dir / "final_model.zip").is_file():
        candidates.append((None, run_dir / "final_model.zip", run_dir / "vecnormalize.pkl"))
    for steps in list_checkpoints(ckpt_dir):
        candidates.append((steps, model_path(ckpt_dir, steps), vecnormalize_path(ckpt_dir, steps)))
    skipped = []
    for steps, path, vn in candidates:
        try:
            model, venv = _try_load(cls, path, vn, normalize, make_venv, tb, device)
        except LOAD_ERRORS as e:
            why = f"{path.name}: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else 'damaged'}"
            skipped.append(why)
            log(f"[train] skipping {why}")
            continue
        loaded = Loaded(model, venv, int(model.num_timesteps), path, skipped)
        rb = replay_buffer_path(ckpt_dir, steps if steps is not None else _newest(ckpt_dir))
        if hasattr(model, "load_replay_buffer") and rb.is_file():
            try:
                model.load_replay_buffer(str(rb))
                loaded.replay_buffer = True
            except LOAD_ERRORS as e:
                log(f"[train] replay buffer {rb.name} is damaged ({type(e).__name__}); continuing with an empty one")
        return loaded
    return None


def _newest(ckpt_dir: Path) -> int:
    steps = list_checkpoints(ckpt_dir)
    return steps[0] if steps else -1
