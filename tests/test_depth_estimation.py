"""Depth and stiffness estimators of the trocar controllers: forgetting, identifiability of g, g_hat in the env.

The closed-loop model is Eq. 18 (Krupa et al., Appendix 2), integrated with the control period:
``f_x_dot = -g (k f_x + v_x + (d_hat - d) omega_y*)``, ``f_y_dot = -g (k f_y + v_y - (d_hat - d) omega_x*)``,
with ``v`` the estimator's lateral probe (zero unless it asks for one).
"""

import gymnasium as gym
import numpy as np
import pytest

from baselines.registry import make_policy
from baselines.trocar.depth_estimation import AdaptiveDepth, JointLeastSquaresDepth, LeastSquaresDepth
from surg_envs.configs import load_config

K, DT, W = 1e-3, 0.01, np.deg2rad(1.5)


def square_command(t: float) -> np.ndarray:
    """Krupa Fig. 3's command: omega_x*, omega_y* square waves of +-1.5 deg/s, period 10 s, a quarter apart."""
    wx = W if (t % 10) < 2.5 or (t % 10) >= 7.5 else -W
    wy = W if ((t - 2.5) % 10) < 2.5 or ((t - 2.5) % 10) >= 7.5 else -W
    return np.array([0.0, wx, wy, 0.0])


def simulate_eq18(est, g, d, horizon=20.0, noise=0.0, g_after=None, t_change=None, command=square_command,
                  f0=(0.0, 0.0)):
    """Run ``est`` in the Eq. 18 closed loop; returns the g_hat history (one per control period)."""
    return _simulate(est, g, d, horizon, noise, g_after, t_change, command, f0)[0]


def _simulate(est, g, d, horizon=20.0, noise=0.0, g_after=None, t_change=None, command=square_command,
              f0=(0.0, 0.0)):
    """As simulate_eq18, returning the g_hat and d_hat histories."""
    rng = np.random.default_rng(0)
    f, g_hats, d_hats = np.array(f0, dtype=float), [], []
    for i in range(int(round(horizon / DT))):
        t = i * DT
        gt = g_after if t_change is not None and t >= t_change else g
        w = command(t)
        d_hat = est.update(f + noise * rng.standard_normal(2), np.zeros(2), w)
        v = getattr(est, "probe", np.zeros(2))
        e = d_hat - d
        f = f + DT * np.array([-gt * (K * f[0] + v[0] + e * w[2]), -gt * (K * f[1] + v[1] - e * w[1])])
        g_hats.append(est.g_hat)
        d_hats.append(d_hat)
    return np.array(g_hats), np.array(d_hats)


# ------------------------------------------------------------------ LS depth (Appendix 1): forgetting factor

def _ls_run(forgetting, m_before=0.3, m_after=0.1, t_change=5.0, t_end=6.5, window=100.0):
    """Constant lateral force, the sensor-to-incision distance m = l - d jumps at t_change (the true depth
    changes); returns the final m_hat and the per-sample m values."""
    est = LeastSquaresDepth(d0=0.2, dt=DT, shaft_length=0.4, forgetting=forgetting, window=window, hold_off=0.0)
    f = np.array([2.0, 0.0])
    ms = [m_before if i * DT < t_change else m_after for i in range(int(round(t_end / DT)))]
    for m in ms:
        est.update(f, np.array([0.0, m * f[0]]), np.zeros(4))
    return est.m_hat, np.array(ms)


def test_least_squares_forgetting_weights_samples_exponentially():
    """Eqs. 12-13 with a window longer than the run: m_hat is the e^{-lambda (t - tau)}-weighted mean of m."""
    lam = 1.5
    m_hat, ms = _ls_run(lam)
    weights = np.exp(-lam * DT) ** np.arange(len(ms))[::-1]
    assert m_hat == pytest.approx(np.sum(weights * ms) / np.sum(weights), rel=1e-9)


def test_least_squares_shorter_forgetting_time_tracks_a_depth_change_faster():
    err = {lam: abs(_ls_run(lam)[0] - 0.1) for lam in (0.0, 1.0, 4.0)}
    # 1.5 s after the change: no forgetting still averages the old depth in, lambda = 4 1/s has tracked it
    assert err[0.0] > 0.1  # (5 * 0.3 + 1.5 * 0.1) / 6.5 = 0.254
    assert err[4.0] < 1e-3  # 0.2 e^{-6}
    assert err[4.0] < err[1.0] < err[0.0]


# ------------------------------------------------------------------ g: what a steady force tells (nothing)

def _held_depth_command(t):
    """Constant omega* of 1.5 deg/s on both axes (no switching)."""
    return np.array([0.0, W, W, 0.0])


