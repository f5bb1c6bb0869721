"""The suite's floors: every import (module-level and function-local) may only go down or stay on its floor.

Floors, lowest first (a module may import the project's modules on its floor or below, never above or sideways):

0. ``surg_envs.{geometry, validation, results, policy, registration, configs}`` (``surg_envs/__init__`` too)
1. ``surg_envs.{models, sensors, physiology, tasks}``
2. ``surg_envs.{metrics, evaluation}``
3. ``surg_envs.envs`` and ``baselines``, side by side: neither imports the other. Controllers see only the
   observation and ``policy_params()``.
4. ``agents``
5. ``surg_envs.app`` (CLI, bench, reproductions): the only floor that imports ``baselines`` and ``agents``.

The one exception: ``baselines.registry`` may read ``surg_envs.registration`` (floor 0) for the env rows.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("surg_envs", "baselines", "agents")

#: (prefix, floor); the longest matching prefix wins
FLOORS = (
    ("surg_envs", 0),
    ("surg_envs.geometry", 0), ("surg_envs.validation", 0), ("surg_envs.results", 0), ("surg_envs.policy", 0),
    ("surg_envs.registration", 0), ("surg_envs.configs", 0),
    ("surg_envs.models", 1), ("surg_envs.sensors", 1), ("surg_envs.physiology", 1), ("surg_envs.tasks", 1),
    ("surg_envs.metrics", 2), ("surg_envs.evaluation", 2),
    ("surg_envs.envs", 3), ("baselines", 3), ("surg_envs.vector", 3),
    ("agents", 4),
    ("surg_envs.app", 5),
)
SIDE_BY_SIDE = ({"surg_envs.envs", "baselines"},)


def floor_of(module: str) -> tuple[int, str]:
    best = max((p for p, _ in FLOORS if module == p or module.startswith(p + ".")), key=len)
    return dict(FLOORS)[best], best


def modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            out[".".join(parts)] = path
    return out


def project_imports(module: str, path: Path) -> list[tuple[int, str]]:
    """(line, imported module) for every import of project code in the file, function-local ones included."""
    tree = ast.parse(path.read_text(), str(path))
    pkg = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                names = [".".join(base + ([node.module] if node.module else []))]
            else:
                names = [node.module or ""]
            # "from surg_envs.geometry import se3" imports the submodule surg_envs.geometry.se3
            names = [f"{n}.{a.name}" if n in mods_cache and f"{n}.{a.name}" in mods_cache else n
                     for n in names for a in node.names]
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "import_module" and node.args \
                and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
            names = [node.args[0].value]
        else:
            continue
        found += [(node.lineno, n) for n in names if n.split(".")[0] in PACKAGES]
    return found


mods_cache = modules()


def violations() -> list[str]:
    bad = []
    for module, path in sorted(mods_cache.items()):
        f_from, p_from = floor_of(module)
        for line, target in project_imports(module, path):
            if module == "baselines.registry" and target.startswith("surg_envs.registration"):
                continue
            f_to, p_to = floor_of(target)
            sideways = any({p_from, p_to} == pair for pair in SIDE_BY_SIDE)
            if f_to > f_from or sideways:
                where = f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}:{line}"
                bad.append(f"{where}: {module} (floor {f_from}) imports {target} (floor {f_to})")
    return bad


def test_no_upward_or_sideways_import():
    bad = violations()
    assert not bad, "layering violations:\n" + "\n".join(bad)


def test_the_scan_sees_function_local_and_dynamic_imports(tmp_path, monkeypatch):
    """The checker itself: a function-local upward import is caught (guards against a scan that sees nothing)."""
    src = tmp_path / "mod.py"
    src.write_text("def f():\n    from baselines.registry import POLICIES\n    import agents.train\n")
    found = [t for _, t in project_imports("surg_envs.envs.fake", src)]
    assert "baselines.registry" in found and "agents.train" in found
    monkeypatch.setitem(mods_cache, "surg_envs.envs.fake", src)
    assert any("surg_envs.envs.fake" in v for v in violations())


@pytest.mark.parametrize("module", ["surg_envs.envs.trocar_teleop", "surg_envs.envs.beating_heart", "surg_envs"])
def test_envs_import_neither_controllers_nor_agents_nor_torch(module):
    code = (f"import sys, {module}; bad = [m for m in ('baselines', 'agents', 'torch') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
