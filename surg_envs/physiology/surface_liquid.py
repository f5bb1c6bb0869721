"""Irrigation liquid and contamination on a surface patch: a height-field model for CleaningSuction-v0 (issue 13).

The patch is a regular grid of ``ny x nx`` square cells (default 48 x 48) of side ``cell_size`` (m) over a terrain
height field ``z[i, j]`` (m, sampled at the cell centres; row ``i`` is ``y``, column ``j`` is ``x``). The centre of
cell ``(i, j)`` is ``(x0 + (j + 1/2) dx, y0 + (i + 1/2) dx)`` with ``(x0, y0) = origin``. Three fields are kept:

* ``depth`` ``h`` (m): liquid depth; cell volume ``h dx^2``.
* ``contamination`` ``c`` (dimensionless, in ``[0, 1]``): fraction of the cell's tissue covered by blood / debris.
* ``suspended`` ``s`` (same unit as ``c``, per cell area, may exceed 1): contamination washed off and carried by the
  liquid.

One control step, :meth:`LiquidLayer.step` ``(dt, jet, suction)``, applies in this order:

1. **Irrigation.** A jet of flow ``Q`` (m^3/s) hitting ``(xj, yj)`` deposits ``Q dt`` over a circular Gaussian
   footprint of standard deviation ``jet_sigma`` (m): the Gaussian sampled at the cell centres within
   ``+-5 jet_sigma`` of the impact and normalised over that window (cells beyond the patch edge included), so a jet
   wholly on the patch deposits exactly ``Q dt``; the share that falls beyond the patch edge is counted in
   ``jet_off_patch`` and is not liquid on the surface.
2. **Contamination removal** (exponential in the local fluence)::

       dc/dt = -k_r (q / q_ref) c        =>   c(t + dt) = c(t) exp(-k_r q dt / q_ref)

   with ``q`` (m/s) the jet's areal flux on the cell (deposited depth per second), ``k_r = removal_rate`` (1/s) and
   ``q_ref = reference_flux`` (m/s). Equivalently ``c = c0 exp(-Phi / phi_e)`` with the accumulated fluence
   ``Phi = integral q dt`` (m) and the e-folding fluence ``phi_e = q_ref / k_r``: the longer the jet dwells and the
   stronger it is, the cleaner. The removed amount ``c(t) - c(t + dt)`` goes into ``suspended`` (carried by the
   liquid; it never redeposits).
3. **Flow** down the free surface ``H = z + h`` between 4-neighbours (a diffusive-wave / lubrication-type law)::

       flux per unit width  q_f = -D0 m(h_up) grad H,      m(h) = clip((h - h_ret) / h_mob, 0, 1)

   ``D0 = flow_diffusivity`` (m^2/s); ``m`` is the mobility of the upwind cell (the one with the higher ``H``):
   a film thinner than ``h_ret = retention_depth`` (m) is held by the tissue (wetting) and does not flow, and the
   mobility saturates at depth ``h_ret + h_mob`` (``mobility_depth``). The explicit scheme transfers, across each
   face and sub-step ``tau``, the depth ``F = beta m_up lim_up (H_up - H_down)`` with ``beta = D0 tau / dx^2 <= 1/4``
   (the step is split into ``ceil(dt / max_stable_dt)`` equal sub-steps, ``max_stable_dt = dx^2 / (4 D0)``).
   ``lim`` is the flux limiter: a cell never sends more than ``(1 - 1e-9)`` of its mobile depth ``h - h_ret``, so no
   cell goes negative (a depth below 1e-30 m never flows, even with ``h_ret = 0``, so the margin is not lost to
   subnormal round-off; the suspended load is clipped at 0 after the sub-step, which removes at most a few
   subnormal ulps). Every face flux is subtracted from one cell and added to its neighbour, so volume is conserved
   to round-off; each ``H`` becomes a convex combination of itself and its neighbours (weights ``<= 1/4``), so the
   scheme is monotone (no overshoot, no oscillation). A pool on a flat patch spreads symmetrically until it is
   a film of depth ``<= h_ret`` (its centroid does not move); on a slope it runs downhill. Suspended contamination is
   carried with the face fluxes at the upwind cell's concentration ``s / h``.

   Boundaries: ``"closed"`` (no flux through the patch edge) or ``"outflow"`` (default): each edge cell also drains,
   with the same law, into a dry ghost cell whose terrain is extrapolated linearly (``2 z_edge - z_inner``); the
   drained liquid and suspended contamination are counted in ``outflow`` / ``contaminant_outflow`` (spilled off the
   patch).
4. **Suction.** Liquid in the cells whose centre lies within ``suction_radius`` (m) of the tip ``(xs, ys)`` (and the
   cell under the tip when it is on the patch) is removed at ``rate`` (m^3/s, default ``suction_rate``), never more
   than present: every cell of the disk loses the same fraction ``min(1, rate dt / V_disk)``. Suspended contamination
   leaves with the liquid, at the same fraction.

Accounting, to round-off (checked by :meth:`LiquidLayer.conservation_error`)::

    liquid_in        == volume() + liquid_sucked + liquid_outflow
    contamination0   == surface + suspended + contaminant_sucked + contaminant_outflow    (all in m^2 of cover)

Nothing ever goes negative or NaN: inputs are validated (``ValueError`` naming the parameter and its range), the
removal factor is ``exp(-x) in (0, 1]``, the flux limiter keeps ``h >= 0``, suction scales by a factor in ``[0, 1]``.
Everything is deterministic; the only randomness (initial contamination blotches in :meth:`LiquidLayer.reset`) comes
from the ``np.random.Generator`` passed in. The cost is a few dozen vectorised NumPy operations per sub-step (one
sub-step at the defaults with ``dt = 0.01 s`` and ``dx >= 2 mm``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from surg_envs.physiology import liquid_kernel
from surg_envs.validation import check_choice, check_number, check_positive

__all__ = ["LiquidLayer", "Pool", "DEFAULT_SHAPE", "GRAVITY", "SALINE_KINEMATIC_VISCOSITY", "lubrication_diffusivity",
           "thin_film_constants"]

DEFAULT_SHAPE = (48, 48)
"""Default grid (rows ``ny`` along ``y``, columns ``nx`` along ``x``)."""

GRAVITY = 9.81  # m/s^2
#: m^2/s: 0.9 % saline at 20 C (dynamic viscosity ~1.0 mPa s, density ~1005 kg/m^3); ~0.7e-6 at 37 C
SALINE_KINEMATIC_VISCOSITY = 1.0e-6


def lubrication_diffusivity(depth: float, nu: float = SALINE_KINEMATIC_VISCOSITY, g: float = GRAVITY) -> float:
    """``g h^3 / (3 nu)`` (m^2/s): the flux law of a gravity-driven thin film in the lubrication approximation
    (Newtonian liquid, no slip on the tissue, stress-free surface, surface tension neglected: Nusselt's film flux
    ``g h^3 sin(theta) / (3 nu)`` on a slope), ``q = -(g h^3 / 3 nu) grad(z + h)`` per unit width, written as this module's
    ``q_f = -D(h) grad H``. At ``h = 1 mm``: 3.3e-3 m^2/s for saline at 20 C."""
    return g * depth ** 3 / (3.0 * nu)


def thin_film_constants(saturation_depth: float, retention_depth: float,
                        nu: float = SALINE_KINEMATIC_VISCOSITY) -> dict[str, float]:
    """``LiquidLayer`` flow constants from the lubrication law: the linear mobility ramp from ``retention_depth`` to
    ``saturation_depth`` (m) with ``D0 = g h_s^3 / (3 nu)``, i.e. the model's diffusivity equals the thin-film one
    at the saturation depth (above it, lower; below it, the ramp lies above the cubic law down to ~h_s / 2)."""
    if not 0.0 <= retention_depth < saturation_depth:
        raise ValueError(f"saturation_depth must exceed retention_depth >= 0, got {saturation_depth!r} and "
                         f"{retention_depth!r}")
    return {"flow_diffusivity": lubrication_diffusivity(saturation_depth, nu),
            "retention_depth": retention_depth, "mobility_depth": saturation_depth - retention_depth}

_LIMIT_MARGIN = 1.0 - 1e-9  # a cell sends at most this fraction of its mobile depth per sub-step
_MAX_SUBSTEPS = 10_000
_JET_TRUNCATION = 5.0  # footprint half-width, in jet_sigma

# colours for colour_map (linear RGB in [0, 1])
_BLOOD_RGB = np.array([0.45, 0.10, 0.05])
_LIQUID_RGB = np.array([0.55, 0.75, 0.95])
_DIRTY_LIQUID_RGB = np.array([0.70, 0.35, 0.30])


@dataclass(frozen=True)
class Pool:
    """A connected (4-neighbour) set of cells deeper than a threshold: ``volume`` (m^3), volume-weighted
    ``centroid`` ``(x, y)`` (m), ``n_cells``, ``max_depth`` (m)."""

    volume: float
    centroid: tuple[float, float]
    n_cells: int
    max_depth: float


def _check_grid(name: str, arr, shape: tuple[int, int] | None = None) -> np.ndarray:
    """A finite 2-D float array (of ``shape`` when given)."""
    try:
        a = np.array(arr, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 2-D array of numbers, got {type(arr).__name__}") from None
    if a.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array, got shape {a.shape}")
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return a


def _check_mask(name: str, mask, shape: tuple[int, int]) -> np.ndarray:
    """A boolean array of the grid's shape."""
    m = np.asarray(mask)
    if m.shape != shape:
        raise ValueError(f"{name} must be a boolean array of shape {shape}, got shape {m.shape}")
    if m.dtype != bool:
        if not np.isin(m, (0, 1)).all():
            raise ValueError(f"{name} must be boolean (or 0/1), got dtype {m.dtype}")
        m = m.astype(bool)
    return m


