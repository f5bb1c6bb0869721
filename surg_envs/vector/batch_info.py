"""``info`` of a batch kept as arrays, returned in Gymnasium's vector convention (``info[key]`` an array over envs,
``info["_key"]`` the mask of envs that set it; nested dicts batched the same way)."""

from __future__ import annotations

import numpy as np


class BatchInfo:
    """Per-key ``(N, ...)`` arrays, filled row by row from single-env ``info`` dicts or written directly.

    The key set, shapes and dtypes come from the first ``info`` dict (the single env's reset info: the suite's envs
    report the same keys at reset, at every step and on an unstable step)."""

    def __init__(self, num_envs: int, template: dict):
        self.num_envs = num_envs
        self.arrays = {k: self._alloc(v) for k, v in template.items()}
        self._mask = np.ones(num_envs, dtype=bool)

    def _alloc(self, value):
        n = self.num_envs
        if isinstance(value, dict):
            return {k: self._alloc(v) for k, v in value.items()}
        if isinstance(value, str):
            return np.full(n, "", dtype=object)
        if isinstance(value, (bool, np.bool_)):
            return np.zeros(n, dtype=bool)
        if isinstance(value, (int, np.integer)):
            return np.zeros(n, dtype=np.int64)
        arr = np.asarray(value)
        return np.zeros((n, *arr.shape), dtype=arr.dtype if arr.dtype.kind == "f" else np.float64)

    def set_row(self, i: int, info: dict) -> None:
        """Copy env ``i``'s single-env ``info`` into row ``i``."""
        _set(self.arrays, i, info)

    def take_rows(self, rows: np.ndarray, src: BatchInfo) -> None:
        """Copy rows ``rows`` of another batch info (same keys) into this one."""
        _take(self.arrays, src.arrays, rows)

    def as_dict(self, mask: np.ndarray | None = None) -> dict:
        """A fresh Gymnasium-style ``info`` dict (copies), every key masked by ``mask`` (default: all envs)."""
        return _export(self.arrays, self._mask if mask is None else mask)


def _set(arrays: dict, i: int, info: dict) -> None:
    for k, arr in arrays.items():
        if isinstance(arr, dict):
            _set(arr, i, info[k])
        else:
            arr[i] = info[k]


def _take(dst: dict, src: dict, rows) -> None:
    for k, arr in dst.items():
        if isinstance(arr, dict):
            _take(arr, src[k], rows)
        else:
            arr[rows] = src[k][rows]


def _export(arrays: dict, mask: np.ndarray) -> dict:
    out = {}
    for k, arr in arrays.items():
        out[k] = _export(arr, mask) if isinstance(arr, dict) else arr.copy()
        out["_" + k] = mask.copy()
    return out
