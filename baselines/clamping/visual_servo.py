"""Image-based visual servoing of the laser-pointer instrument (Krupa et al., Eq. 9, Sec. 2.3), as pure state machines.

Both controllers take the measured features ``s = (u_c, v_c, alpha, phi)`` (Eq. 6: px, px, px, rad), the target
``s*`` and the control period ``dt``, and return ``W* = (d_dot, omega_x, omega_y, omega_z)`` (m/s, rad/s) in the
instrument frame ``F_c``: the same convention as the trocar env's surgeon command ``W*``, so that the force loop of
Eq. 5 can wrap it. They identify the image Jacobian on line with constant-velocity probes (Eq. 8,
:mod:`baselines.clamping.image_jacobian`) and apply the quasi-decoupled law (Eq. 9)::

    W* = sat( lambda J_hat^-1 (s* - s) )          (phi error wrapped to (-pi, pi])

restricted to the rows and DOFs of the current stage. ``sat`` scales the whole vector down so that every
``|W_j| <= w_max_j`` (direction preserving: a saturated 1-DOF command is a clip, and a saturated 2-DOF image motion
keeps its straight line in the image).

:class:`StagedVisualServo`, Sec. 2.3 (stage -> entries identified on entering it, rows servoed, DOFs used)::

    identify_phi    J_i44 (omega_z probe, 3 s by default as in the paper)
    phi             rows phi              DOFs omega_z                      -> |e_phi| <= tol_phi
    identify_uv     J_i12, J_i13, J_i22, J_i23 (omega_x then omega_y probes)
    uv              rows u_c, v_c, phi    DOFs omega_x, omega_y, omega_z   -> |e_u|, |e_v| <= tol_uv and phi
    identify_alpha  J_i31 (d_dot probe); J_i32 = J_i33 = J_i34 = 0 as in the paper
    alpha           all rows, all DOFs (the Eq. 7 structure)              -> all within tolerance
    done            same law as alpha (keeps holding s*); ``converged`` is True

A servo stage hands over when its switching condition has held for ``dwell_s``. During a probe the features are not
servoed (the paper's open-loop identification). While a feature a stage needs is invalid (spot lost), the command is
zero and the dwell restarts. A singular identified block stops the controller in stage ``failed`` (zero command,
reason in :attr:`failure`).

:class:`DirectVisualServo`: identifies all the Eq. 8 entries up front, then servoes all four features at once.
:class:`PhiFirstDirectVisualServo`: phase 1 of the staged plan, then the direct controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from baselines.clamping.image_jacobian import (
    ALPHA,
    EQ8_ENTRIES,
    JACOBIAN_STRUCTURE,
    OMEGA_X,
    OMEGA_Y,
    OMEGA_Z,
    PHI,
    STAGE_ENTRIES,
    U_C,
    V_C,
    ProbeIdentifier,
    entry_name,
    probes_for_entries,
)
from surg_envs.sensors.laser_features import feature_error

ALL = (0, 1, 2, 3)


@dataclass(frozen=True)
class ServoSettings:
    """Gains, limits, probes and switching tolerances (defaults are this project's choices unless marked).

    ``gain`` lambda (1/s); ``w_max`` saturation of ``(d_dot m/s, omega_x, omega_y, omega_z rad/s)``, default
    (5 mm/s, 3 deg/s, 3 deg/s, 5 deg/s); ``probe_speeds`` per DOF, default (2 mm/s, 1.5 deg/s, 1.5 deg/s, 3 deg/s);
    ``phi_probe_s`` the omega_z probe duration (3 s, the paper's), ``probe_s`` the other probes'; tolerances in px
    and rad; ``dwell_s`` how long a switching condition must hold.
    """

    gain: float = 0.3
    w_max: tuple = (0.005, math.radians(3.0), math.radians(3.0), math.radians(5.0))
    probe_speeds: tuple = (0.002, math.radians(1.5), math.radians(1.5), math.radians(3.0))
    phi_probe_s: float = 3.0
    probe_s: float = 2.0
    back_and_forth: bool = False
    tol_uv_px: float = 2.0
    tol_alpha_px: float = 1.0
    tol_phi_rad: float = math.radians(1.0)
    dwell_s: float = 0.5
    min_singular: float = 1e-9

    def __post_init__(self):
        if not self.gain > 0.0:
            raise ValueError(f"gain must be > 0 1/s, got {self.gain!r}")
        for name in ("w_max", "probe_speeds"):
            values = np.asarray(getattr(self, name), dtype=float)
            if values.shape != (4,) or not np.all(np.isfinite(values)) or np.any(values == 0.0):
                raise ValueError(f"{name} must be 4 finite nonzero values (d_dot, omega_x, omega_y, omega_z)")
        if np.any(np.asarray(self.w_max) < 0.0):
            raise ValueError("w_max must be positive")
        for name in ("phi_probe_s", "probe_s", "tol_uv_px", "tol_alpha_px", "tol_phi_rad"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.dwell_s < 0.0:
            raise ValueError(f"dwell_s must be >= 0 s, got {self.dwell_s!r}")

    @property
    def tolerances(self) -> np.ndarray:
        """Per-feature tolerance (u_c, v_c, alpha, phi)."""
        return np.array([self.tol_uv_px, self.tol_uv_px, self.tol_alpha_px, self.tol_phi_rad])


def saturate(command, w_max) -> np.ndarray:
    """Scale ``command`` uniformly so that ``|command_j| <= w_max_j`` for all j (direction preserving)."""
    command = np.asarray(command, dtype=float)
    ratio = float(np.max(np.abs(command) / np.asarray(w_max, dtype=float)))
    return command / ratio if ratio > 1.0 else command.copy()


def eq9_command(J_hat, error, gain: float, rows=ALL, dofs=ALL) -> np.ndarray:
    """Eq. 9 on a sub-block: ``W[dofs] = gain * J_hat[rows, dofs]^-1 error[rows]``, other DOFs 0 (unsaturated).

    ``error`` is ``s* - s`` (phi wrapped). ``len(rows)`` must equal ``len(dofs)``.
    """
    block = np.asarray(J_hat, dtype=float)[np.ix_(rows, dofs)]
    command = np.zeros(4)
    command[list(dofs)] = gain * np.linalg.solve(block, np.asarray(error, dtype=float)[list(rows)])
    return command


def _block_singular(J_hat, rows, dofs, min_singular: float) -> bool:
    block = np.asarray(J_hat, dtype=float)[np.ix_(rows, dofs)]
    return bool(np.linalg.svd(block, compute_uv=False).min() < min_singular)


class _StagedMachine:
    """Shared machinery: a list of stages, each either an identification (entries) or a servo law (rows, DOFs,
    the features whose tolerance ends it)."""

    # name -> ("identify", entries) or ("servo", rows, dofs, switch_rows)
    STAGES: tuple = ()

    def __init__(self, settings: ServoSettings | None = None, J_init=None, identify: bool = True):
        self.settings = settings or ServoSettings()
        if J_init is None and not identify:
            raise ValueError("J_init is required when identify=False")
        J0 = np.zeros((4, 4)) if J_init is None else np.array(J_init, dtype=float)
        if J0.shape != (4, 4):
            raise ValueError(f"J_init must be 4x4, got {J0.shape}")
        self.J_hat = np.where(JACOBIAN_STRUCTURE, J0, 0.0)
        self.identify = identify
        self.time = 0.0
        self.failure: str | None = None
        self.stage_log: list[tuple[str, float]] = []
        self._stages = [s for s in self.STAGES if identify or s[1] != "identify"]
        self._index = -1
        self._identifier: ProbeIdentifier | None = None
        self._dwell = 0.0
        self._enter(0)

    # -- stage bookkeeping ------------------------------------------------------------------------------------
    @property
    def stage(self) -> str:
        return "failed" if self.failure else self._stages[self._index][0]

    @property
    def identifying(self) -> bool:
        """True while a probe stage runs (its samples must be features measured now, not held ones)."""
        return not self.failure and self._stages[self._index][1] == "identify"

    @property
    def converged(self) -> bool:
        return self.stage == "done"

    def _enter(self, index: int) -> None:
        self._index = index
        self._dwell = 0.0
        name, kind, *spec = self._stages[index]
        self.stage_log.append((name, self.time))
        if kind == "identify":
            (entries,) = spec
            st = self.settings
            durations = (st.probe_s, st.probe_s, st.probe_s, st.phi_probe_s)
            self._identifier = ProbeIdentifier(probes_for_entries(entries, st.probe_speeds, durations, st.back_and_forth))
        else:
            self._identifier = None

    def _fail(self, reason: str) -> np.ndarray:
        self.failure = reason
        self.stage_log.append(("failed", self.time))
        return np.zeros(4)

    # -- one control period -----------------------------------------------------------------------------------
    def step(self, s, s_target, dt: float, valid=None) -> np.ndarray:
        """``W*`` (4,) for the next ``dt`` s from the features ``s`` measured now, the target ``s_target`` and the
        per-feature ``valid`` flags (None: all valid)."""
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0 s, got {dt!r}")
        s = np.asarray(s, dtype=float)
        valid = np.ones(4, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
        command = self._command(s, np.asarray(s_target, dtype=float), dt, valid)
        self.time += dt
        return command

    def _command(self, s, s_target, dt, valid) -> np.ndarray:
        if self.failure:
            return np.zeros(4)
        name, kind, *spec = self._stages[self._index]
        if kind == "identify":
            command = self._identifier.step(s, dt, valid)
            if command is not None:
                return command
            return self._finish_identification(s, s_target, dt, valid)
        rows, dofs, switch_rows = spec
        if not valid[list(rows)].all():
            self._dwell = 0.0
            return np.zeros(4)
        error = feature_error(s_target, s)
        command = saturate(eq9_command(self.J_hat, error, self.settings.gain, rows, dofs), self.settings.w_max)
        if np.all(np.abs(error[list(switch_rows)]) <= self.settings.tolerances[list(switch_rows)]):
            self._dwell += dt
        else:
            self._dwell = 0.0
        if self._dwell >= self.settings.dwell_s - 1e-9 and self._index + 1 < len(self._stages):
            self._enter(self._index + 1)
        return command

    def _finish_identification(self, s, s_target, dt, valid) -> np.ndarray:
        ident = self._identifier
        if ident.failed:
            names = ", ".join(entry_name(*e) for e in ident.failed)
            return self._fail(f"too few valid samples to identify {names}")
        self.J_hat = np.where(JACOBIAN_STRUCTURE, ident.fill(self.J_hat), 0.0)
        self._enter(self._index + 1)
        _, _, rows, dofs, _ = self._stages[self._index]
        if _block_singular(self.J_hat, rows, dofs, self.settings.min_singular):
            return self._fail(f"identified Jacobian block rows {rows} x DOFs {dofs} is singular")
        return self._command(s, s_target, dt, valid)


class StagedVisualServo(_StagedMachine):
    """Sec. 2.3's three-stage clamping approach (phi; then u_c, v_c holding phi; then alpha), with the Jacobian
    identified progressively before each stage. See the module docstring for the stage table."""

    def __init__(self, settings: ServoSettings | None = None, J_init=None, identify: bool = True):
        st = settings or ServoSettings()
        self.STAGES = (
            ("identify_phi", "identify", STAGE_ENTRIES["phi"]),
            ("phi", "servo", (PHI,), (OMEGA_Z,), (PHI,)),
            ("identify_uv", "identify", STAGE_ENTRIES["uv"]),
            ("uv", "servo", (U_C, V_C, PHI), (OMEGA_X, OMEGA_Y, OMEGA_Z), (U_C, V_C, PHI)),
            ("identify_alpha", "identify", STAGE_ENTRIES["alpha"]),
            ("alpha", "servo", ALL, ALL, ALL),
            ("done", "servo", ALL, ALL, ALL),
        )
        super().__init__(st, J_init, identify)


class DirectVisualServo(_StagedMachine):
    """All four features servoed at once with Eq. 9, after identifying every Eq. 8 entry up front (one probe per
    DOF: d_dot, omega_x, omega_y, omega_z, each ``probe_s`` long, omega_z ``phi_probe_s``)."""

    def __init__(self, settings: ServoSettings | None = None, J_init=None, identify: bool = True):
        st = settings or ServoSettings()
        self.STAGES = (
            ("identify", "identify", EQ8_ENTRIES),
            ("servo", "servo", ALL, ALL, ALL),
            ("done", "servo", ALL, ALL, ALL),
        )
        super().__init__(st, J_init, identify)


class PhiFirstDirectVisualServo(_StagedMachine):
    """Comparator: the staged controller's phase 1 (``J_i44`` probe, phi servoed), then, with the LED turned towards
    the endoscope, every Eq. 8 entry identified and all four features servoed at once (the direct law). It separates
    what the staging buys by visibility (the LED, hence alpha, is hidden until phi turns the tool) from what it buys
    by decoupling."""

    def __init__(self, settings: ServoSettings | None = None, J_init=None, identify: bool = True):
        st = settings or ServoSettings()
        self.STAGES = (
            ("identify_phi", "identify", STAGE_ENTRIES["phi"]),
            ("phi", "servo", (PHI,), (OMEGA_Z,), (PHI,)),
            ("identify", "identify", EQ8_ENTRIES),
            ("servo", "servo", ALL, ALL, ALL),
            ("done", "servo", ALL, ALL, ALL),
        )
        super().__init__(st, J_init, identify)