def _gaussian_weights(centre: float, sigma: float, x0: float, dx: float, n: int) -> tuple[int, int, np.ndarray]:
    """Per-cell shares of a 1-D Gaussian ``N(centre, sigma^2)`` on the cells ``[0, n)`` of an axis (origin ``x0``,
    cell ``dx``): sampled at the centres of the cells within ``+-5 sigma`` (the nearest cell at least; cells beyond the
    patch edge included, virtually), normalised to sum 1 over that window, then cut to the patch. Returns
    ``(a, b, w)``: the patch cells ``[a, b)`` and their shares (sum ``<= 1``; empty when the window misses)."""
    half = _JET_TRUNCATION * sigma
    lo = math.floor((centre - half - x0) / dx)
    hi = max(math.floor((centre + half - x0) / dx) + 1, lo + 1)
    # offsets from the centre in cells; the nearest cell centre is at |u0| <= 1/2 (largest weight exp(0) = 1, so the
    # window never underflows to all zeros)
    c = (centre - x0) / dx
    u = np.arange(hi - lo) + (lo + 0.5 - c)
    u0 = math.floor(c) + 0.5 - c
    g = np.exp((u0 * u0 - u * u) * (0.5 * dx * dx / (sigma * sigma)))
    g /= g.sum()
    a, b = min(max(lo, 0), n), min(max(hi, 0), n)
    return a, b, g[a - lo:b - lo]


