"""On-line identification of the image Jacobian by constant-velocity probes (Krupa et al., Eqs. 7-8, Sec. 2.3).

Conventions
-----------
* Features ``s = (u_c, v_c, alpha, phi)`` (rows 0..3, Eq. 6, see :mod:`surg_envs.sensors.laser_features`).
* Command ``W = (d_dot, omega_x, omega_y, omega_z)`` (columns 0..3, Eq. 1) in the instrument frame ``F_c``: m/s and
  rad/s, the trocar env's ``W*``.
* ``s_dot = J_i W`` with the structure of Eq. 7 (paper indices are 1-based: ``J_i12`` is row u_c, column omega_x)::

        [ 0    J12  J13  0   ]        u_c   <- omega_x, omega_y
        [ 0    J22  J23  0   ]        v_c   <- omega_x, omega_y
        [ J31  J32  J33  J34 ]        alpha <- all
        [ 0    0    0    J44 ]        phi   <- omega_z

Eq. 8 estimates each entry from one probe of constant velocity ``w`` on one DOF for a time ``T`` as
``Delta s / (w T)``. Here the same probe is fitted by least squares: every sample ``(x_k, s_k)``, with ``x_k`` the
commanded displacement of the probed DOF so far (``w t_k``), enters ``s_k = a + J x_k`` and the slope ``J`` fills
the entry (:func:`slope_least_squares`); with two samples this is exactly Eq. 8 (:func:`eq8_two_point`), with many it
averages the pixel noise out. ``phi`` samples are unwrapped before the fit.

Progressive identification (Sec. 2.3), :data:`STAGE_ENTRIES`: ``J44`` before phase 1; ``J12, J13, J22, J23`` before
phase 2; ``J31`` before phase 3 (the paper sets ``J32 = J33 = J34 = 0``, their values near the final approach).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

FEATURES = ("u_c", "v_c", "alpha", "phi")
DOFS = ("d_dot", "omega_x", "omega_y", "omega_z")
U_C, V_C, ALPHA, PHI = range(4)
D_DOT, OMEGA_X, OMEGA_Y, OMEGA_Z = range(4)

#: Eq. 7: which entries of J_i may be nonzero (row = feature, column = DOF).
JACOBIAN_STRUCTURE = np.array(
    [
        [False, True, True, False],
        [False, True, True, False],
        [True, True, True, True],
        [False, False, False, True],
    ]
)

#: Sec. 2.3: the entries (row, column) identified before each servo phase.
STAGE_ENTRIES = {
    "phi": ((PHI, OMEGA_Z),),  # J_i44
    "uv": ((U_C, OMEGA_X), (U_C, OMEGA_Y), (V_C, OMEGA_X), (V_C, OMEGA_Y)),  # J_i12, J_i13, J_i22, J_i23
    "alpha": ((ALPHA, D_DOT),),  # J_i31
}

#: Eq. 8: all the entries that the probes of the four DOFs give (the direct controller identifies them up front).
EQ8_ENTRIES = tuple((r, c) for r in range(4) for c in range(4) if JACOBIAN_STRUCTURE[r, c])


def entry_name(row: int, col: int) -> str:
    """Paper name of a Jacobian entry, e.g. ``(PHI, OMEGA_Z) -> 'J_i44'``."""
    return f"J_i{row + 1}{col + 1}"


def slope_least_squares(x, y) -> np.ndarray:
    """Least-squares slope ``b`` of ``y = a + b x`` (``x`` (N,), ``y`` (N,) or (N, M)); the Eq. 8 estimate
    generalised to all samples of a probe. Needs at least two distinct ``x``."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    xc = x - x.mean()
    sxx = float(xc @ xc)
    if x.size < 2 or sxx <= 0.0:
        raise ValueError("slope_least_squares needs at least two distinct x values")
    yc = y - y.mean(axis=0)
    return (xc @ yc) / sxx


def eq8_two_point(delta_s, speed: float, duration: float) -> np.ndarray:
    """Eq. 8 as printed: ``J_hat = Delta s / (w T)`` for a probe of speed ``w`` held for ``T`` seconds."""
    return np.asarray(delta_s, dtype=float) / (speed * duration)


@dataclass(frozen=True)
class Probe:
    """A constant-velocity probe: ``speed`` (m/s or rad/s) on DOF ``dof`` for ``duration`` s, identifying the
    entries ``(row, dof)`` for ``row`` in ``rows``. ``back_and_forth`` reverses the speed at half time so the probe
    returns to where it started (an option, not the paper's)."""

    dof: int
    speed: float
    duration: float
    rows: tuple[int, ...]
    back_and_forth: bool = False

    def __post_init__(self):
        if self.dof not in range(4):
            raise ValueError(f"dof must be 0..3 (d_dot, omega_x, omega_y, omega_z), got {self.dof!r}")
        if not (np.isfinite(self.speed) and self.speed != 0.0):
            raise ValueError(f"speed must be nonzero, got {self.speed!r}")
        if not (np.isfinite(self.duration) and self.duration > 0.0):
            raise ValueError(f"duration must be > 0 s, got {self.duration!r}")
        if not self.rows or any(r not in range(4) for r in self.rows):
            raise ValueError(f"rows must be feature indices 0..3, got {self.rows!r}")


