"""N :class:`~surg_envs.physiology.surface_liquid.LiquidLayer` patches stepped together: the liquid of a vector env.

Every env of the batch has the same grid, cell size, origin and flow constants (one env's ``LiquidLayer`` arguments)
and its own terrain (the organ drawn per episode), state and counters. The state lives in ``(N, ...)`` arrays:
``zp`` ``(N, P)`` padded terrain, ``state`` ``(N, 2, P)`` padded liquid depth and suspended load (``P = (ny + 2)
(nx + 2)``, ghost ring included, the layer's own flat layout), ``c`` ``(N, ny, nx)`` contamination and the
accounting counters ``(N,)`` each (``liquid_in``, ``liquid_sucked``, ...).

:meth:`LiquidBatch.step` advances the rows ``idx`` by one step of the single layer's model (``surface_liquid``
module doc: 1. jet deposit and the removal law ``c *= exp(-k_r q dt / q_ref)``, 2. the flow sub-steps, 3. suction
from the disk under the tip) in one compiled call that loops over the envs (Numba, ``nogil``; with ``nthread > 1``
the rows are split into that many contiguous chunks run on a thread pool, each row's numbers independent of the
split). The arithmetic is the single layer's, operation for operation: its Gaussian footprint, NumPy's pairwise
summation order for every sum fed back into the state or the counters, and :mod:`~surg_envs.physiology.
liquid_kernel`'s flow sub-step restricted to the bounding box of the mobile cells (``h > h_ret``) grown by one
cell, outside which that sub-step changes nothing (every face flux there is ``0 * dH``), and skipped when no cell
is mobile (a patch whose liquid is all held by the tissue costs one scan). So a batch row equals the single layer
stepped with the same inputs bit for bit where Numba's ``exp`` is NumPy's (``tests/test_liquid_batch.py`` checks
it; else to 1e-12). A row is loaded from a single layer after its reset (:meth:`load`: the episode's draw stays
the layer's own code) and can be exported back (:meth:`layer`).

Without Numba the batch falls back to stepping one ``LiquidLayer`` per row (the same numbers, no speed-up).
"""

from __future__ import annotations

import copy
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from surg_envs.physiology import liquid_kernel
from surg_envs.physiology.lazy_compile import LazyKernel
from surg_envs.physiology.surface_liquid import _JET_TRUNCATION, _LIMIT_MARGIN, LiquidLayer

__all__ = ["LiquidBatch", "COUNTERS"]

#: the per-env accounting counters (the ``LiquidLayer`` attributes of the same names), columns of ``counters``
COUNTERS = ("liquid_in", "liquid_sucked", "liquid_outflow", "jet_off_patch", "contamination0", "contaminant_sucked",
            "contaminant_outflow", "time")
_IN, _SUCKED, _OUT, _OFF, _C0, _CSUCKED, _COUT, _TIME = range(len(COUNTERS))
#: the scalar constants a layer must share with the batch to be loaded into it
_SHARED = ("shape", "dx", "origin", "flow_diffusivity", "retention_depth", "mobility_depth", "jet_sigma",
           "removal_rate", "reference_flux", "suction_radius", "suction_rate", "clean_threshold", "boundary",
           "carry_contaminant")


def _get_kernel():
    """The compiled batch step (None without Numba, or where it cannot compile here)."""
    return _batch_kernel.get() if liquid_kernel.available() else None


