"""Argument checks that raise a ``ValueError`` naming the parameter and its valid range."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def check_number(name: str, value, lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False,
                 hi_open: bool = False) -> float:
    """Return ``value`` as a float if it is finite and inside the range, else raise ``ValueError``."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    lo_ok = x > lo if lo_open else x >= lo
    hi_ok = x < hi if hi_open else x <= hi
    if not math.isfinite(x) or not lo_ok or not hi_ok:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        raise ValueError(f"{name} must be in {left}{lo:g}, {hi:g}{right}, got {value!r}")
    return x


def check_positive(name: str, value) -> float:
    """A finite number > 0."""
    return check_number(name, value, 0.0, math.inf, lo_open=True, hi_open=True)


def check_range_pair(name: str, value, lo: float, hi: float) -> tuple[float, float]:
    """A ``(low, high)`` pair with ``lo <= low <= high <= hi``."""
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 2:
        raise ValueError(f"{name} must be a (low, high) pair within [{lo:g}, {hi:g}], got {value!r}")
    a = check_number(f"{name}[0]", value[0], lo, hi)
    b = check_number(f"{name}[1]", value[1], lo, hi)
    if a > b:
        raise ValueError(f"{name} must satisfy low <= high within [{lo:g}, {hi:g}], got {value!r}")
    return a, b


def check_choice(name: str, value, choices: Sequence[str]) -> str:
    """One of a fixed set of strings."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {sorted(choices)}, got {value!r}")
    return value


def check_vector(name: str, value, size: int, lo: float = -math.inf, hi: float = math.inf) -> np.ndarray:
    """A finite vector of ``size`` numbers inside ``[lo, hi]`` (a scalar is broadcast)."""
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (size,)).copy()
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number or a sequence of {size} numbers, got {value!r}") from None
    if not np.all(np.isfinite(arr)) or np.any(arr < lo) or np.any(arr > hi):
        raise ValueError(f"{name} must hold {size} finite numbers in [{lo:g}, {hi:g}], got {value!r}")
    return arr


def check_action(action, shape: tuple[int, ...]) -> np.ndarray:
    """Reject NaN/inf actions and wrong shapes; return a float64 copy."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"action must be numeric with shape {shape}, got {action!r}") from None
    if a.shape != shape:
        raise ValueError(f"action must have shape {shape}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"action must be finite (no NaN or inf), got {a}")
    return a
