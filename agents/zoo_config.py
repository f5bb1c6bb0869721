"""Hyperparameters in the rl-baselines3-zoo YAML format, keyed by env id, validated against SB3.

A file ``configs/agents/<algo>.yml`` maps env ids to hyperparameters: the zoo's own keys (``n_timesteps``,
``policy``, ``normalize``, ``n_envs``, ``policy_kwargs`` as a ``"dict(...)"`` string, ``noise_type``/
``noise_std`` for off-policy exploration noise, ``learning_rate`` possibly ``"lin_<x>"``, ``env_kwargs``: the
``gymnasium.make`` kwargs the agent trains and is evaluated with (``--env-kwargs`` entries win), and
``eval_env_kwargs``: overrides for evaluation only, e.g. a training curriculum switched off) and any constructor
argument of the SB3 algorithm. Unknown keys and missing required keys are errors.
"""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import yaml

ZOO_KEYS = {"n_timesteps", "policy", "normalize", "n_envs", "policy_kwargs", "noise_type", "noise_std",
            "env_wrapper", "frame_stack", "callback", "normalize_kwargs", "env_kwargs", "eval_env_kwargs"}
UNSUPPORTED_ZOO_KEYS = {"env_wrapper", "frame_stack", "callback"}
#: SB3 constructor arguments that ``surg-envs train`` sets itself: refused in a config, with where to set them
#: (``device:`` is honoured: ``--device`` overrides it)
SET_BY_TRAIN = {"seed": "pass --seed", "verbose": "surg-envs train prints its own progress",
                "tensorboard_log": "TensorBoard logs go to <run>/tb", "_init_setup_model": "internal to SB3"}
REQUIRED = ("n_timesteps", "policy")
ALGOS = ("ppo", "sac", "td3")


class ConfigError(ValueError):
    pass


def algo_class(algo: str):
    import stable_baselines3 as sb3

    classes = {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}
    if algo not in classes:
        raise ConfigError(f"unknown algorithm {algo!r}; available: {', '.join(ALGOS)}")
    return classes[algo]


def default_config_path(algo: str) -> Path:
    from surg_envs.configs import config_dir

    return config_dir() / "agents" / f"{algo}.yml"


def parse_policy_kwargs(text) -> dict:
    """``"dict(net_arch=[64, 64], log_std_init=-2)"`` (the zoo's string form) or a mapping; literals only."""
    if text is None:
        return {}
    if isinstance(text, dict):
        return dict(text)
    try:
        node = ast.parse(str(text), mode="eval").body
    except SyntaxError as e:
        raise ConfigError(f"policy_kwargs is not a valid expression: {text!r} ({e.msg})") from None
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args:
        try:
            return {kw.arg: ast.literal_eval(kw.value) for kw in node.keywords}
        except ValueError:
            raise ConfigError(f"policy_kwargs may only hold literal values (numbers, strings, lists), got {text!r}") \
                from None
    try:
        value = ast.literal_eval(node)
    except ValueError:
        value = None
    if not isinstance(value, dict):
        raise ConfigError(f"policy_kwargs must be 'dict(...)' or a mapping, got {text!r}")
    return value


def load_hyperparameters(algo: str, env_id: str, path: str | Path | None = None) -> tuple[dict, Path]:
    """The validated hyperparameters of ``env_id`` for ``algo`` and the file they came from."""
    path = Path(path) if path else default_config_path(algo)
    if not path.is_file():
        raise ConfigError(f"agent config not found: {path}")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path} is not valid YAML: {getattr(e, 'problem', e)}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path} must map env ids to hyperparameters")
    if env_id not in data:
        raise ConfigError(f"{path} has no entry for {env_id}; it configures: {', '.join(sorted(data)) or 'nothing'}")
    hp = data[env_id]
    if not isinstance(hp, dict):
        raise ConfigError(f"{path}: the entry for {env_id} must be a mapping of hyperparameters")
    validate(algo, env_id, hp, path)
    return dict(hp), path