class LiquidBatch:
    """``num_envs`` liquid patches with the constants of ``layer`` (a :class:`LiquidLayer`; its own state is not
    copied, :meth:`load` does that per row). Rows start dry and clean, with ``layer``'s terrain. ``nthread``
    (default 1): threads the compiled step splits the rows over."""

    def __init__(self, layer: LiquidLayer, num_envs: int, nthread: int = 1):
        if not isinstance(layer, LiquidLayer):
            raise ValueError(f"layer must be a LiquidLayer, got {type(layer).__name__}")
        n = int(num_envs)
        if n < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs!r}")
        self.num_envs = n
        self.template = copy.deepcopy(layer)
        t = self.template
        for k in _SHARED:
            setattr(self, k, getattr(t, k))
        self.cell_area = t.cell_area
        self._immobile = t._immobile_depth
        self.max_stable_dt = t.max_stable_dt
        self.row = t._row
        self.ring = t._ring.astype(np.int64)
        self.x_centres, self.y_centres = t.x_centres.copy(), t.y_centres.copy()
        p = t._zp.size
        self.zp = np.tile(t._zp, (n, 1))
        self.state = np.zeros((n, 2, p))
        self.c = np.zeros((n,) + self.shape)
        self.counters = np.zeros((n, len(COUNTERS)))
        self._kernel = _get_kernel()
        self._rows = None if self._kernel is not None else [copy.deepcopy(t) for _ in range(n)]
        self.nthread = max(1, min(int(nthread), n))
        self._pool = ThreadPoolExecutor(self.nthread) if self.nthread > 1 and self._kernel is not None else None

    def close(self) -> None:
        """Stop the thread pool (if any)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    # ------------------------------------------------------------------ rows
    def load(self, i: int, layer: LiquidLayer) -> None:
        """Copy env ``i``'s terrain, state and counters from a single layer (built with the batch's constants)."""
        for k in _SHARED:
            if getattr(layer, k) != getattr(self, k):
                raise ValueError(f"layer must have the batch's {k} ({getattr(self, k)!r}), got {getattr(layer, k)!r}")
        self.zp[i] = layer._zp
        self.state[i] = layer._state
        self.c[i] = layer._c
        for k, name in enumerate(COUNTERS):
            self.counters[i, k] = getattr(layer, name)
        if self._rows is not None:
            self._rows[i] = copy.deepcopy(layer)

    def layer(self, i: int) -> LiquidLayer:
        """Env ``i`` as a fresh single :class:`LiquidLayer` (a copy: stepping it leaves the batch alone)."""
        if self._rows is not None:
            return copy.deepcopy(self._rows[i])
        out = copy.deepcopy(self.template)
        ny, nx = self.shape
        z = self.zp[i].reshape(ny + 2, nx + 2)[1:-1, 1:-1].copy()
        z.setflags(write=False)
        out.z = z
        out._zp = self.zp[i].copy()
        out._state = self.state[i].copy()
        out._bind_views()
        out._c = self.c[i].copy()
        for k, name in enumerate(COUNTERS):
            setattr(out, name, float(self.counters[i, k]))
        return out

    # ------------------------------------------------------------------ views
    @property
    def depth(self) -> np.ndarray:
        """``(N, ny, nx)`` liquid depth (m), a view into the padded state."""
        ny, nx = self.shape
        return self.state[:, 0].reshape(self.num_envs, ny + 2, nx + 2)[:, 1:-1, 1:-1]

    @property
    def suspended(self) -> np.ndarray:
        ny, nx = self.shape
        return self.state[:, 1].reshape(self.num_envs, ny + 2, nx + 2)[:, 1:-1, 1:-1]

    def counter(self, name: str) -> np.ndarray:
        """``(N,)`` view of one counter (a name of :data:`COUNTERS`)."""
        return self.counters[:, COUNTERS.index(name)]

    # ------------------------------------------------------------------ step
    def step(self, dt: float, idx: np.ndarray, jet: np.ndarray, suction: np.ndarray) -> None:
        """Advance the rows ``idx`` by ``dt`` (s): ``jet`` ``(len(idx), 3)`` rows ``(x, y, flow)`` and ``suction``
        ``(len(idx), 3)`` rows ``(x, y, rate)`` (m, m^3/s); a row with ``flow <= 0`` (``rate <= 0``) or a NaN
        entry has no jet (no suction), as ``LiquidLayer.step(dt, jet=None)``. The inputs come from the env's own
        physics, so only their shapes are checked here; the single layer validates the same inputs."""
        idx = np.ascontiguousarray(idx, dtype=np.int64)
        jet = np.ascontiguousarray(jet, dtype=float)
        suction = np.ascontiguousarray(suction, dtype=float)
        if jet.shape != (len(idx), 3) or suction.shape != (len(idx), 3):
            raise ValueError(f"jet and suction must have shape ({len(idx)}, 3), got {jet.shape} and {suction.shape}")
        dt = float(dt)
        n_sub = self.template.substeps_for(dt)
        if dt == 0.0 or not len(idx):
            return
        if self._rows is not None:
            self._step_layers(dt, idx, jet, suction)
            return
        beta = self.flow_diffusivity * (dt / n_sub) / self.cell_area if self.flow_diffusivity > 0 else 0.0
        t = self.template
        args = (dt, n_sub, beta, self.row, self.shape[0], self.shape[1], self.dx, self.cell_area, t.origin[0],
                t.origin[1], self.x_centres, self.y_centres, self.jet_sigma, _JET_TRUNCATION,
                -self.removal_rate / self.reference_flux, self._immobile, self.mobility_depth, _LIMIT_MARGIN,
                self.carry_contaminant, self.boundary == "outflow", self.ring, self.suction_radius)
        if self._pool is None or len(idx) < 2:
            self._kernel(self.zp, self.state, self.c, self.counters, idx, jet, suction, *args)
            return
        bounds = np.linspace(0, len(idx), min(self.nthread, len(idx)) + 1).astype(int)
        futures = [self._pool.submit(self._kernel, self.zp, self.state, self.c, self.counters, idx[a:b], jet[a:b],
                                     suction[a:b], *args) for a, b in zip(bounds[:-1], bounds[1:])]
        for f in futures:
            f.result()

    def _step_layers(self, dt, idx, jet, suction) -> None:
        """The no-Numba path: the rows' single layers, then their state copied back into the arrays."""
        for r, i in enumerate(idx):
            layer = self._rows[i]
            j, s = jet[r], suction[r]
            layer.step(dt, jet=tuple(j) if j[2] > 0 else None, suction=tuple(s) if s[2] > 0 else None)
            self.state[i] = layer._state
            self.c[i] = layer._c
            for k, name in enumerate(COUNTERS):
                self.counters[i, k] = getattr(layer, name)

    # ------------------------------------------------------------------ queries (NumPy over the batch)
    def volume(self, idx=slice(None)) -> np.ndarray:
        """``(n,)`` liquid on each patch (m^3)."""
        return self.depth[idx].sum(axis=(1, 2)) * self.cell_area

    def coverage(self, masks: np.ndarray, idx=slice(None)) -> np.ndarray:
        """``(n,)`` fraction of each row's ``masks`` cells (``(n, ny, nx)`` boolean, none empty) that are clean
        (``c < clean_threshold``)."""
        clean = np.count_nonzero((self.c[idx] < self.clean_threshold) & masks, axis=(1, 2))
        return clean / np.count_nonzero(masks, axis=(1, 2))

    def spill_outside(self, masks: np.ndarray, idx=slice(None)) -> np.ndarray:
        """``(n,)`` liquid (m^3) on the cells outside each row's region ``masks``."""
        return np.where(masks, 0.0, self.depth[idx]).sum(axis=(1, 2)) * self.cell_area


