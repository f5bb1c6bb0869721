"""Named YAML configurations (``configs/`` in the repository, shipped as ``surg_envs/_configs`` in the wheel).

A configuration is a mapping with any of ``env_id``, ``env_kwargs`` and ``policy_kwargs`` (plus free-form keys
used by later tools). ``load_config("trocar/krupa_fig3_scenario1")`` finds the named file; a path to a YAML file
works too. Example::

    cfg = load_config("trocar/krupa_fig3_scenario1")
    env = gymnasium.make(cfg["env_id"], **cfg["env_kwargs"])
"""

from __future__ import annotations

from pathlib import Path

import yaml

ALLOWED_KEYS = ("env_id", "env_kwargs", "policy", "policy_kwargs", "description")


def config_dir() -> Path:
    """The directory holding the named configurations (installed copy first, then the source checkout)."""
    installed = Path(__file__).resolve().parent / "_configs"
    if installed.is_dir():
        return installed
    return Path(__file__).resolve().parent.parent / "configs"


def available_configs() -> list[str]:
    root = config_dir()
    return sorted(str(p.relative_to(root).with_suffix("")) for p in root.rglob("*.yaml"))


def resolve_config(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") and p.is_file():
        return p
    named = config_dir() / f"{name_or_path}.yaml"
    if named.is_file():
        return named
    raise ValueError(f"config {str(name_or_path)!r} is neither a YAML file nor a named config; "
                     f"named configs: {', '.join(available_configs())}")


def load_config(name_or_path: str | Path, allowed_keys=ALLOWED_KEYS) -> dict:
    """Read a configuration; ``ValueError`` for malformed YAML, a non-mapping or unknown top-level keys."""
    path = resolve_config(name_or_path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ValueError(f"{path} is not valid YAML{where}: {getattr(e, 'problem', e)}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ValueError(f"{path} must hold a mapping with keys {list(allowed_keys)}, got {type(data).__name__}")
    unknown = set(data) - set(allowed_keys)
    if unknown:
        raise ValueError(f"{path} has unknown key(s) {sorted(unknown)}; accepted: {list(allowed_keys)}")
    for key in ("env_kwargs", "policy_kwargs"):
        if not isinstance(data.setdefault(key, {}), dict):
            raise ValueError(f"{path}: {key} must be a mapping")
    return data
