"""Writing a reproduction's outputs: JSON record, markdown table and (optionally) a figure in one directory."""

from __future__ import annotations

import json
import os
from collections.abc import Callable

from surg_envs.evaluation import _jsonable


def write_outputs(out_dir: str, stem: str, record, table: str, plot: Callable[[str], None] | None = None):
    """Write ``<stem>.json`` (``record``), ``<stem>.md`` (``table``) and, with ``plot(path)``, ``<stem>.png``.
    Returns the paths by kind."""
    os.makedirs(out_dir, exist_ok=True)
    paths = {"json": os.path.join(out_dir, f"{stem}.json"), "table": os.path.join(out_dir, f"{stem}.md")}
    with open(paths["json"], "w") as fh:
        json.dump(_jsonable(record), fh, indent=2, allow_nan=False)
        fh.write("\n")
    with open(paths["table"], "w") as fh:
        fh.write(table + "\n")
    if plot is not None:
        paths["figure"] = os.path.join(out_dir, f"{stem}.png")
        plot(paths["figure"])
    return paths
