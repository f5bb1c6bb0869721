"""Argument checks that raise a one-line ``ValueError`` naming the parameter and its valid range.

Types are checked, not coerced: a boolean must be a boolean (``privileged='false'`` is an error, not True), a number
must be a real number (not a string, not a bool), an integer must be integral. NumPy scalars and arrays are accepted
wherever a Python number or sequence is; a lower-precision NumPy float (``np.float32(0.002)``) stands for the
decimal it prints as, so that it is not rejected for exceeding a bound by its rounding error.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def _as_float(name: str, value) -> float:
    """A real number as a Python float (NumPy scalars and 0-d arrays included); bools and strings rejected."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    if isinstance(value, (bool, np.bool_, str, bytes)) or not isinstance(value, (int, float, np.integer,
                                                                                  np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r} ({type(value).__name__})")
    if isinstance(value, np.floating) and np.finfo(value.dtype).bits < 64:
        return float(str(value))  # np.float32(0.002) -> 0.002, the decimal it stands for
    return float(value)


def check_number(name: str, value, lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False,
                 hi_open: bool = False) -> float:
    """Return ``value`` as a float if it is a finite real number inside the range, else raise ``ValueError``."""
    x = _as_float(name, value)
    lo_ok = x > lo if lo_open else x >= lo
    hi_ok = x < hi if hi_open else x <= hi
    if not math.isfinite(x) or not lo_ok or not hi_ok:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        raise ValueError(f"{name} must be in {left}{lo:g}, {hi:g}{right}, got {value!r}")
    return x


def check_positive(name: str, value, minimum: float | None = None) -> float:
    """A finite number > 0 (or ``>= minimum`` when given: a floor below which the parameter is meaningless)."""
    if minimum is not None:
        return check_number(name, value, minimum, math.inf, hi_open=True)
    return check_number(name, value, 0.0, math.inf, lo_open=True, hi_open=True)


def check_int(name: str, value, lo: float = -math.inf, hi: float = math.inf) -> int:
    """An integral number (``640``, ``np.int64(640)``, ``640.0``) inside ``[lo, hi]``; ``640.5`` and ``True`` are
    errors."""
    x = check_number(name, value, lo, hi)
    if x != int(x):
        raise ValueError(f"{name} must be an integer in [{lo:g}, {hi:g}], got {value!r}")
    return int(x)


def check_bool(name: str, value) -> bool:
    """A boolean (``True``/``False`` or a NumPy bool); strings such as ``'false'`` and numbers are errors."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ValueError(f"{name} must be True or False, got {value!r} ({type(value).__name__})")


def _is_sequence(value) -> bool:
    return (isinstance(value, np.ndarray) and value.ndim == 1) or (
        isinstance(value, Sequence) and not isinstance(value, (str, bytes)))


def check_range_pair(name: str, value, lo: float, hi: float) -> tuple[float, float]:
    """A ``(low, high)`` pair with ``lo <= low <= high <= hi``."""
    if not _is_sequence(value) or len(value) != 2:
        raise ValueError(f"{name} must be a (low, high) pair within [{lo:g}, {hi:g}], got {value!r}")
    a = check_number(f"{name}[0]", value[0], lo, hi)
    b = check_number(f"{name}[1]", value[1], lo, hi)
    if a > b:
        raise ValueError(f"{name} must satisfy low <= high within [{lo:g}, {hi:g}], got {value!r}")
    return a, b


def check_choice(name: str, value, choices: Sequence[str]) -> str:
    """One of a fixed set of strings."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {sorted(choices)}, got {value!r}")
    return value


def check_vector(name: str, value, size: int, lo: float = -math.inf, hi: float = math.inf) -> np.ndarray:
    """A finite vector of ``size`` numbers inside ``[lo, hi]`` (a scalar is broadcast)."""
    try:
        raw = np.asarray(value)
        if raw.dtype.kind not in "iuf":  # strings, bools, objects
            raise TypeError
        arr = np.broadcast_to(raw.astype(float), (size,)).copy()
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
