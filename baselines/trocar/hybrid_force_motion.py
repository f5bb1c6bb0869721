"""Hybrid force/motion control through a trocar (Krupa et al., Eq. 5) with three depth sources.

Eq. 5: ``q_dot* = J_N^{-1}(q) M(d_hat) (k f_x, k f_y, W*)``. The lateral forces are servoed to zero with gain
``k`` (the programmed apparent damping, m/(s N)), the surgeon's 4-DOF command ``W*`` is executed about the
estimated trocar point. The policy computes the tip twist ``M(d_hat) (k f_x, k f_y, W*)`` and sends it as the
env's normalised ``tip_twist`` action; the env applies ``J_N^{-1}`` (Eq. 4), as the robot controller does.

The policy reads only the observation (F/T sensor, command) and the env's public parameters (control period,
observation layout, action scaling, shaft length ``l``).
"""

from __future__ import annotations

from types import MappingProxyType

import numpy as np

from baselines.trocar.depth_estimation import AdaptiveDepth, ConstantDepth, JointLeastSquaresDepth, LeastSquaresDepth
from surg_envs.geometry.trocar_kinematics import tip_twist_from_trocar_twist
from surg_envs.policy import Policy

# apparent damping: 1 mm/s of lateral motion per newton (domain notes: consistent with the paper's +-5 N
# for a 0.2 m depth error at 1.5 deg/s, Eq. 16 at steady state)
DEFAULT_K = 1e-3


class HybridForceMotionPolicy(Policy):
    """Base of the three hybrid force/motion policies; subclasses choose the depth estimator."""

    supported_envs = ()  # the trocar env rows list these policies
    requires_env_params = frozenset({"control_dt", "obs_layout", "twist_scale", "shaft_length", "action_mode"})
    requires_action_mode = "tip_twist"
    _common = {"k": DEFAULT_K, "d0": 0.15}

    def __init__(self, observation_space, action_space, env_params=None, **params):
        super().__init__(observation_space, action_space, env_params, **params)
        p = self.env_params
        if not self.params["k"] > 0:
            raise ValueError(f"k must be > 0 (m/(s N)), got {self.params['k']}")
        if not 0.0 <= self.params["d0"] <= p["shaft_length"]:
            raise ValueError(f"d0 must be in [0, {p['shaft_length']}] m, got {self.params['d0']}")
        layout = p["obs_layout"]
        self._f = slice(*layout["ft_force"])
        self._t = slice(*layout["ft_torque"])
        self._w = slice(*layout["command"])
        self._inv_scale = 1.0 / np.asarray(p["twist_scale"], dtype=float)
        self.dt = float(p["control_dt"])
        self.k = float(self.params["k"])
        self.estimator = self._make_estimator()
        self._twist = np.zeros(6)

    def _make_estimator(self):
        raise NotImplementedError

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.estimator.reset()
        self._estimates = self.estimator.estimates()

    def act(self, observation: np.ndarray) -> np.ndarray:
        obs = np.asarray(observation, dtype=float)
        f = obs[self._f]
        w_star = obs[self._w]
        d_hat = self.estimator.update(f[:2], obs[self._t][:2], w_star)
        # r_p* = (k f_x, k f_y, W*) and r_c* = M(d_hat) r_p* (Eqs. 3 and 5)
        tw = self._twist
        tw[0] = self.k * f[0]
        tw[1] = self.k * f[1]
        probe = getattr(self.estimator, "probe", None)
        if probe is not None:  # a known lateral excitation requested by the estimator (JointLeastSquaresDepth)
            tw[0] += probe[0]
            tw[1] += probe[1]
        tw[2:] = w_star
        tip_twist_from_trocar_twist(tw, d_hat, out=tw)
        self._estimates = self.estimator.estimates()
        return np.clip(tw * self._inv_scale, -1.0, 1.0).astype(np.float32)


class HybridConstantPolicy(HybridForceMotionPolicy):
    """Eq. 5 with the constant depth estimate d_hat = d0 (Sec. 1.3, first strategy).

    Parameters: ``k`` (m/(s N), 1e-3), ``d0`` (m, 0.15), ``integrate_command`` (False: d_hat stays d0).
    """

    name = "hybrid_constant"
    defaults = MappingProxyType({**HybridForceMotionPolicy._common, "integrate_command": False})

    def _make_estimator(self):
        return ConstantDepth(self.params["d0"], self.dt, self.params["integrate_command"])


