"""Compile-on-first-use holder for the optional Numba kernels (``liquid_kernel``, ``ecg_kernel``,
``vector/heart_kernel``).

:class:`LazyKernel` wraps a ``compile_fn`` that imports Numba and returns the compiled object(s); nothing is compiled
at import, and a failure (no Numba, no compiler for this platform) is remembered, so the caller's NumPy path runs
from then on without retrying.
"""

from __future__ import annotations

__all__ = ["LazyKernel"]


class LazyKernel:
    """``get()`` returns ``compile_fn()``'s result, computed on the first call and kept, or None where it raised
    (remembered: later calls return None without calling ``compile_fn`` again)."""

    def __init__(self, compile_fn):
        if not callable(compile_fn):
            raise ValueError(f"compile_fn must be callable, got {type(compile_fn).__name__}")
        self._compile_fn = compile_fn
        self._value = None
        self._failed = False

    @property
    def ready(self):
        """The compiled object if it has been compiled already in this process, else None (compiles nothing)."""
        return self._value

    def get(self):
        """The compiled object, or None where compiling failed (now or on an earlier call)."""
        if self._value is None and not self._failed:
            try:
                self._value = self._compile_fn()
            except Exception:  # noqa: BLE001 - no Numba, or no compiler for this platform: the NumPy path runs
                self._failed = True
        return self._value