def _number(name: str, value, lo: float, hi: float) -> float:
    """Fast path of ``check_number`` for the per-step inputs (NaN fails the comparison and gets the full message)."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = math.nan
    if lo <= x <= hi:
        return x
    return check_number(name, value, lo, hi)


def _length(value) -> int:
    """Length of a flat sequence of numbers (-1 for anything else)."""
    if isinstance(value, np.ndarray):
        return value.size if value.ndim == 1 else -1
    return len(value) if isinstance(value, (tuple, list)) else -1


def _window(lo: float, hi: float, x0: float, dx: float, n: int) -> tuple[int, int]:
    """Index range ``[a, b)`` of the cells along one axis that intersect ``[lo, hi]`` (possibly empty)."""
    a = max(int(math.floor((lo - x0) / dx)), 0)
    b = min(int(math.floor((hi - x0) / dx)) + 1, n)
    return a, max(a, b)


def _block_mean(field: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Mean of ``field`` over a ``shape`` partition of the grid into near-equal blocks."""
    ny, nx = field.shape
    rows = (np.arange(shape[0]) * ny) // shape[0]
    cols = (np.arange(shape[1]) * nx) // shape[1]
    sums = np.add.reduceat(np.add.reduceat(field, rows, axis=0), cols, axis=1)
    counts = np.outer(np.diff(np.append(rows, ny)), np.diff(np.append(cols, nx)))
    return sums / counts


def _label_components(mask: np.ndarray) -> np.ndarray:
    """4-connected component labels of ``mask`` (-1 outside) by min-label propagation."""
    big = mask.size
    lab = np.where(mask, np.arange(mask.size).reshape(mask.shape), big)
    while True:
        new = lab.copy()
        np.minimum(new[1:, :], lab[:-1, :], out=new[1:, :])
        np.minimum(new[:-1, :], lab[1:, :], out=new[:-1, :])
        np.minimum(new[:, 1:], lab[:, :-1], out=new[:, 1:])
        np.minimum(new[:, :-1], lab[:, 1:], out=new[:, :-1])
        new[~mask] = big
        if np.array_equal(new, lab):
            break
        lab = new
    lab[~mask] = -1
    return lab