def probes_for_entries(entries, speeds, durations, back_and_forth: bool = False) -> list[Probe]:
    """One probe per DOF (column) appearing in ``entries`` (``(row, col)`` pairs), in column order
    ``d_dot, omega_x, omega_y, omega_z``; ``speeds`` (4,) and ``durations`` (a number or (4,)) per DOF."""
    durations = np.broadcast_to(np.asarray(durations, dtype=float), (4,))
    probes = []
    for col in range(4):
        rows = tuple(r for r, c in entries if c == col)
        if rows:
            probes.append(Probe(col, float(speeds[col]), float(durations[col]), rows, back_and_forth))
    return probes


@dataclass
class _ProbeLog:
    probe: Probe
    elapsed: float = 0.0
    x: float = 0.0
    xs: list = field(default_factory=list)
    ss: list = field(default_factory=list)
    valid: list = field(default_factory=list)


class ProbeIdentifier:
    """Runs probes one after the other and fits the Jacobian entries they excite (Eq. 8 by least squares).

    Call :meth:`step` once per control period with the features measured now and the period ``dt`` during which
    the returned command will be applied; it returns the probe command ``W`` (4,), or ``None`` once all probes are
    done (the call that returns ``None`` still uses its ``s``: it is the last sample of the last probe). Results:
    :attr:`estimates` ``{(row, col): value}``, :attr:`residual_std` ``{(row, col): px or rad}``,
    :attr:`failed` (entries with fewer than ``min_samples`` valid samples), :meth:`fill` to write them into a
    Jacobian.
    """

    def __init__(self, probes, min_samples: int = 3):
        self.probes = list(probes)
        if not self.probes:
            raise ValueError("probes must not be empty")
        self.min_samples = int(min_samples)
        self.estimates: dict[tuple[int, int], float] = {}
        self.residual_std: dict[tuple[int, int], float] = {}
        self.failed: list[tuple[int, int]] = []
        self._index = 0
        self._log = _ProbeLog(self.probes[0])

    @property
    def done(self) -> bool:
        return self._index >= len(self.probes)

    @property
    def current(self) -> Probe | None:
        return None if self.done else self.probes[self._index]

    def _record(self, s, valid) -> None:
        self._log.xs.append(self._log.x)
        self._log.ss.append(np.array(s, dtype=float))
        self._log.valid.append(np.ones(4, dtype=bool) if valid is None else np.array(valid, dtype=bool))

    def _finish_probe(self) -> None:
        log = self._log
        xs, ss, valid = np.array(log.xs), np.array(log.ss), np.array(log.valid)
        for row in log.probe.rows:
            key = (row, log.probe.dof)
            mask = valid[:, row]
            if mask.sum() < max(2, self.min_samples) or np.ptp(xs[mask]) <= 0.0:
                self.failed.append(key)
                continue
            y = ss[mask, row]
            if row == PHI:
                y = np.unwrap(y)
            slope = float(slope_least_squares(xs[mask], y))
            fit = y - (y.mean() + slope * (xs[mask] - xs[mask].mean()))
            self.estimates[key] = slope
            self.residual_std[key] = float(fit.std())

    def step(self, s, dt: float, valid=None) -> np.ndarray | None:
        """Probe command for the next ``dt`` seconds given the features ``s`` measured now (``valid`` (4,) or None)."""
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0 s, got {dt!r}")
        while not self.done:
            probe = self._log.probe
            self._record(s, valid)
            if self._log.elapsed >= probe.duration - 1e-9:
                self._finish_probe()
                self._index += 1
                if not self.done:
                    self._log = _ProbeLog(self.probes[self._index])
                continue
            speed = probe.speed
            if probe.back_and_forth and self._log.elapsed >= 0.5 * probe.duration - 1e-9:
                speed = -speed
            command = np.zeros(4)
            command[probe.dof] = speed
            self._log.x += speed * dt
            self._log.elapsed += dt
            return command
        return None

    def fill(self, J) -> np.ndarray:
        """A copy of ``J`` (4, 4) with the identified entries written in."""
        J = np.array(J, dtype=float, copy=True)
        for (row, col), value in self.estimates.items():
            J[row, col] = value
        return J