def _compile():
    from numba import njit

    surface_weights, limit_weights, face_fluxes = liquid_kernel.compile_cells()

    @njit(cache=False, fastmath=False, nogil=True)
    def pairwise(a, lo, n):  # pragma: no cover - compiled; NumPy's pairwise summation of a[lo:lo + n]
        if n < 8:
            res = 0.0
            for i in range(lo, lo + n):
                res += a[i]
            return res
        if n <= 128:
            r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
            r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
            i = 8
            while i < n - (n % 8):
                r0 += a[lo + i]
                r1 += a[lo + i + 1]
                r2 += a[lo + i + 2]
                r3 += a[lo + i + 3]
                r4 += a[lo + i + 4]
                r5 += a[lo + i + 5]
                r6 += a[lo + i + 6]
                r7 += a[lo + i + 7]
                i += 8
            res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
            while i < n:
                res += a[lo + i]
                i += 1
            return res
        n2 = n // 2
        n2 -= n2 % 8
        return pairwise(a, lo, n2) + pairwise(a, lo + n2, n - n2)

    @njit(cache=False, fastmath=False, nogil=True)
    def gaussian(centre, sigma, trunc, x0, dx, n, g):  # pragma: no cover - surface_liquid._gaussian_weights
        half = trunc * sigma
        lo = int(np.floor((centre - half - x0) / dx))
        hi = max(int(np.floor((centre + half - x0) / dx)) + 1, lo + 1)
        c = (centre - x0) / dx
        m = hi - lo
        off = (lo + 0.5) - c
        u0 = np.floor(c) + 0.5 - c
        k = (0.5 * dx * dx) / (sigma * sigma)
        for q in range(m):
            u = q + off
            g[q] = np.exp((u0 * u0 - u * u) * k)
        s = pairwise(g, 0, m)
        for q in range(m):
            g[q] = g[q] / s
        a = min(max(lo, 0), n)
        b = min(max(hi, 0), n)
        return a, b, a - lo

    @njit(cache=False, fastmath=False, nogil=True)
    def window(lo, hi, x0, dx, n):  # pragma: no cover - surface_liquid._window
        a = max(int(np.floor((lo - x0) / dx)), 0)
        b = min(int(np.floor((hi - x0) / dx)) + 1, n)
        return a, max(a, b)

    @njit(cache=False, fastmath=False, nogil=True)
    def box_substep(zp, h, s, row, beta, immobile, beta_per_mob, margin, carry, H, w, c):  # pragma: no cover
        """``liquid_kernel.flow_substep`` restricted to the cells it can change: only a mobile cell (``h >
        immobile``) sends, so a cell farther than one cell from every mobile one keeps its numbers exactly (each of
        its face fluxes is ``0 * dH``). The same operations in the same order on the bounding box of the mobile
        cells grown by one (H, w, c over two more rows); False (and nothing done) when no cell is mobile."""
        n = h.size
        nrow = n // row
        r0, r1, c0, c1 = nrow, -1, row, -1
        for k in range(n):
            if h[k] > immobile:
                i, j = k // row, k % row
                r0, r1 = min(r0, i), max(r1, i)
                c0, c1 = min(c0, j), max(c1, j)
        if r1 < 0:
            return False
        last_x = n - 1
        last_y = n - row
        fa, fb = max(r0 - 2, 0) * row, min(r1 + 3, nrow) * row  # rows whose H, w, c the box reads
        surface_weights(zp, h, H, w, beta, immobile, beta_per_mob, fa, fb)
        for i in range(r0, r1 + 1):  # flux limiter (a cell of weight 0 keeps 0)
            limit_weights(h, H, w, row, last_x, last_y, immobile, margin, i * row + c0, i * row + c1 + 1)
        if carry:
            for k in range(fa, fb):
                c[k] = (s[k] / (h[k] + 1e-300)) * w[k]
        for i in range(max(r0 - 1, 0), min(r1 + 2, nrow)):
            k0 = i * row
            face_fluxes(h, s, H, w, c, row, last_x, last_y, carry, k0 + max(c0 - 1, 0), k0 + min(c1 + 2, row))
        return True

    @njit(cache=False, fastmath=False, nogil=True)
    def step(zp, state, cont, counters, idx, jet, suction, dt, n_sub, beta, row, ny, nx, dx, area, x0, y0, xc, yc,
             sigma, trunc, wash, immobile, mobility, margin, carry, outflow, ring, radius):  # pragma: no cover
        width = int(2 * trunc * sigma / dx) + 4
        gy = np.empty(width)
        gx = np.empty(width)
        dep = np.empty(width * width)
        ring_h = np.empty(ring.size)
        ring_s = np.empty(ring.size)
        disk_k = np.empty(ny * nx, dtype=np.int64)
        disk_v = np.empty(ny * nx)
        removed = np.empty(ny * nx)
        buf_h = np.zeros(zp.shape[1])
        buf_w = np.zeros(zp.shape[1])
        buf_c = np.zeros(zp.shape[1])
        for r in range(idx.size):
            e = idx[r]
            h = state[e, 0]
            s = state[e, 1]
            c = cont[e]
            cnt = counters[e]
            # 1. irrigation (LiquidLayer._irrigate)
            flow = jet[r, 2]
            if flow > 0.0:
                i0, i1, oy = gaussian(jet[r, 1], sigma, trunc, y0, dx, ny, gy)
                j0, j1, ox = gaussian(jet[r, 0], sigma, trunc, x0, dx, nx, gx)
                scale = flow * dt / area
                ni, nj = i1 - i0, j1 - j0
                for a in range(ni):
                    ga = gy[oy + a] * scale
                    for b in range(nj):
                        dep[a * nj + b] = ga * gx[ox + b]
                deposited = pairwise(dep, 0, ni * nj) * area if ni * nj > 0 else 0.0
                cnt[0] += deposited
                cnt[3] += max(flow * dt - deposited, 0.0)
                for a in range(ni):
                    base = (i0 + a + 1) * row + 1 + j0
                    for b in range(nj):
                        d = dep[a * nj + b]
                        h[base + b] += d
                        w = np.exp(d * wash)
                        w = 1.0 - w
                        w = w * c[i0 + a, j0 + b]
                        c[i0 + a, j0 + b] -= w
                        s[base + b] += w
            # 2. flow (LiquidLayer._flow_substep, the compiled kernel, then the ghost ring's outflow)
            if beta > 0.0:
                for _ in range(n_sub):
                    if not box_substep(zp[e], h, s, row, beta, immobile, beta / mobility, margin, carry, buf_h, buf_w,
                                       buf_c):
                        break  # nothing mobile: this sub-step and the next ones change nothing
                    if outflow:
                        for q in range(ring.size):
                            ring_h[q] = h[ring[q]]
                            ring_s[q] = s[ring[q]]
                        cnt[2] += pairwise(ring_h, 0, ring.size) * area
                        cnt[6] += pairwise(ring_s, 0, ring.size) * area
                        for q in range(ring.size):
                            h[ring[q]] = 0.0
                            s[ring[q]] = 0.0
            # 3. suction (LiquidLayer._suck)
            rate = suction[r, 2]
            if rate > 0.0:
                x, y = suction[r, 0], suction[r, 1]
                i0, i1 = window(y - radius, y + radius, y0, dx, ny)
                j0, j1 = window(x - radius, x + radius, x0, dx, nx)
                if i1 > i0 and j1 > j0:
                    ti, tj = (y - y0) / dx, (x - x0) / dx
                    tip = i0 <= ti < i1 and j0 <= tj < j1
                    ti_k, tj_k = (int(ti), int(tj)) if tip else (-1, -1)
                    m = 0
                    for a in range(i0, i1):
                        for b in range(j0, j1):
                            yy = yc[a] - y
                            xx = xc[b] - x
                            if yy * yy + xx * xx <= radius * radius or (a == ti_k and b == tj_k):
                                k = (a + 1) * row + 1 + b
                                disk_k[m] = k
                                disk_v[m] = h[k]
                                m += 1
                    available = pairwise(disk_v, 0, m) * area
                    if available > 0.0:
                        keep = max(0.0, 1.0 - rate * dt / available)
                        for q in range(m):
                            removed[q] = disk_v[q] * (1.0 - keep) if keep != 0.0 else disk_v[q]
                            h[disk_k[q]] = disk_v[q] - removed[q]
                        cnt[1] += pairwise(removed, 0, m) * area
                        for q in range(m):
                            disk_v[q] = s[disk_k[q]]
                            removed[q] = disk_v[q] * (1.0 - keep) if keep != 0.0 else disk_v[q]
                            s[disk_k[q]] = disk_v[q] - removed[q]
                        cnt[5] += pairwise(removed, 0, m) * area
            cnt[7] += dt

    return step


_batch_kernel = LazyKernel(_compile)