@pytest.mark.parametrize("g", [250.0, 1000.0])
def test_steady_force_carries_no_stiffness_information(g):
    """d_hat held at d0 = 0.3 m (gradient gain 0), d = 0.1 m, constant omega*: the force rises to the steady
    state of Eq. 18, ``k f = -(d_hat - d) omega``, which does not depend on g. Once there, each sample's
    regressor is orthogonal to theta = (g, g delta) itself: the information the least-squares estimator gains has
    theta's direction (the scale g at a fixed depth) in its null space."""
    rls = JointLeastSquaresDepth(d0=0.3, dt=DT, k=K, shaft_length=0.4, g0=400.0, depth_law="eq17", k1=0.0)
    t_steady = 12.0 / (g * K)  # twelve force-loop time constants
    simulate_eq18(rls, g, 0.1, horizon=t_steady, command=_held_depth_command)
    info_before = np.linalg.inv(rls.P)
    e = 0.3 - 0.1  # 5 s more from the reached steady force; the estimator keeps its state
    simulate_eq18(rls, g, 0.1, horizon=5.0, command=_held_depth_command, f0=(-e * W / K, e * W / K))
    gained = np.linalg.inv(rls.P) - info_before
    theta_dir = np.array([1.0, 0.1 - 0.3])  # (g, g delta) / g
    assert np.linalg.norm(gained) > 1e-3  # the steady phase is informative (about the depth) ...
    assert np.linalg.norm(gained @ theta_dir) < 1e-6 * np.linalg.norm(gained) * np.linalg.norm(theta_dir)
    assert rls.d0 + rls.theta[1] / rls.theta[0] == pytest.approx(0.1, abs=1e-4)  # ... and the depth is right


@pytest.mark.parametrize("g", [250.0, 1000.0])
def test_eq19_reads_a_steady_force_as_a_stiffness_error(g):
    """Eq. 19 started at the true g, d_hat held: at a steady force its residual f_dot + g_hat k f equals
    g_hat k f, and its g line drives g_hat down, whatever the true g."""
    e = 0.3 - 0.1
    eq19 = AdaptiveDepth(d0=0.3, dt=DT, k=K, shaft_length=0.4, k1=0.0, g=None, g0=g, tau=0.1)
    g19 = simulate_eq18(eq19, g, 0.1, horizon=2.0, command=_held_depth_command, f0=(-e * W / K, e * W / K))
    assert np.all(np.diff(g19) <= 0.0) and g19[-1] < 0.5 * g


@pytest.mark.parametrize("g", [250.0, 1000.0])
def test_force_transient_identifies_stiffness(g):
    """The same held d_hat from a zero force: its exponential approach to the steady state,
    f_dot = -g k (f - f_ss), identifies g."""
    rls = JointLeastSquaresDepth(d0=0.3, dt=DT, k=K, shaft_length=0.4, g0=400.0, depth_law="eq17", k1=0.0)
    g_hats = simulate_eq18(rls, g, 0.1, horizon=5.0, command=_held_depth_command)
    assert g_hats[-1] == pytest.approx(g, rel=0.01)


# ------------------------------------------------------------------ the joint laws on Fig. 3's command

def test_eq19_does_not_identify_g_on_fig3_command():
    """Documents the paper's law (no assertion of a fix): during the depth transient g_hat sits at its floor."""
    est = AdaptiveDepth(d0=0.3, dt=DT, k=K, shaft_length=0.4, k1=2.0, g=None, g0=300.0)
    g_hats = simulate_eq18(est, 500.0, 0.1)
    assert np.all(g_hats[50:250] == est.g_min)
    assert est.d_hat == pytest.approx(0.1, abs=1e-3)


def test_joint_rls_with_eq17_depth_identifies_g_from_the_depth_transient():
    est = JointLeastSquaresDepth(d0=0.3, dt=DT, k=K, shaft_length=0.4, g0=300.0, depth_law="eq17")
    g_hats, d_hats = _simulate(est, 500.0, 0.1, noise=0.05)
    assert g_hats[-1] == pytest.approx(500.0, rel=0.03)
    assert est.d_hat == pytest.approx(0.1, abs=2e-3)
    # certainty equivalence: the depth converges as Eq. 17 does with the true g, not as with g0
    d_err = {}
    for g_eq17 in (300.0, 500.0):
        _, d_known = _simulate(AdaptiveDepth(d0=0.3, dt=DT, k=K, shaft_length=0.4, k1=3e-3, g=g_eq17), 500.0, 0.1)
        d_err[g_eq17] = np.abs(d_known[:300] - 0.1)
    gap_to_true_g = np.max(np.abs(np.abs(d_hats[:300] - 0.1) - d_err[500.0]))
    assert gap_to_true_g < 0.3 * np.max(np.abs(d_err[300.0] - d_err[500.0]))


