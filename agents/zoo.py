"""Moving runs between rl-baselines3-zoo's layout and ``surg-envs train``'s.

rl-zoo3 (``python -m rl_zoo3.train --algo ppo --env SurgEnvs/TrocarTeleop-v0 --gym-packages surg_envs -f logs``)
writes ``logs/<algo>/<EnvName>_<n>/`` where ``EnvName`` is the env id with ``/`` replaced by ``-``::

    logs/ppo/SurgEnvs-TrocarTeleop-v0_1/
        SurgEnvs-TrocarTeleop-v0.zip          the final model        (ours: final_model.zip)
        best_model.zip, rl_model_<n>_steps.zip (optional)
        SurgEnvs-TrocarTeleop-v0/config.yml   hyperparameters        (ours: config.yml)
        SurgEnvs-TrocarTeleop-v0/args.yml     command line: env, algo, seed, env_kwargs
        SurgEnvs-TrocarTeleop-v0/vecnormalize.pkl                    (ours: vecnormalize.pkl)

:func:`read_zoo_run` reads such a directory as a run (so ``surg-envs evaluate --policy sb3:logs/ppo/..._1`` works),
and :func:`write_zoo_layout` copies a ``surg-envs train`` run into a zoo log folder (``surg-envs train
--zoo-log-folder logs``), after which ``python -m rl_zoo3.enjoy --algo ppo --env SurgEnvs/TrocarTeleop-v0
--gym-packages surg_envs -f logs --exp-id <n>`` loads it.
"""

from __future__ import annotations

import glob
import json
import os
import shutil
from pathlib import Path

import yaml


class ZooRunError(ValueError):
    pass


class _ZooLoader(yaml.SafeLoader):
    """Safe YAML loading of the zoo's files, which the zoo dumps as ``OrderedDict`` objects (a python tag)."""


def _ordered_dict(loader, node):
    pairs = loader.construct_sequence(node.value[0], deep=True) if node.value else []
    return {k: v for k, v in pairs}


_ZooLoader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", _ordered_dict)


def env_name(env_id: str) -> str:
    """The zoo's directory name for an env id (huggingface_sb3's ``EnvironmentName``)."""
    return env_id.replace("/", "-")


def _load_yaml(path: Path) -> dict:
    try:
        data = yaml.load(path.read_text(), Loader=_ZooLoader)
    except yaml.YAMLError as e:
        raise ZooRunError(f"{path} is not a readable zoo YAML file: {getattr(e, 'problem', e)}") from None
    return data if isinstance(data, dict) else {}


def is_zoo_run(run_dir: str | Path) -> bool:
    d = Path(run_dir)
    return d.is_dir() and any((p / "args.yml").is_file() for p in d.iterdir() if p.is_dir())


def read_zoo_run(run_dir: str | Path) -> dict:
    """A zoo run directory as a run record: ``env_id``, ``algo``, ``seed``, ``env_kwargs``, ``timesteps_done``
    (None: the zoo does not record it), ``model_path`` and ``vecnormalize_path`` (None without normalisation)."""
    d = Path(run_dir)
    args_files = sorted(glob.glob(str(d / "*" / "args.yml")))
    if not args_files:
        raise ZooRunError(f"{run_dir} is neither a surg-envs run (run.json) nor an rl-zoo3 run "
                          f"(logs/<algo>/<EnvName>_<n>/ with <EnvName>/args.yml)")
    params = Path(args_files[0]).parent
    args = _load_yaml(params / "args.yml")
    env_id, algo = args.get("env"), args.get("algo")
    if not env_id or not algo:
        raise ZooRunError(f"{params / 'args.yml'} names no env and algo")
    model = d / f"{params.name}.zip"
    if not model.is_file():
        model = d / "best_model.zip"
    if not model.is_file():
        raise ZooRunError(f"{run_dir} holds no model ({params.name}.zip or best_model.zip)")
    vn = params / "vecnormalize.pkl"
    return {"env_id": str(env_id), "algo": str(algo), "seed": args.get("seed"),
            "env_kwargs": dict(args.get("env_kwargs") or {}), "timesteps_done": None, "layout": "rl-zoo3",
            "model_path": str(model), "vecnormalize_path": str(vn) if vn.is_file() else None}


def latest_run_id(log_folder: str | Path, algo: str, env_id: str) -> int:
    """The zoo's ``get_latest_run_id``: the largest ``n`` of ``<log_folder>/<algo>/<EnvName>_<n>`` (0: none)."""
    best = 0
    name = env_name(env_id)
    for p in Path(log_folder, algo).glob(f"{name}_*"):
        tail = p.name[len(name) + 1:]
        if tail.isdigit():
            best = max(best, int(tail))
    return best


def write_zoo_layout(run_dir: str | Path, log_folder: str | Path) -> str:
    """Copy a finished ``surg-envs train`` run to ``<log_folder>/<algo>/<EnvName>_<n+1>/``; returns that path."""
    src = Path(run_dir)
    run = json.loads((src / "run.json").read_text())
    config = yaml.safe_load((src / "config.yml").read_text()) or {}
    algo = run.get("sb3_class", run["algo"])
    name = env_name(run["env_id"])
    dst = Path(log_folder, algo, f"{name}_{latest_run_id(log_folder, algo, run['env_id']) + 1}")
    params = dst / name
    params.mkdir(parents=True)
    shutil.copy2(src / "final_model.zip", dst / f"{name}.zip")
    hp = dict(config.get("hyperparameters") or {})
    if (src / "vecnormalize.pkl").is_file():
        shutil.copy2(src / "vecnormalize.pkl", params / "vecnormalize.pkl")
        hp["normalize"] = hp.get("normalize") or "{'norm_obs': True, 'norm_reward': False}"
    else:
        hp["normalize"] = False
    hp.pop("normalize_kwargs", None)
    with open(params / "config.yml", "w") as fh:
        yaml.safe_dump(hp, fh, sort_keys=True)
    args = {"algo": algo, "env": run["env_id"], "env_kwargs": dict(config.get("env_kwargs") or {}) or None,
            "seed": run.get("seed"), "n_timesteps": run.get("timesteps_done"), "gym_packages": ["surg_envs"],
            "log_folder": str(log_folder), "surg_envs_run": os.path.abspath(src)}
    with open(params / "args.yml", "w") as fh:
        yaml.safe_dump(args, fh, sort_keys=True)
    shutil.copy2(src / "run.json", params / "run.json")
    return str(dst)