def validate(algo: str, env_id: str, hp: dict, path) -> None:
    missing = [k for k in REQUIRED if k not in hp]
    if missing:
        raise ConfigError(f"{path}: {env_id} is missing required key(s) {missing}")
    unsupported = UNSUPPORTED_ZOO_KEYS & set(hp)
    if unsupported:
        raise ConfigError(f"{path}: {env_id} uses zoo key(s) {sorted(unsupported)} that surg-envs train does not "
                          f"support")
    refused = sorted(set(hp) & set(SET_BY_TRAIN))
    if refused:
        raise ConfigError(f"{path}: {env_id} sets {', '.join(f'{k} ({SET_BY_TRAIN[k]})' for k in refused)}: "
                          f"surg-envs train sets these itself; remove them from the config")
    if "device" in hp and not (isinstance(hp["device"], str) and hp["device"].split(":")[0] in ("auto", "cpu",
                                                                                                "cuda")):
        raise ConfigError(f"{path}: {env_id}: device must be auto, cpu or cuda[:N], got {hp['device']!r}")
    cls = algo_class(algo)
    accepted = set(inspect.signature(cls.__init__).parameters) - {"self", "env", "policy"}
    unknown = set(hp) - ZOO_KEYS - accepted
    if unknown:
        raise ConfigError(f"{path}: {env_id} has unknown key(s) {sorted(unknown)} for {algo}; accepted: zoo keys "
                          f"{sorted(ZOO_KEYS - UNSUPPORTED_ZOO_KEYS)} and {cls.__name__} arguments {sorted(accepted)}")
    n = hp["n_timesteps"]
    if not isinstance(n, (int, float)) or n <= 0:
        raise ConfigError(f"{path}: {env_id}: n_timesteps must be a positive number, got {n!r}")
    parse_policy_kwargs(hp.get("policy_kwargs"))
    _check_values(env_id, hp, path)


def _check_values(env_id: str, hp: dict, path) -> None:
    """Types and ranges of the zoo keys (SB3 checks its own arguments when the model is built)."""
    def bad(key, want):
        raise ConfigError(f"{path}: {env_id}: {key} must be {want}, got {hp[key]!r}")

    if "n_envs" in hp and (isinstance(hp["n_envs"], bool) or not isinstance(hp["n_envs"], int) or hp["n_envs"] < 1):
        bad("n_envs", "a positive integer")
    for key in ("env_kwargs", "eval_env_kwargs"):
        if key in hp and not isinstance(hp[key], dict):
            bad(key, "a mapping of gymnasium.make kwargs")
    if "normalize" in hp and not isinstance(hp["normalize"], (bool, dict)):
        bad("normalize", "true, false or a mapping of VecNormalize arguments")
    if "noise_type" in hp and hp["noise_type"] not in ("normal", "ornstein-uhlenbeck"):
        bad("noise_type", "'normal' or 'ornstein-uhlenbeck'")
    if "noise_std" in hp and (isinstance(hp["noise_std"], bool) or not isinstance(hp["noise_std"], (int, float))
                              or not hp["noise_std"] >= 0):
        bad("noise_std", "a number >= 0")
    lr = hp.get("learning_rate")
    if lr is not None:
        if isinstance(lr, str) and lr.startswith("lin_"):
            try:
                ok = float(lr[4:]) > 0
            except ValueError:
                ok = False
        else:
            ok = not isinstance(lr, bool) and isinstance(lr, (int, float)) and lr > 0
        if not ok:
            bad("learning_rate", "a positive number or 'lin_<positive number>'")
    for key, lo in (("batch_size", 1), ("n_steps", 1), ("buffer_size", 1), ("n_epochs", 1), ("learning_starts", 0),
                    ("gradient_steps", -1)):  # gradient_steps=-1: as many as env steps (SB3)
        if key in hp and (isinstance(hp[key], bool) or not isinstance(hp[key], int) or hp[key] < lo
                          or (key == "gradient_steps" and hp[key] == 0)):
            bad(key, "a positive integer" if lo == 1 else f"an integer >= {lo}"
                + (" other than 0" if key == "gradient_steps" else ""))


def load_budget(budget: str, env_id: str, algo: str, hp: dict) -> int:
    """Env steps for a benchmark budget: ``full`` is the config's n_timesteps, ``small`` comes from
    ``configs/agents/budgets.yml`` (falling back to 5 % of full)."""
    if budget == "full":
        return int(hp["n_timesteps"])
    if budget != "small":
        raise ConfigError(f"--budget must be 'small' or 'full', got {budget!r}")
    path = default_config_path(algo).parent / "budgets.yml"
    data = yaml.safe_load(path.read_text()) if path.is_file() else {}
    small = (data or {}).get("small", {}).get(env_id, {})
    return int(small.get(algo, max(1000, 0.05 * hp["n_timesteps"])))
