"""Observation layouts declared once: each block's name, size, bounds, unit and meaning.

An env builds its observation from an :class:`ObsLayout`; the observation space, the slices a controller reads
(``policy_params()["obs_layout"]``) and the observation table of the env's docstring all come from it (the table
is checked against the declaration by ``tests/test_conformance.py``). Blocks from shared components (the trocar
arm's sensor and kinematics blocks) and a task's own blocks are concatenated in the order the task chooses.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces


@dataclass(frozen=True)
class ObsBlock:
    """A named, contiguous part of a flat observation. ``low``/``high`` are scalars or ``size``-sequences."""

    name: str
    size: int
    low: float | Sequence[float]
    high: float | Sequence[float]
    unit: str
    meaning: str

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        low = np.broadcast_to(np.asarray(self.low, dtype=np.float64), (self.size,))
        high = np.broadcast_to(np.asarray(self.high, dtype=np.float64), (self.size,))
        return low, high


def symmetric(name: str, size: int, bound, unit: str, meaning: str) -> ObsBlock:
    """A block bounded by ``[-bound, bound]``."""
    b = np.asarray(bound, dtype=np.float64)
    return ObsBlock(name, size, (-b).tolist() if b.ndim else -float(b), b.tolist() if b.ndim else float(b), unit,
                    meaning)


class ObsLayout:
    """An ordered set of :class:`ObsBlock` with their slices into the flat observation."""

    def __init__(self, blocks: Iterable[ObsBlock]):
        self.blocks = tuple(blocks)
        names = [b.name for b in self.blocks]
        if len(set(names)) != len(names):
            raise ValueError(f"observation blocks must have unique names, got {names}")
        self.slices: dict[str, slice] = {}
        start = 0
        for b in self.blocks:
            self.slices[b.name] = slice(start, start + b.size)
            start += b.size
        self.size = start
        lows, highs = zip(*(b.bounds() for b in self.blocks)) if self.blocks else ((), ())
        self.low = np.concatenate(lows).astype(np.float32) if lows else np.zeros(0, np.float32)
        self.high = np.concatenate(highs).astype(np.float32) if highs else np.zeros(0, np.float32)

    def space(self) -> spaces.Box:
        return spaces.Box(self.low, self.high, dtype=np.float32)

    def ranges(self) -> dict[str, tuple[int, int]]:
        """``name -> (start, stop)``: the JSON-friendly form published in ``policy_params()["obs_layout"]``."""
        return {k: (s.start, s.stop) for k, s in self.slices.items()}

    @staticmethod
    def index_text(s: slice) -> str:
        """How the docstring tables write a slice: ``"3"`` or ``"3-5"`` (inclusive)."""
        return str(s.start) if s.stop - s.start == 1 else f"{s.start}-{s.stop - 1}"

    def table(self) -> str:
        """The observation table as Markdown (for docs; the docstrings hold the same rows)."""
        rows = ["| index | name | unit | meaning |", "|---|---|---|---|"]
        rows += [f"| {self.index_text(self.slices[b.name])} | ``{b.name}`` | {b.unit} | {b.meaning} |"
                 for b in self.blocks]
        return "\n".join(rows)
