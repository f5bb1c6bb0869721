"""Penetration-depth estimators for trocar-constrained manipulation (Krupa et al., Sec. 1.2, Appendices 1-2).

Each estimator is updated once per control period with what a controller may know: the measured lateral forces
``f = (f_x, f_y)`` (N) and torques ``T = (T_x, T_y)`` (N m) in the sensor frame, and the command it sent,
``W* = (d_dot*, omega_x*, omega_y*, omega_z*)``. It returns the current estimate ``d_hat`` (m). Nothing here
reads the simulation.

Sign conventions: ``f`` is the force the trocar exerts on the tool, so that the wall model of Eq. 15 reads
``f = -g x_p``, and the closed loop of the hybrid controller is Eq. 16/18:
``f_x_dot = -g k f_x - g (d_hat - d) omega_y*``, ``f_y_dot = -g k f_y + g (d_hat - d) omega_x*``.
"""

from __future__ import annotations

import math

import numpy as np


class ConstantDepth:
    """The constant estimate of Sec. 1.3: ``d_hat = d0``.

    With ``integrate_command=True`` the estimate also integrates the commanded insertion velocity
    (``d_hat_dot = d_dot*``, the last line of Eq. 16); the paper's constant strategy does not.
    """

    def __init__(self, d0: float, dt: float, integrate_command: bool = False):
        self.d0, self.dt, self.integrate_command = float(d0), float(dt), bool(integrate_command)
        self.reset()

    def reset(self) -> None:
        self.d_hat = self.d0

    def update(self, f_xy: np.ndarray, t_xy: np.ndarray, w_star: np.ndarray) -> float:
        if self.integrate_command:
            self.d_hat += w_star[0] * self.dt
        return self.d_hat

    def estimates(self) -> dict[str, float]:
        return {"d_hat": self.d_hat}


class LeastSquaresDepth:
    """Robust least-squares depth estimation of Appendix 1 (Eqs. 10-14).

    The sensor-to-incision distance ``m = l - d`` is the torque/force ratio (Eq. 10), ``m = T_r / f_r`` with
    ``f_r = |(f_x, f_y)|`` and ``T_r = |(T_x, T_y)|``. Its estimate minimises the exponentially forgotten,
    sliding-window cost of Eq. 11, whose solution is Eqs. 12-13:
    ``m_hat = Q / R``, ``R = int e^{-lambda (t - tau)} f_r^2``, ``Q = int e^{-lambda (t - tau)} f_r T_r`` over
    ``[max(t - T, t_k), t]``. The integrals are sums over control periods, kept recursively: each step the sums
    are multiplied by ``e^{-lambda dt}``, the new sample is added and the sample leaving the window is removed, so
    an update costs O(1).

    Dead zone (Eq. 14): while ``f_r <= f_th`` or ``T_r <= T_th`` the estimate is frozen and only integrates the
    commanded insertion velocity, ``d_hat(t) = d_hat(T_k) + int d_dot*``. When both leave the dead zone (time
    ``t_k``) the sums restart from ``t_k``, and the least-squares value ``d_hat = l - m_hat`` is used once
    ``t >= t_k + T0``.

    Args:
        d0: initial estimate (m). dt: update period (s). shaft_length: ``l``, sensor origin to tool tip (m).
        forgetting: ``lambda`` (1/s). window: ``T`` (s). f_th: force threshold (N). t_th: torque threshold (N m).
        hold_off: ``T0`` (s).
        clamp: keep ``d_hat`` within ``[0, l]`` (a safeguard, not in the paper; it never binds on clean data).
    """

    def __init__(self, d0: float, dt: float, shaft_length: float, forgetting: float = 1.0, window: float = 2.0,
                 f_th: float = 0.5, t_th: float = 0.03, hold_off: float = 0.2, clamp: bool = True):
        self.d0, self.dt, self.l = float(d0), float(dt), float(shaft_length)
        self.forgetting, self.window = float(forgetting), float(window)
        self.f_th, self.t_th, self.hold_off, self.clamp = float(f_th), float(t_th), float(hold_off), bool(clamp)
        self._n_window = max(1, int(round(self.window / self.dt)))
        self._decay = math.exp(-self.forgetting * self.dt)
        self._decay_window = self._decay ** self._n_window
        self.reset()

    def reset(self) -> None:
        self.d_hat = self.d0
        self._r = 0.0
        self._q = 0.0
        self._buf_ff = np.zeros(self._n_window)
        self._buf_ft = np.zeros(self._n_window)
        self._count = 0  # samples since t_k
        self._outside = False
        self.frozen = True
        self.m_hat = float("nan")

    def update(self, f_xy: np.ndarray, t_xy: np.ndarray, w_star: np.ndarray) -> float:
        f_r = math.hypot(f_xy[0], f_xy[1])
        t_r = math.hypot(t_xy[0], t_xy[1])
        outside = f_r > self.f_th and t_r > self.t_th
        if outside and not self._outside:  # t_k: leaving the dead zone restarts the integrals
            self._r = self._q = 0.0
            self._count = 0
        self._outside = outside
        if outside:
            i = self._count % self._n_window
            ff, ft = f_r * f_r * self.dt, f_r * t_r * self.dt
            self._r *= self._decay
            self._q *= self._decay
            if self._count >= self._n_window:  # the sample at t - T leaves the window
                self._r -= self._decay_window * self._buf_ff[i]
                self._q -= self._decay_window * self._buf_ft[i]
            self._r += ff
            self._q += ft
            self._buf_ff[i], self._buf_ft[i] = ff, ft
            self._count += 1
        if outside and self._count * self.dt >= self.hold_off + 1e-12 and self._r > 0.0:
            self.m_hat = self._q / self._r  # Eq. 12
            self.d_hat = self.l - self.m_hat  # Eq. 14, first line
            self.frozen = False
        else:
            self.d_hat += w_star[0] * self.dt  # Eq. 14, second line
            self.frozen = True
        if self.clamp:
            self.d_hat = min(max(self.d_hat, 0.0), self.l)
        return self.d_hat

    def estimates(self) -> dict[str, float]:
        return {"d_hat": self.d_hat, "m_hat": self.m_hat, "frozen": float(self.frozen)}


