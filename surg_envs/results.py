"""Results and their provenance: one writer for every command that records numbers (``evaluate``, ``reproduce``,
``bench``, ``benchmark``, training runs).

Every record carries ``versions`` (package versions), ``machine`` and ``provenance`` (git commit of the checkout
when the package runs from one, the command line, the creation time, and the seeds and exact config the caller
passes), so that a number in a table can be traced to what produced it.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
from collections.abc import Callable, Mapping
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

import numpy as np

PACKAGES = ("surg-envs", "gymnasium", "mujoco", "numpy", "stable-baselines3", "sb3-contrib", "torch", "minari",
            "ray", "rliable")


def package_versions() -> dict[str, str]:
    """Python and the installed versions of the packages results depend on (missing ones left out)."""
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def machine_info() -> dict[str, str | int]:
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count() or 0}


def git_commit() -> str | None:
    """The commit of the checkout the package runs from (with ``+dirty`` for uncommitted changes), or None for an
    installed wheel or when git is unavailable."""
    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+dirty" if dirty else "")


def provenance(*, seeds=None, config: Mapping | None = None) -> dict:
    """What produced a record: creation time, command line, git commit, seeds and the exact config."""
    return {"created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "command": [os.path.basename(sys.argv[0])] + sys.argv[1:], "git_commit": git_commit(),
            "seeds": to_jsonable(seeds), "config": to_jsonable(dict(config or {}))}


def stamp(record: dict, *, seeds=None, config: Mapping | None = None) -> dict:
    """Add ``versions``, ``machine`` and ``provenance`` to a record (in place; returns it)."""
    record["versions"] = package_versions()
    record["machine"] = machine_info()
    record["provenance"] = provenance(seeds=seeds, config=config)
    return record


def to_jsonable(x):
    """Plain JSON types from NumPy scalars/arrays, tuples and mappings; non-finite floats become None."""
    if isinstance(x, Mapping):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x


def check_writable(path: str | os.PathLike, what: str = "output") -> None:
    """Fail fast, before any compute, if ``path`` (a file to write) cannot be created: one-line ``ValueError``."""
    parent = Path(os.path.abspath(path)).parent
    probe = parent
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK):
        raise ValueError(f"{what} path {str(path)!r} cannot be written ({probe} is not a writable directory)")


def write_json(path: str | os.PathLike, record: Mapping) -> str:
    """Write ``record`` (without its non-JSON ``traces``) as indented JSON; parent directories are created.
    A record without ``versions``, ``machine`` or ``provenance`` gets them here, so every file carries them."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    data = {k: v for k, v in record.items() if k != "traces"}
    data.setdefault("versions", package_versions())
    data.setdefault("machine", machine_info())
    data.setdefault("provenance", provenance(seeds=data.get("seeds", data.get("seed"))))
    with open(path, "w") as fh:
        json.dump(to_jsonable(data), fh, indent=2, allow_nan=False)
        fh.write("\n")
    return str(path)


def write_record(out_dir: str | os.PathLike, stem: str, record: Mapping, table: str | None = None,
                 plot: Callable[[str], None] | None = None) -> dict[str, str]:
    """Write ``<stem>.json`` (``record``), ``<stem>.md`` (``table``) and, with ``plot(path)``, ``<stem>.png`` into
    ``out_dir``. Returns the paths by kind (``json``, ``table``, ``figure``)."""
    os.makedirs(out_dir, exist_ok=True)
    paths = {"json": write_json(os.path.join(out_dir, f"{stem}.json"), record)}
    if table is not None:
        paths["table"] = os.path.join(out_dir, f"{stem}.md")
        with open(paths["table"], "w") as fh:
            fh.write(table + "\n")
    if plot is not None:
        paths["figure"] = os.path.join(out_dir, f"{stem}.png")
        plot(paths["figure"])
    return paths