class LiquidLayer:
    """Liquid depth, contamination and suspended-contamination fields on a height-field patch (see module doc).

    Parameters (SI units; each is checked and a bad one raises a one-line ``ValueError`` naming it and its range):

    ``heights``: terrain ``z`` (m) at the cell centres, shape ``(ny, nx)`` with ``4 <= ny, nx <= 1024`` (default
    grid :data:`DEFAULT_SHAPE`, see :meth:`flat`), finite. ``cell_size``: ``dx`` in ``[1e-5, 0.1]`` m. ``origin``:
    ``(x0, y0)`` of the patch corner (m). ``flow_diffusivity``: ``D0`` in ``[0, 1]`` m^2/s (1e-4). ``retention_depth``:
    ``h_ret`` in ``[0, 0.01]`` m (2e-4). ``mobility_depth``: ``h_mob`` in ``(0, 0.1]`` m (1e-3). ``jet_sigma`` in
    ``[1e-5, 1]`` m (4e-3). ``removal_rate``: ``k_r`` in ``[0, 1e3]`` 1/s (1.0). ``reference_flux``: ``q_ref`` in
    ``(0, 10]`` m/s (5e-3). ``suction_radius`` in ``(0, 1]`` m (5e-3). ``suction_rate`` in ``[0, 1e-2]`` m^3/s (5e-6).
    ``clean_threshold`` in ``(0, 1)`` (0.05): a cell is clean when ``c < clean_threshold``. ``boundary``:
    ``"outflow"`` or ``"closed"``. ``carry_contaminant`` (True): transport the suspended load with the liquid
    (False: it stays where it was washed off, which saves about a third of a flow sub-step; suction still removes
    it with the liquid). ``kernel``: ``"auto"`` (default: the compiled Numba sub-step of
    :mod:`surg_envs.physiology.liquid_kernel` when Numba is installed, else NumPy), ``"numba"`` or ``"numpy"``;
    the two give identical numbers, the compiled one is ~8x faster at the default grid.
    """

    def __init__(self, heights, cell_size: float, origin=(0.0, 0.0), *, flow_diffusivity: float = 1e-4,
                 retention_depth: float = 2e-4, mobility_depth: float = 1e-3, jet_sigma: float = 4e-3,
                 removal_rate: float = 1.0, reference_flux: float = 5e-3, suction_radius: float = 5e-3,
                 suction_rate: float = 5e-6, clean_threshold: float = 0.05, boundary: str = "outflow",
                 carry_contaminant: bool = True, kernel: str = "auto"):
        z = _check_grid("heights", heights)
        if not (4 <= z.shape[0] <= 1024 and 4 <= z.shape[1] <= 1024):
            raise ValueError(f"heights must have shape (ny, nx) with 4 <= ny, nx <= 1024, got {z.shape}")
        self.z = z
        self.z.setflags(write=False)
        self.shape: tuple[int, int] = z.shape
        self.dx = check_number("cell_size", cell_size, 1e-5, 0.1)
        self.cell_area = self.dx * self.dx
        if np.ndim(origin) != 1 or np.size(origin) != 2:
            raise ValueError(f"origin must be an (x0, y0) pair of finite numbers in m, got {origin!r}")
        self.origin = (check_number("origin[0]", origin[0]), check_number("origin[1]", origin[1]))
        self.flow_diffusivity = check_number("flow_diffusivity", flow_diffusivity, 0.0, 1.0)
        self.retention_depth = check_number("retention_depth", retention_depth, 0.0, 0.01)
        self.mobility_depth = check_number("mobility_depth", mobility_depth, 0.0, 0.1, lo_open=True)
        self.jet_sigma = check_number("jet_sigma", jet_sigma, 1e-5, 1.0)
        self.removal_rate = check_number("removal_rate", removal_rate, 0.0, 1e3)
        self.reference_flux = check_number("reference_flux", reference_flux, 0.0, 10.0, lo_open=True)
        self.suction_radius = check_number("suction_radius", suction_radius, 0.0, 1.0, lo_open=True)
        self.suction_rate = check_number("suction_rate", suction_rate, 0.0, 1e-2)
        self.clean_threshold = check_number("clean_threshold", clean_threshold, 0.0, 1.0, lo_open=True, hi_open=True)
        self.boundary = check_choice("boundary", boundary, ("outflow", "closed"))
        if not isinstance(carry_contaminant, (bool, np.bool_)):
            raise ValueError(f"carry_contaminant must be True or False, got {carry_contaminant!r}")
        self.carry_contaminant = bool(carry_contaminant)
        kernel = check_choice("kernel", kernel, ("auto", "numba", "numpy"))
        if kernel == "numba" and not liquid_kernel.available():
            raise ValueError("kernel='numba' needs numba (pip install numba); use kernel='auto' or 'numpy'")
        #: which flow sub-step runs: "numba" (compiled, liquid_kernel) or "numpy"; both give the same numbers
        self.kernel = "numpy" if kernel == "numpy" or not liquid_kernel.available() else "numba"
        # liquid thinner than this never flows; >= 1e-30 m so the limiter's relative margin is not lost to subnormals
        self._immobile_depth = max(self.retention_depth, 1e-30)
        self.max_stable_dt = (0.25 * self.cell_area / self.flow_diffusivity if self.flow_diffusivity > 0
                              else math.inf)
        ny, nx = self.shape
        x0, y0 = self.origin
        self.x_edges = x0 + self.dx * np.arange(nx + 1)
        self.y_edges = y0 + self.dx * np.arange(ny + 1)
        self.x_centres = x0 + self.dx * (np.arange(nx) + 0.5)
        self.y_centres = y0 + self.dx * (np.arange(ny) + 0.5)
        self._build_padded_storage(z)
        self._c = np.zeros(self.shape)
        self._reset_counters(0.0)

    def _build_padded_storage(self, z: np.ndarray) -> None:
        """Liquid and suspended load live in flat ``(ny + 2) (nx + 2)`` arrays with a ring of ghost cells, so a flow
        sub-step is a few contiguous vector operations; ``_h`` / ``_s`` are the interior views.

        Ghost terrain: ``2 z_edge - z_inner`` (linear extrapolation) for ``"outflow"``, a 1 km wall for ``"closed"``.
        Ghost cells are dry at the start of every sub-step, so they never send; with ``"outflow"`` what they receive
        is counted and removed after each sub-step."""
        ny, nx = self.shape
        zp = np.zeros((ny + 2, nx + 2))
        zp[1:-1, 1:-1] = z
        if self.boundary == "outflow":
            zp[1:-1, 0], zp[1:-1, -1] = 2 * z[:, 0] - z[:, 1], 2 * z[:, -1] - z[:, -2]
            zp[0, 1:-1], zp[-1, 1:-1] = 2 * z[0, :] - z[1, :], 2 * z[-1, :] - z[-2, :]
        else:
            zp[0, :] = zp[-1, :] = zp[:, 0] = zp[:, -1] = 1e3
        interior = np.zeros((ny + 2, nx + 2), dtype=bool)
        interior[1:-1, 1:-1] = True
        self._row = nx + 2  # flat offset between vertically adjacent cells
        self._zp = zp.ravel()
        self._ring = np.flatnonzero(~interior.ravel())
        self._state = np.zeros((2, self._zp.size))  # rows: liquid depth, suspended load (one array: fewer ops)
        self._bind_views()

    _VIEWS = ("_hp", "_sp", "_h", "_s")

    def _bind_views(self) -> None:
        """The flat and interior views into ``_state`` (rebuilt after unpickling: pickle and deepcopy do not keep
        views of one array)."""
        ny, nx = self.shape
        self._hp, self._sp = self._state[0], self._state[1]
        self._h = self._hp.reshape(ny + 2, nx + 2)[1:-1, 1:-1]
        self._s = self._sp.reshape(ny + 2, nx + 2)[1:-1, 1:-1]

    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items() if k not in self._VIEWS}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._bind_views()

    # ------------------------------------------------------------------ construction helpers
    @classmethod
    def flat(cls, shape: tuple[int, int] = DEFAULT_SHAPE, cell_size: float = 2.5e-3, slope=(0.0, 0.0),
             **kwargs) -> LiquidLayer:
        """A plane patch ``z = sx x + sy y`` (``slope = (sx, sy)``, dimensionless) with its corner at the origin."""
        if np.ndim(shape) != 1 or len(shape) != 2:
            raise ValueError(f"shape must be an (ny, nx) pair of ints in [4, 1024], got {shape!r}")
        ny = int(check_number("shape[0]", shape[0], 4, 1024))
        nx = int(check_number("shape[1]", shape[1], 4, 1024))
        sx = check_number("slope[0]", slope[0], -100.0, 100.0)
        sy = check_number("slope[1]", slope[1], -100.0, 100.0)
        dx = check_number("cell_size", cell_size, 1e-5, 0.1)
        xc = dx * (np.arange(nx) + 0.5)
        yc = dx * (np.arange(ny) + 0.5)
        return cls(sx * xc[None, :] + sy * yc[:, None], dx, (0.0, 0.0), **kwargs)

    @classmethod
    def from_function(cls, z_of_xy, shape: tuple[int, int], cell_size: float, origin=(0.0, 0.0),
                      **kwargs) -> LiquidLayer:
        """Sample ``z_of_xy(X, Y)`` (vectorised, m) at the cell centres of a ``shape`` grid."""
        dx = check_number("cell_size", cell_size, 1e-5, 0.1)
        xc = origin[0] + dx * (np.arange(int(shape[1])) + 0.5)
        yc = origin[1] + dx * (np.arange(int(shape[0])) + 0.5)
        X, Y = np.meshgrid(xc, yc)
        return cls(z_of_xy(X, Y), dx, origin, **kwargs)

    def _reset_counters(self, contamination0: float) -> None:
        self.liquid_in = 0.0  # m^3 deposited on the patch (jet + deposit())
        self.liquid_sucked = 0.0  # m^3
        self.liquid_outflow = 0.0  # m^3 drained through the patch edge
        self.jet_off_patch = 0.0  # m^3 of jet flow that missed the patch (not liquid on the surface)
        self.contamination0 = contamination0  # m^2 of cover at reset
        self.contaminant_sucked = 0.0  # m^2
        self.contaminant_outflow = 0.0  # m^2
        self.time = 0.0

    # ------------------------------------------------------------------ state
    @property
    def depth(self) -> np.ndarray:
        """Liquid depth ``h`` (m), ``(ny, nx)``, read-only view."""
        return self._readonly(self._h)

    @property
    def contamination(self) -> np.ndarray:
        """Surface contamination ``c`` in ``[0, 1]``, ``(ny, nx)``, read-only view."""
        return self._readonly(self._c)

    @property
    def suspended(self) -> np.ndarray:
        """Contamination carried by the liquid (per cell area), ``(ny, nx)``, read-only view."""
        return self._readonly(self._s)

    @staticmethod
    def _readonly(a: np.ndarray) -> np.ndarray:
        v = a.view()
        v.flags.writeable = False
        return v

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """``(X, Y)`` meshgrid of the cell centres (m), each ``(ny, nx)``."""
        return np.meshgrid(self.x_centres, self.y_centres)

    def reset(self, rng: np.random.Generator, region_mask, *, base_inside: float = 0.4, blobs_inside: int = 6,
              blobs_outside: int = 3, blob_radius=(3e-3, 1e-2), outside_amplitude: float = 0.6) -> None:
        """Dry the patch, zero the counters and draw the contamination from ``rng``.

        ``c = clip(mask (base_inside + B_in) + outside_amplitude B_out, 0, 1)`` where ``B_in`` (``B_out``) is a sum of
        ``blobs_inside`` (``blobs_outside``) Gaussian blotches ``a exp(-r^2 / (2 rho^2))`` with amplitude
        ``a ~ U(0.4, 1)``, radius ``rho ~ U(blob_radius)`` (m) and centres at random cells inside (outside) the region
        ``region_mask`` (boolean, grid shape). So the region starts dirty everywhere (coverage 0 for
        ``base_inside >= clean_threshold``) and some blotches lie outside it.
        """
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        mask = _check_mask("region_mask", region_mask, self.shape)
        base_inside = check_number("base_inside", base_inside, 0.0, 1.0)
        n_in = int(check_number("blobs_inside", blobs_inside, 0, 1000))
        n_out = int(check_number("blobs_outside", blobs_outside, 0, 1000))
        r_lo = check_number("blob_radius[0]", blob_radius[0], 1e-6, 1.0)
        r_hi = check_number("blob_radius[1]", blob_radius[1], r_lo, 1.0)
        outside_amplitude = check_number("outside_amplitude", outside_amplitude, 0.0, 1.0)
        X, Y = self.cell_centres()
        inside = self._blobs(rng, np.flatnonzero(mask), n_in, (r_lo, r_hi), X, Y)
        outside = self._blobs(rng, np.flatnonzero(~mask), n_out, (r_lo, r_hi), X, Y)
        self._c[...] = np.clip(mask * (base_inside + inside) + outside_amplitude * outside, 0.0, 1.0)
        self._h[...] = 0.0
        self._s[...] = 0.0
        self._reset_counters(float(self._c.sum()) * self.cell_area)

    def _blobs(self, rng, cells: np.ndarray, n: int, radius, X, Y) -> np.ndarray:
        """Sum of ``n`` Gaussian blotches centred at random entries of ``cells`` (flat indices)."""
        out = np.zeros(self.shape)
        if cells.size == 0:
            return out
        for _ in range(n):
            k = cells[rng.integers(cells.size)]
            cx, cy = X.flat[k], Y.flat[k]
            rho = rng.uniform(*radius)
            out += rng.uniform(0.4, 1.0) * np.exp(-((X - cx) ** 2 + (Y - cy) ** 2) / (2 * rho * rho))
        return out

    def set_contamination(self, c) -> None:
        """Replace the surface contamination (values in ``[0, 1]``) and restart the contamination accounting."""
        c = _check_grid("contamination", c, self.shape)
        if c.min() < 0 or c.max() > 1:
            raise ValueError("contamination must lie in [0, 1]")
        self._c[...] = c
        self.contamination0 = float(c.sum()) * self.cell_area + self.contaminant_total_in_liquid()
        self.contaminant_sucked = 0.0
        self.contaminant_outflow = 0.0

    def deposit(self, depth) -> None:
        """Add a non-negative depth map (m) of clean liquid, counted in ``liquid_in`` (initial pools, tests)."""
        d = _check_grid("depth", depth, self.shape)
        if d.min() < 0:
            raise ValueError("depth must be >= 0 everywhere")
        self._h += d
        self.liquid_in += float(d.sum()) * self.cell_area

    # ------------------------------------------------------------------ step
    def step(self, dt: float, jet=None, suction=None) -> None:
        """Advance by ``dt`` (s, in ``[0, 1]``): irrigation + removal, flow, suction (see module doc).

        ``jet``: ``None`` or ``(x, y, flow)``: impact point (m) and flow ``Q`` (m^3/s, in ``[0, 1e-2]``).
        ``suction``: ``None``, ``(x, y)`` or ``(x, y, rate)``: tip position (m), removal rate (m^3/s, in
        ``[0, 1e-2]``, default ``suction_rate``).
        """
        dt = _number("dt", dt, 0.0, 1.0)
        jet = self._check_jet(jet)
        suction = self._check_suction(suction)
        n_sub = self.substeps_for(dt)
        if dt == 0.0:
            return
        if jet is not None and jet[2] > 0:
            self._irrigate(dt, *jet)
        if self.flow_diffusivity > 0:
            beta = self.flow_diffusivity * (dt / n_sub) / self.cell_area
            for _ in range(n_sub):
                self._flow_substep(beta)
        if suction is not None and suction[2] > 0:
            self._suck(dt, *suction)
        self.time += dt

    def substeps_for(self, dt: float) -> int:
        """Number of explicit flow sub-steps for a step ``dt``: ``ceil(dt / max_stable_dt)`` (at least 1)."""
        n = max(1, math.ceil(dt / self.max_stable_dt - 1e-12)) if self.max_stable_dt < math.inf else 1
        if n > _MAX_SUBSTEPS:
            raise ValueError(f"dt must be at most {_MAX_SUBSTEPS * self.max_stable_dt:g} s for this grid "
                             f"(flow sub-steps of {self.max_stable_dt:g} s), got {dt!r}")
        return n

    @staticmethod
    def _check_jet(jet):
        if jet is None:
            return None
        if _length(jet) != 3:
            raise ValueError(f"jet must be None or (x, y, flow) with flow in [0, 0.01] m^3/s, got {jet!r}")
        return (_number("jet x", jet[0], -1e3, 1e3), _number("jet y", jet[1], -1e3, 1e3),
                _number("jet flow", jet[2], 0.0, 1e-2))

    def _check_suction(self, suction):
        if suction is None:
            return None
        n = _length(suction)
        if n not in (2, 3):
            raise ValueError(f"suction must be None, (x, y) or (x, y, rate) with rate in [0, 0.01] m^3/s, "
                             f"got {suction!r}")
        rate = self.suction_rate if n == 2 else _number("suction rate", suction[2], 0.0, 1e-2)
        return (_number("suction x", suction[0], -1e3, 1e3), _number("suction y", suction[1], -1e3, 1e3), rate)

    def jet_footprint(self, x: float, y: float, flow: float, dt: float):
        """Deposited depth (m) of a jet ``(x, y, flow)`` over ``dt``, as ``(rows, cols, depth_window)`` where
        ``depth_window`` is the block ``[rows, cols]`` of the grid (empty when the jet misses the patch).

        Cell ``(i, j)`` gets the volume ``flow dt gy_i gx_j`` with ``g`` the Gaussian of ``jet_sigma`` sampled at the
        cell centres and normalised over its ``+-5 sigma`` window (see ``_gaussian_weights``); the share of the
        window beyond the patch edge is the jet volume that misses the patch."""
        i0, i1, gy = _gaussian_weights(y, self.jet_sigma, self.origin[1], self.dx, self.shape[0])
        j0, j1, gx = _gaussian_weights(x, self.jet_sigma, self.origin[0], self.dx, self.shape[1])
        dep = np.multiply.outer(gy * (flow * dt / self.cell_area), gx)
        return slice(i0, i1), slice(j0, j1), dep

    def _irrigate(self, dt: float, x: float, y: float, flow: float) -> None:
        """Deposit the jet and wash off contamination: ``c *= exp(-k_r q dt / q_ref)``, ``q dt`` = deposited depth."""
        rows, cols, dep = self.jet_footprint(x, y, flow, dt)
        deposited = float(dep.sum()) * self.cell_area if dep.size else 0.0
        self.liquid_in += deposited
        self.jet_off_patch += max(flow * dt - deposited, 0.0)
        if not dep.size:
            return
        self._h[rows, cols] += dep
        c = self._c[rows, cols]  # a view: updated in place
        washed = np.exp(dep * (-self.removal_rate / self.reference_flux))
        np.subtract(1.0, washed, out=washed)
        washed *= c
        c -= washed
        self._s[rows, cols] += washed

    def _flow_substep(self, beta: float) -> None:
        """One flow sub-step: the compiled kernel or :meth:`_flow_substep_numpy` (same arithmetic), then the ghost
        ring's outflow."""
        if self.kernel == "numba":
            liquid_kernel.flow_substep(self._zp, self._state, self._row, beta, self._immobile_depth,
                                       self.mobility_depth, _LIMIT_MARGIN, self.carry_contaminant)
            if self.boundary == "outflow":
                self._harvest_ghosts()
        else:
            self._flow_substep_numpy(beta)

    def _flow_substep_numpy(self, beta: float) -> None:
        """One explicit, limited, conservative transfer of liquid (and suspended load) down ``grad(z + h)``.

        Face flux (depth units) ``F = w_up (H_up - H_down)``, ``w = beta m(h) lim``; on the flat padded arrays the
        x faces are ``(k, k + 1)`` and the y faces ``(k, k + nx + 2)``."""
        h, s, W = self._hp, self._sp, self._row
        H = self._zp + h
        mobile = h - self._immobile_depth
        np.maximum(mobile, 0.0, out=mobile)
        w = mobile * (beta / self.mobility_depth)  # beta * mobility, before limiting
        np.minimum(w, beta, out=w)  # ghosts are dry at the start of a sub-step, so they never send
        dHx = H[:-1] - H[1:]  # > 0: flows from k to k + 1
        dHy = H[:-W] - H[W:]  # > 0: flows from k to k + W
        pos_x, neg_x = np.maximum(dHx, 0.0), np.minimum(dHx, 0.0)
        pos_y, neg_y = np.maximum(dHy, 0.0), np.minimum(dHy, 0.0)
        drop = np.zeros(h.size)  # sum of the downhill drops of each cell
        drop[:-1] += pos_x
        drop[1:] -= neg_x
        drop[:-W] += pos_y
        drop[W:] -= neg_y
        # flux limiter: a cell sends at most (1 - 1e-9) of its mobile depth
        drop *= w
        drop += 1e-300
        mobile *= _LIMIT_MARGIN
        np.divide(mobile, drop, out=mobile)
        np.minimum(mobile, 1.0, out=mobile)
        w *= mobile
        if self.carry_contaminant:  # liquid and suspended load move together: per-cell weights (w, w s / h)
            u, wu = self._state, np.empty((2, h.size))
            wu[0] = w
            np.divide(s, h + 1e-300, out=wu[1])  # s = 0 wherever h = 0
            wu[1] *= w
        else:
            u, wu = h, w
        fx = wu[..., :-1] * pos_x
        fx += wu[..., 1:] * neg_x
        fy = wu[..., :-W] * pos_y
        fy += wu[..., W:] * neg_y
        u[..., :-1] -= fx
        u[..., 1:] += fx
        u[..., :-W] -= fy
        u[..., W:] += fy
        if self.carry_contaminant:  # a suspended load of a few subnormal ulps may round below 0: clip it
            np.maximum(s, 0.0, out=s)
        if self.boundary == "outflow":
            self._harvest_ghosts()

    def _harvest_ghosts(self) -> None:
        """Count and remove what flowed into the ghost ring (liquid and suspended load spilled off the patch)."""
        ring = self._ring
        self.liquid_outflow += float(self._hp[ring].sum()) * self.cell_area
        self.contaminant_outflow += float(self._sp[ring].sum()) * self.cell_area
        self._hp[ring] = 0.0
        self._sp[ring] = 0.0

    def _suck(self, dt: float, x: float, y: float, rate: float) -> None:
        """Remove ``min(rate dt, V_disk)`` uniformly (same fraction per cell) from the suction disk."""
        r = self.suction_radius
        i0, i1 = _window(y - r, y + r, self.origin[1], self.dx, self.shape[0])
        j0, j1 = _window(x - r, x + r, self.origin[0], self.dx, self.shape[1])
        if i1 <= i0 or j1 <= j0:
            return
        yy = self.y_centres[i0:i1, None] - y
        xx = self.x_centres[None, j0:j1] - x
        disk = yy * yy + xx * xx <= r * r
        ti, tj = (y - self.origin[1]) / self.dx, (x - self.origin[0]) / self.dx
        if i0 <= ti < i1 and j0 <= tj < j1:  # the cell under the tip
            disk[int(ti) - i0, int(tj) - j0] = True
        h = self._h[i0:i1, j0:j1]
        s = self._s[i0:i1, j0:j1]
        hd, sd = h[disk], s[disk]
        available = float(hd.sum()) * self.cell_area
        if available <= 0.0:
            return
        keep = max(0.0, 1.0 - rate * dt / available)
        removed_h, removed_s = hd * (1.0 - keep), sd * (1.0 - keep)
        if keep == 0.0:  # everything goes: exact zeros, no round-off residue
            removed_h, removed_s = hd, sd
        h[disk] = hd - removed_h
        s[disk] = sd - removed_s
        self.liquid_sucked += float(removed_h.sum()) * self.cell_area
        self.contaminant_sucked += float(removed_s.sum()) * self.cell_area

    # ------------------------------------------------------------------ queries
    def volume(self) -> float:
        """Liquid on the patch (m^3)."""
        return float(self._h.sum()) * self.cell_area

    def total_supplied(self) -> float:
        """Liquid put on the patch so far (m^3): ``liquid_in``."""
        return self.liquid_in

    def residual_liquid_fraction(self) -> float:
        """Fraction of the liquid put on the patch that is still on it (0 when none was put)."""
        return self.volume() / self.liquid_in if self.liquid_in > 0 else 0.0

    def coverage(self, mask) -> float:
        """Fraction of the ``mask`` cells (boolean, grid shape, non-empty) whose contamination is below
        ``clean_threshold``."""
        m = _check_mask("mask", mask, self.shape)
        n = int(m.sum())
        if n == 0:
            raise ValueError("mask must select at least one cell")
        return float(np.count_nonzero(self._c[m] < self.clean_threshold)) / n

    def spill_outside(self, mask) -> float:
        """Liquid volume (m^3) on the cells outside the region ``mask`` (boolean, grid shape)."""
        m = _check_mask("mask", mask, self.shape)
        return float(self._h[~m].sum()) * self.cell_area

    def contaminant_total_in_liquid(self) -> float:
        """Suspended contamination on the patch (m^2 of cover)."""
        return float(self._s.sum()) * self.cell_area

    def pools(self, min_volume: float = 0.0, depth_threshold: float | None = None) -> list[Pool]:
        """4-connected components of the cells deeper than ``depth_threshold`` (m, default ``max(h_ret, 1e-6)``),
        with volume ``>= min_volume`` (m^3), sorted by decreasing volume (the suction controller visits them in
        this order)."""
        min_volume = check_number("min_volume", min_volume, 0.0)
        thr = max(self.retention_depth, 1e-6) if depth_threshold is None else check_number(
            "depth_threshold", depth_threshold, 0.0)
        wet = self._h > thr
        if not wet.any():
            return []
        lab = _label_components(wet)
        ids, inv = np.unique(lab[wet], return_inverse=True)
        h = self._h[wet]
        X, Y = self.cell_centres()
        vol = np.bincount(inv, weights=h) * self.cell_area
        cx = np.bincount(inv, weights=h * X[wet]) * self.cell_area / vol
        cy = np.bincount(inv, weights=h * Y[wet]) * self.cell_area / vol
        n = np.bincount(inv)
        hmax = np.zeros(ids.size)
        np.maximum.at(hmax, inv, h)
        pools = [Pool(float(vol[k]), (float(cx[k]), float(cy[k])), int(n[k]), float(hmax[k]))
                 for k in range(ids.size) if vol[k] >= min_volume]
        return sorted(pools, key=lambda p: -p.volume)

    def downsample(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Low-resolution ``(contamination, depth)`` maps: block means over a ``shape`` partition of the grid
        (``1 <= shape[k] <= grid size``; blocks differ by at most one cell when the sizes do not divide)."""
        if np.ndim(shape) != 1 or len(shape) != 2:
            raise ValueError(f"shape must be an (rows, cols) pair, got {shape!r}")
        r = int(check_number("shape[0]", shape[0], 1, self.shape[0]))
        c = int(check_number("shape[1]", shape[1], 1, self.shape[1]))
        return _block_mean(self._c, (r, c)), _block_mean(self._h, (r, c))

    def colour_map(self, depth_scale: float = 2e-3, liquid_alpha: float = 0.6) -> np.ndarray:
        """RGBA float32 image ``(ny, nx, 4)`` in ``[0, 1]`` to draw over the tissue: contamination red-brown with
        alpha ``c``, under a bluish translucent liquid layer with alpha ``liquid_alpha * min(h / depth_scale, 1)``,
        tinted towards brown by its suspended load. Alpha-composited ("over"); straight (not premultiplied) colour."""
        depth_scale = check_positive("depth_scale", depth_scale)
        liquid_alpha = check_number("liquid_alpha", liquid_alpha, 0.0, 1.0)
        a_c = self._c[..., None]
        a_l = (liquid_alpha * np.minimum(self._h / depth_scale, 1.0))[..., None]
        conc = np.divide(self._s, self._h, out=np.zeros(self.shape), where=self._h > 1e-9)
        dirt = np.clip(conc, 0.0, 1.0)[..., None]
        liquid_rgb = (1 - dirt) * _LIQUID_RGB + dirt * _DIRTY_LIQUID_RGB
        alpha = a_l + a_c * (1 - a_l)
        premult = liquid_rgb * a_l + _BLOOD_RGB * a_c * (1 - a_l)
        rgb = np.divide(premult, alpha, out=np.zeros(self.shape + (3,)), where=alpha > 0)
        return np.concatenate([np.clip(rgb, 0, 1), alpha], axis=-1).astype(np.float32)

    def accounting(self) -> dict[str, float]:
        """Volumes (m^3) and contamination amounts (m^2 of cover) of the balance laws."""
        return {
            "liquid_in": self.liquid_in, "on_surface": self.volume(), "sucked": self.liquid_sucked,
            "outflow": self.liquid_outflow, "jet_off_patch": self.jet_off_patch,
            "contamination0": self.contamination0, "contamination_surface": float(self._c.sum()) * self.cell_area,
            "contamination_suspended": self.contaminant_total_in_liquid(),
            "contamination_sucked": self.contaminant_sucked, "contamination_outflow": self.contaminant_outflow,
        }

    def conservation_error(self) -> tuple[float, float]:
        """Relative errors of the liquid and contamination balances; the denominators have a floor of 1e-18 (m^3,
        m^2: a femtolitre) so that round-off on subnormal-sized inputs does not count as an error."""
        a = self.accounting()
        liquid = abs(a["liquid_in"] - a["on_surface"] - a["sucked"] - a["outflow"])
        contam = abs(a["contamination0"] - a["contamination_surface"] - a["contamination_suspended"]
                     - a["contamination_sucked"] - a["contamination_outflow"])
        return liquid / max(a["liquid_in"], 1e-18), contam / max(a["contamination0"], 1e-18)