class ForceDerivative:
    """``f_dot`` for the adaptive laws: derivative of the force after a first-order low-pass filter.

    The paper does not say how ``f_dot`` is obtained; differentiating a noisy force needs a filter. The filter
    has time constant ``tau`` (s); the derivative is the filter's own state derivative, ``(f - f_filt) / tau``.
    """

    def __init__(self, dt: float, tau: float):
        self.dt, self.tau = float(dt), float(tau)
        self._alpha = self.dt / (self.tau + self.dt)
        self.reset()

    def reset(self) -> None:
        self.f = None

    def update(self, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(filtered f, f_dot)``."""
        if self.f is None:
            self.f = np.array(f, dtype=float)
        f_dot = (f - self.f) / (self.tau + self.dt)
        self.f = self.f + self._alpha * (f - self.f)
        return self.f, f_dot


class AdaptiveDepth:
    """Adaptive depth estimation of Appendix 2.

    With a known wall stiffness ``g`` it is the normalised gradient law of Eq. 17:
    ``d_hat_dot = d_dot* + k1 (f_x_dot + g k f_x) omega_y* / (eps + omega_x*^2 + omega_y*^2)
    - k1 (f_y_dot + g k f_y) omega_x* / (eps + omega_x*^2 + omega_y*^2)``.

    With ``g=None`` (stiffness unknown) it is the joint gradient law of Eq. 19 on ``(d, g)``:
    ``d_hat_dot = d_dot* + k1 (f_x_dot + g_hat k f_x) omega_y* - k1 (f_y_dot + g_hat k f_y) omega_x*``,
    ``g_hat_dot = -k1_g (f_x_dot + g_hat k f_x) k f_x - k1_g (f_y_dot + g_hat k f_y) k f_y``.
    The paper writes one gain ``k1`` for both lines; in SI units the excitation of the ``g`` direction
    (``(k f)^2 ~ 1e-5``) is orders of magnitude below that of ``d`` (``omega^2 ~ 1e-3``), so ``k1_g`` is separate
    (set ``k1_g = k1`` for the paper's law). ``g_hat`` is kept above ``g_min``.

    Args:
        d0: initial estimate (m). dt: update period (s). k: the force-loop gain of Eq. 5 (m/(s N)).
        k1: gradient gain. eps: normalisation (rad^2/s^2, Eq. 17). g: known stiffness (N/m) or None.
        g0: initial ``g_hat`` (N/m) for Eq. 19. k1_g: gain of the ``g_hat`` law. tau: force-derivative filter (s).
        shaft_length: ``l``; ``d_hat`` is kept within ``[0, l]``.
    """

    def __init__(self, d0: float, dt: float, k: float, shaft_length: float, k1: float = 3e-3, eps: float = 1e-4,
                 g: float | None = None, g0: float = 300.0, k1_g: float = 1e6, tau: float = 0.1,
                 g_min: float = 1.0):
        self.d0, self.dt, self.k, self.l = float(d0), float(dt), float(k), float(shaft_length)
        self.k1, self.eps, self.k1_g, self.g_min = float(k1), float(eps), float(k1_g), float(g_min)
        self.g_known = None if g is None else float(g)
        self.g0 = float(g0)
        self._deriv = ForceDerivative(dt, tau)
        self.reset()

    def reset(self) -> None:
        self.d_hat = self.d0
        self.g_hat = self.g_known if self.g_known is not None else self.g0
        self._deriv.reset()

    def update(self, f_xy: np.ndarray, t_xy: np.ndarray, w_star: np.ndarray) -> float:
        f, f_dot = self._deriv.update(np.asarray(f_xy, dtype=float))
        wx, wy = w_star[1], w_star[2]
        g = self.g_hat
        ex = f_dot[0] + g * self.k * f[0]  # = -g (d_hat - d) omega_y* by Eq. 18
        ey = f_dot[1] + g * self.k * f[1]  # = +g (d_hat - d) omega_x*
        if self.g_known is not None:  # Eq. 17
            d_dot = w_star[0] + self.k1 * (ex * wy - ey * wx) / (self.eps + wx * wx + wy * wy)
        else:  # Eq. 19
            d_dot = w_star[0] + self.k1 * (ex * wy - ey * wx)
            g_dot = -self.k1_g * (ex * self.k * f[0] + ey * self.k * f[1])
            self.g_hat = max(self.g_min, g + g_dot * self.dt)
        self.d_hat = min(max(self.d_hat + d_dot * self.dt, 0.0), self.l)
        return self.d_hat

    def estimates(self) -> dict[str, float]:
        return {"d_hat": self.d_hat, "g_hat": self.g_hat}



class JointLeastSquaresDepth:
    """Recursive least squares on the linear parametrisation of Eq. 18: wall stiffness (and depth) identified.

    Not in the paper: its Eq. 19 is a gradient law on the same model, which does not identify ``g`` (README,
    "Why Eq. 19 does not identify g"). Eq. 18 is linear in ``theta = (g, g delta)``. With ``D(t) = d0 +
    int d_dot*`` (the commanded insertion; the tool slides through the trocar as commanded) the offset
    ``delta = d - D`` is constant, and with ``e = d_hat - D`` and ``v`` a known extra lateral velocity of the
    trocar point (the probe, below):
    ``f_x_dot = -g (k f_x + v_x + e omega_y*) + g delta omega_y*``,
    ``f_y_dot = -g (k f_y + v_y - e omega_x*) - g delta omega_x*``.
    Both sides pass through the same first-order filter ``1/(tau s + 1)`` (a state-variable filter: the left
    side is the derivative of the filtered force, so no raw derivative is taken and the discrete relation is
    exact for a force that changes at the sampled rate). ``theta`` is the exponentially forgotten least-squares
    solution, updated once per control period and axis: ``K = P phi / (1 + phi' P phi)``,
    ``theta <- theta + K (y - phi' theta)``, ``P <- (P - K phi' P) / mu``, ``mu = e^{-lambda dt}``; the trace of
    ``P`` is capped at ten times its initial value so that forgetting during unexcited phases cannot wind it up.
    ``g_hat = theta_1`` (kept above ``g_min``).

    Identifiability: at a force steady state (``f_dot = 0``) both regressors are proportional to
    ``(-d, 1) omega`` (with ``v = 0``), so the data fix only ``theta_2 / theta_1`` (the depth), never the scale
    ``g``. ``g`` is learnt from force transients only (``f_dot = -g k (f - f_ss)``): the decay of the force while
    a slow depth estimate converges, or the response to a probe.

    Depth (``depth_law``): ``"ls"``: ``d_hat = D + theta_2 / theta_1``, the least-squares depth, which needs no
    ``g`` and converges within a few tenths of a second, too fast to leave a force transient from which ``g``
    could be learnt; ``"eq17"``: the normalised gradient law of Eq. 17 with ``g := g_hat`` (certainty
    equivalence), whose slower convergence leaves the force transient that identifies ``g``.

    Probe: with ``probe_velocity > 0`` the estimator asks for a known lateral velocity of the trocar point,
    ``v = probe_velocity (s(t), s(t - P/4))`` with ``s`` a unit square wave of period ``P = probe_period``; the
    controller adds it to ``(k f_x, k f_y)`` (``probe`` attribute). It loads the wall with about
    ``probe_velocity / k`` newtons and identifies ``g`` even when ``d_hat = d``.

    Args:
        d0: initial depth estimate (m). dt: update period (s). k: force-loop gain of Eq. 5 (m/(s N)).
        shaft_length: ``l``; ``d_hat`` is kept within ``[0, l]``. g0: initial ``g_hat`` (N/m).
        forgetting: ``lambda`` (1/s; 0 keeps all data). tau: filter time constant (s).
        sigma_g, sigma_d: prior standard deviations of ``g`` (N/m) and ``d`` (m), relative to an equation error
            of 1 N/s. depth_law: ``"ls"`` or ``"eq17"``. k1, eps: gains of Eq. 17 (``depth_law="eq17"``).
        probe_velocity (m/s), probe_period (s): the probe. g_min: floor on ``g_hat`` (N/m).
    """

    def __init__(self, d0: float, dt: float, k: float, shaft_length: float, g0: float = 300.0,
                 forgetting: float = 0.0, tau: float = 0.1, sigma_g: float = 1000.0, sigma_d: float = 0.3,
                 depth_law: str = "ls", k1: float = 3e-3, eps: float = 1e-4, probe_velocity: float = 0.0,
                 probe_period: float = 8.0, g_min: float = 1.0):
        if depth_law not in ("ls", "eq17"):
            raise ValueError(f"depth_law must be 'ls' or 'eq17', got {depth_law!r}")
        if not forgetting >= 0.0:
            raise ValueError(f"forgetting must be >= 0 (1/s), got {forgetting}")
        if probe_velocity != 0.0 and depth_law != "ls":
            raise ValueError("probe_velocity needs depth_law 'ls' (Eq. 17 does not model the probe)")
        if not (probe_velocity >= 0.0 and probe_period > 0.0):
            raise ValueError(f"probe_velocity must be >= 0 m/s and probe_period > 0 s, got {probe_velocity}, "
                             f"{probe_period}")
        self.d0, self.dt, self.k, self.l = float(d0), float(dt), float(k), float(shaft_length)
        self.g0, self.forgetting, self.g_min = float(g0), float(forgetting), float(g_min)
        self.depth_law = depth_law
        self.probe_velocity, self.probe_period = float(probe_velocity), float(probe_period)
        self._mu = math.exp(-self.forgetting * self.dt)
        self._deriv = ForceDerivative(dt, tau)
        self._alpha = self.dt / (float(tau) + self.dt)
        self._p0 = np.diag([float(sigma_g) ** 2, (float(sigma_d) * self.g0) ** 2])
        self._p_max = 10.0 * np.trace(self._p0)
        # Eq. 17 with g := g_hat, for depth_law="eq17"
        self._gradient = AdaptiveDepth(d0, dt, k, shaft_length, k1=k1, eps=eps, g=g0, tau=tau)
        self.reset()

    def reset(self) -> None:
        self.d_hat = self.d0
        self.g_hat = self.g0
        self._big_d = self.d0  # D(t)
        self.theta = np.array([self.g0, 0.0])
        self.P = self._p0.copy()
        # filtered (k f_x + v_x + e w_y, k f_y + v_y - e w_x, w_y, -w_x); it starts at rest (no command and no
        # force before the first sample, as in the env, whose command starts at t = 0)
        self._fu = np.zeros(4)
        self._step = 0
        self.probe = np.zeros(2)
        self._gradient.reset()

    def _probe(self, t: float) -> np.ndarray:
        if self.probe_velocity == 0.0:
            return self.probe
        phase = (t / self.probe_period) % 1.0
        sx = 1.0 if phase < 0.5 else -1.0
        sy = 1.0 if (phase - 0.25) % 1.0 < 0.5 else -1.0
        return self.probe_velocity * np.array([sx, sy])

    def update(self, f_xy: np.ndarray, t_xy: np.ndarray, w_star: np.ndarray) -> float:
        f, f_dot = self._deriv.update(np.asarray(f_xy, dtype=float))  # f_dot: derivative of the filtered force
        for phi, y in ((np.array([-self._fu[0], self._fu[2]]), f_dot[0]),
                       (np.array([-self._fu[1], self._fu[3]]), f_dot[1])):
            p_phi = self.P @ phi
            gain = p_phi / (1.0 + phi @ p_phi)
            self.theta = self.theta + gain * (y - phi @ self.theta)
            self.P = self.P - np.outer(gain, p_phi)
        if self._mu < 1.0:
            self.P /= self._mu
            tr = np.trace(self.P)
            if tr > self._p_max:
                self.P *= self._p_max / tr
        self.g_hat = max(self.g_min, float(self.theta[0]))
        if self.depth_law == "ls":
            self.d_hat = min(max(self._big_d + self.theta[1] / self.g_hat, 0.0), self.l)
        else:
            self._gradient.g_known = self._gradient.g_hat = self.g_hat
            self.d_hat = self._gradient.update(f_xy, t_xy, w_star)
        # inputs of this control period (they shape the next force samples): the sent d_hat and the probe
        self.probe = self._probe(self._step * self.dt)
        self._step += 1
        wx, wy = w_star[1], w_star[2]
        e = self.d_hat - self._big_d
        u = np.array([self.k * f_xy[0] + self.probe[0] + e * wy, self.k * f_xy[1] + self.probe[1] - e * wx,
                      wy, -wx])
        self._fu = self._fu + self._alpha * (u - self._fu)
        self._big_d += w_star[0] * self.dt
        return self.d_hat

    def estimates(self) -> dict[str, float]:
        return {"d_hat": self.d_hat, "g_hat": self.g_hat}
