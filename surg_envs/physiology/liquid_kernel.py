"""Compiled flow sub-step of :class:`surg_envs.physiology.surface_liquid.LiquidLayer` (Numba).

:func:`flow_substep` is the same arithmetic as ``LiquidLayer._flow_substep_numpy`` (the explicit, limited,
conservative face-flux scheme of step 3 of the ``surface_liquid`` module doc), written as loops over the flat
padded arrays so that one sub-step is one pass over memory instead of ~40 NumPy calls. Every floating-point
operation is the one NumPy does, in the same order (no fast-math, no fused multiply-add), so the two give the same
numbers bit for bit; ``tests/test_surface_liquid.py`` checks that on random states, and the CleaningSuction golden
rollouts check it end to end.

At the default 48 x 48 grid a sub-step costs ~10 us here against ~90 us in NumPy. It is compiled on first use
(about a second, once per process, nothing written to disk); where Numba is missing or fails to compile, the layer
keeps the NumPy path (:func:`available` says which one runs). The two per-cell steps (flux limiter, face-flux update)
are :func:`compile_cells`, shared with the batched bounding-box sub-step of ``liquid_batch``.
"""

from __future__ import annotations

import numpy as np

from surg_envs.physiology.lazy_compile import LazyKernel

__all__ = ["available", "compile_cells", "flow_substep"]


def available() -> bool:
    """True when the compiled kernel can be used (Numba importable and the kernel compiled)."""
    return _kernel.get() is not None


def flow_substep(zp: np.ndarray, state: np.ndarray, row: int, beta: float, immobile_depth: float,
                 mobility_depth: float, margin: float, carry: bool) -> None:
    """One flow sub-step in place on ``state`` (``(2, n)``: liquid depth, suspended load, flat padded grid of row
    stride ``row``), terrain ``zp`` (flat padded). Ghost-ring harvesting is left to the caller."""
    _kernel.get()(zp, state, row, beta, immobile_depth, beta / mobility_depth, margin, carry)


def compile_cells():
    """``(surface_weights, limit_weights, face_fluxes)``: the flow sub-step's three per-cell passes over the cells
    ``k0 <= k < k1`` of the flat padded grid (row stride ``row``; x faces ``(k, k + 1)`` for ``k < last_x``, y faces
    ``(k, k + row)`` for ``k < last_y``), Numba functions shared by this module's kernel (all cells) and
    ``liquid_batch``'s bounding-box sub-step (one box row at a time), so both do the same operations in the same
    order. They take a range, not one cell, so that the arrays are passed (reference-counted) once per range rather
    than once per cell (per-cell calls made the sub-step ~5x slower). Imports Numba (raises without it)."""
    from numba import njit

    jit = njit(cache=False, fastmath=False, nogil=True)

    @jit
    def surface_weights(zp, h, H, w, beta, immobile, beta_per_mob, k0, k1):  # pragma: no cover - compiled
        """Free surface ``H = z + h`` and unlimited weight ``w = min(beta (h - immobile)^+ / mobility, beta)``."""
        for k in range(k0, k1):
            H[k] = zp[k] + h[k]
            m = h[k] - immobile
            if m < 0.0:
                m = 0.0
            x = m * beta_per_mob
            w[k] = x if x < beta else beta

    @jit
    def limit_weights(h, H, w, row, last_x, last_y, immobile, margin, k0, k1):  # pragma: no cover - compiled
        """``w[k] *= min(1, margin mobile depth / (w[k] * sum of the downhill drops + 1e-300))``, the drops in NumPy's
        order (right, left, down, up). A cell of weight 0 keeps 0 exactly (the factor is finite: the denominator is at
        least 1e-300)."""
        for k in range(k0, k1):
            d = 0.0
            if k < last_x:
                v = H[k] - H[k + 1]
                if v > 0.0:
                    d = d + v
            if k >= 1:
                v = H[k - 1] - H[k]
                if v < 0.0:
                    d = d - v
            if k < last_y:
                v = H[k] - H[k + row]
                if v > 0.0:
                    d = d + v
            if k >= row:
                v = H[k - row] - H[k]
                if v < 0.0:
                    d = d - v
            d = d * w[k]
            d = d + 1e-300
            m = h[k] - immobile
            if m < 0.0:
                m = 0.0
            r = (m * margin) / d
            if r > 1.0:
                r = 1.0
            w[k] = w[k] * r

    @jit
    def face_fluxes(h, s, H, w, c, row, last_x, last_y, carry, k0, k1):  # pragma: no cover - compiled
        """Each cell's depth (and, with ``carry``, suspended load, clipped at 0) after its four face fluxes ``F = w_up
        (H_k - H_neighbour)``, ``w_up`` the weight (``c``: load weight) of the higher cell (F = 0 on a level face), in
        NumPy's order: -right, +left, -down, +up."""
        for k in range(k0, k1):
            a = h[k]
            b = s[k]
            if k < last_x:
                v = H[k] - H[k + 1]
                j = k if v > 0.0 else k + 1
                a = a - w[j] * v
                if carry:
                    b = b - c[j] * v
            if k >= 1:
                v = H[k - 1] - H[k]
                j = k - 1 if v > 0.0 else k
                a = a + w[j] * v
                if carry:
                    b = b + c[j] * v
            if k < last_y:
                v = H[k] - H[k + row]
                j = k if v > 0.0 else k + row
                a = a - w[j] * v
                if carry:
                    b = b - c[j] * v
            if k >= row:
                v = H[k - row] - H[k]
                j = k - row if v > 0.0 else k
                a = a + w[j] * v
                if carry:
                    b = b + c[j] * v
            h[k] = a
            if carry:
                s[k] = b if b > 0.0 else 0.0

    return surface_weights, limit_weights, face_fluxes


def _compile():
    from numba import njit

    surface_weights, limit_weights, face_fluxes = compile_cells()

    @njit(cache=False, fastmath=False, nogil=True)
    def kernel(zp, state, row, beta, immobile, beta_per_mob, margin, carry):  # pragma: no cover - compiled
        h = state[0]
        s = state[1]
        n = h.size
        last_x = n - 1  # x faces (k, k + 1) for k < last_x; y faces (k, k + row) for k < last_y
        last_y = n - row
        H = np.empty(n)
        w = np.empty(n)
        surface_weights(zp, h, H, w, beta, immobile, beta_per_mob, 0, n)
        limit_weights(h, H, w, row, last_x, last_y, immobile, margin, 0, n)  # flux limiter
        c = np.empty(n if carry else 0)
        if carry:  # suspended load moves at the upwind cell's concentration
            for k in range(n):
                c[k] = (s[k] / (h[k] + 1e-300)) * w[k]
        face_fluxes(h, s, H, w, c, row, last_x, last_y, carry, 0, n)

    return kernel


_kernel = LazyKernel(_compile)