def test_joint_rls_depth_is_fast_and_leaves_g_unidentified_unless_probed():
    """The least-squares depth converges before a force transient builds up: nothing identifies g. A known
    lateral probe does."""
    plain = JointLeastSquaresDepth(d0=0.3, dt=DT, k=K, shaft_length=0.4, g0=300.0, depth_law="ls")
    g_plain = simulate_eq18(plain, 500.0, 0.1, horizon=20.0)
    assert plain.d_hat == pytest.approx(0.1, abs=1e-4)
    assert abs(g_plain[-1] - 500.0) > 0.3 * 500.0
    probed = JointLeastSquaresDepth(d0=0.3, dt=DT, k=K, shaft_length=0.4, g0=300.0, depth_law="ls",
                                    probe_velocity=5e-4)
    g_probed = simulate_eq18(probed, 500.0, 0.1, horizon=20.0)
    assert g_probed[-1] == pytest.approx(500.0, rel=0.02)
    assert probed.d_hat == pytest.approx(0.1, abs=1e-3)


def test_joint_rls_forgetting_tracks_a_stiffness_change():
    """g drops from 500 to 300 N/m at t = 20 s under a probe: with forgetting g_hat follows, without it lags."""
    ends = {}
    for lam in (0.0, 0.5):
        est = JointLeastSquaresDepth(d0=0.3, dt=DT, k=K, shaft_length=0.4, g0=400.0, depth_law="ls",
                                     probe_velocity=5e-4, forgetting=lam)
        ends[lam] = simulate_eq18(est, 500.0, 0.1, horizon=40.0, g_after=300.0, t_change=20.0)[-1]
    assert ends[0.5] == pytest.approx(300.0, rel=0.05)
    assert ends[0.0] > 1.2 * 300.0


def test_joint_rls_errors():
    with pytest.raises(ValueError, match="depth_law"):
        JointLeastSquaresDepth(0.3, DT, K, 0.4, depth_law="gradient")
    with pytest.raises(ValueError, match="probe_velocity"):
        JointLeastSquaresDepth(0.3, DT, K, 0.4, depth_law="eq17", probe_velocity=1e-3)
    with pytest.raises(ValueError, match="forgetting"):
        JointLeastSquaresDepth(0.3, DT, K, 0.4, forgetting=-1.0)


# ------------------------------------------------------------------ g_hat in TrocarTeleop (Fig. 3 scenario 1)

def _scenario1_g_hat(**policy_kwargs):
    cfg = load_config("trocar/krupa_fig3_scenario1")
    env = gym.make(cfg["env_id"], **cfg["env_kwargs"])
    pol = make_policy("hybrid_adaptive", cfg["env_id"], env.observation_space, env.action_space,
                      env.unwrapped.policy_params(), **{**cfg["policy_kwargs"], **policy_kwargs})
    obs, _ = env.reset(seed=0)
    pol.reset(seed=0)
    done, max_force = False, 0.0
    while not done:
        obs, _, terminated, truncated, info = env.step(pol.act(obs))
        done = terminated or truncated
        max_force = max(max_force, info["lateral_force_N"])
    return pol.estimates["g_hat"], abs(pol.estimates["d_hat"] - info["true_depth_m"]), max_force


@pytest.mark.parametrize("kwargs", [{"joint_law": "eq17_rls"}, {"joint_law": "rls", "probe_velocity": 5e-4}],
                         ids=["eq17_rls", "rls+probe"])
def test_joint_laws_estimate_g_within_20_percent_in_scenario1(kwargs):
    g_hat, d_err, max_force = _scenario1_g_hat(g=None, **kwargs)
    assert g_hat == pytest.approx(500.0, rel=0.2), g_hat
    assert d_err < 0.005 and max_force < 2.0


def test_hybrid_adaptive_joint_law_errors():
    cfg = load_config("trocar/krupa_fig3_scenario1")
    env = gym.make(cfg["env_id"])
    args = (cfg["env_id"], env.observation_space, env.action_space, env.unwrapped.policy_params())
    with pytest.raises(ValueError, match="joint_law"):
        make_policy("hybrid_adaptive", *args, joint_law="gauss")
    with pytest.raises(ValueError, match="probe_velocity"):
        make_policy("hybrid_adaptive", *args, g=500.0, probe_velocity=1e-3)
    with pytest.raises(ValueError, match="probe_velocity"):
        make_policy("hybrid_adaptive", *args, joint_law="eq17_rls", probe_velocity=1e-3)