class HybridLeastSquaresPolicy(HybridForceMotionPolicy):
    """Eq. 5 with the robust least-squares depth estimate of Appendix 1 (Eqs. 10-14).

    Parameters: ``k`` (1e-3 m/(s N)), ``d0`` (0.15 m), ``forgetting`` lambda (1.0 1/s), ``window`` T (2.0 s),
    ``f_th`` (0.5 N), ``t_th`` (0.03 N m), ``hold_off`` T0 (0.2 s). The thresholds sit ten and six noise standard
    deviations above the default F/T noise (0.05 N, 0.005 N m): noise inflates ``R`` (the ``f_r^2`` sum) more
    than ``Q`` and biases ``m_hat`` low, by about ``2 sigma^2 / f_r^2``, so samples near the noise floor are
    excluded. A lower ``f_th`` (0.3 N) converged as fast but left up to 8.5 % final depth error on scenario 1.
    """

    name = "hybrid_ls"
    defaults = MappingProxyType({**HybridForceMotionPolicy._common, "forgetting": 1.0, "window": 2.0,
                                 "f_th": 0.5, "t_th": 0.03, "hold_off": 0.2})

    def _make_estimator(self):
        p = self.params
        return LeastSquaresDepth(p["d0"], self.dt, self.env_params["shaft_length"], p["forgetting"], p["window"],
                                 p["f_th"], p["t_th"], p["hold_off"])


class HybridAdaptivePolicy(HybridForceMotionPolicy):
    """Eq. 5 with the adaptive depth estimate of Appendix 2: Eq. 17 when the wall stiffness ``g`` is given,
    the joint depth/stiffness law of Eq. 19 when ``g`` is None.

    Parameters: ``k`` (1e-3 m/(s N)), ``d0`` (0.15 m), ``g`` (known stiffness N/m, or None), ``k1`` (gradient gain;
    default 3e-3 for Eq. 17, whose normalisation makes the convergence rate about ``k1 g`` = 1.5 1/s at
    g = 500 N/m; for Eq. 19 the rate is ``k1 g |omega*|^2`` and ``k1`` defaults to 2.0, the same rate at
    1.5 deg/s on both axes), ``eps`` (1e-4 rad^2/s^2, a tenth of ``|omega*|^2`` in the paper's experiment),
    ``g0`` (300 N/m), ``k1_g`` (1e6), ``tau`` (force-derivative filter, 0.1 s). Faster gains lower the peak
    force but let F/T noise through ``f_dot`` into ``d_hat``; these values keep the peak under 2 N on both Fig. 3
    scenarios with the default sensor noise.

    With ``g`` None, ``joint_law`` picks the joint depth/stiffness law: ``"eq19"`` (default; the paper's gradient
    law, which does not identify ``g``: README, "Why Eq. 19 does not identify g"), ``"eq17_rls"`` (recursive
    least squares on Eq. 18's ``(g, g delta)`` for ``g_hat``, Eq. 17 with ``g := g_hat`` for ``d_hat``; ``g_hat``
    is learnt from the force transient of the depth convergence) or ``"rls"`` (the least-squares depth too; it
    converges before any force builds up, so ``g_hat`` is not identified unless ``probe_velocity`` > 0 (m/s, 0)
    adds a known lateral square-wave velocity of period ``probe_period`` (8 s) at the trocar, loading the wall
    with about ``probe_velocity / k`` N). ``forgetting`` (1/s, 0), ``sigma_g`` (N/m, 1000) and ``sigma_d``
    (m, 0.3) set the least-squares forgetting and prior (``baselines.trocar.depth_estimation.
    JointLeastSquaresDepth``); for ``"eq17_rls"`` ``k1`` defaults to Eq. 17's 3e-3.
    """

    name = "hybrid_adaptive"
    defaults = MappingProxyType({**HybridForceMotionPolicy._common, "g": None, "k1": None, "eps": 1e-4,
                                 "g0": 300.0, "k1_g": 1e6, "tau": 0.1, "joint_law": "eq19",
                                 "forgetting": 0.0, "sigma_g": 1000.0, "sigma_d": 0.3, "probe_velocity": 0.0,
                                 "probe_period": 8.0})

    def _make_estimator(self):
        p = self.params
        g = p["g"]
        if g is not None and not g > 0:
            raise ValueError(f"g must be > 0 N/m or None (unknown), got {g}")
        if p["joint_law"] not in ("eq19", "rls", "eq17_rls"):
            raise ValueError(f"joint_law must be 'eq19', 'rls' or 'eq17_rls', got {p['joint_law']!r}")
        if (g is not None or p["joint_law"] != "rls") and p["probe_velocity"] != 0.0:
            raise ValueError("probe_velocity needs g None and joint_law 'rls' (Eqs. 17 and 19 do not model the "
                             f"probe), got {p['probe_velocity']}")
        if g is None and p["joint_law"] != "eq19":
            return JointLeastSquaresDepth(
                p["d0"], self.dt, self.k, self.env_params["shaft_length"], g0=p["g0"], forgetting=p["forgetting"],
                tau=p["tau"], sigma_g=p["sigma_g"], sigma_d=p["sigma_d"],
                depth_law="ls" if p["joint_law"] == "rls" else "eq17", k1=3e-3 if p["k1"] is None else p["k1"],
                eps=p["eps"], probe_velocity=p["probe_velocity"], probe_period=p["probe_period"])
        k1 = p["k1"] if p["k1"] is not None else (3e-3 if g is not None else 2.0)
        return AdaptiveDepth(p["d0"], self.dt, self.k, self.env_params["shaft_length"], k1=k1, eps=p["eps"], g=g,
                             g0=p["g0"], k1_g=p["k1_g"], tau=p["tau"])
