"""Image-Jacobian identification (Eq. 8) and the staged / direct visual servo (Eq. 9, Sec. 2.3) on a synthetic
linear plant s_dot = J_true W (+ measurement noise), independent of any env."""

import math

import numpy as np
import pytest

from baselines.clamping import image_jacobian as ij
from baselines.clamping.visual_servo import (
    DirectVisualServo,
    PhiFirstDirectVisualServo,
    ServoSettings,
    StagedVisualServo,
    eq9_command,
    saturate,
)
from surg_envs.sensors.laser_features import PAPER_TARGET, feature_error
from surg_envs.sensors.laser_features import wrap_angle as lf_wrap

# Eq. 7 structure; magnitudes of a laparoscope ~10 cm away: px/rad for omega, px/m for d_dot, rad/rad for phi
J_TRUE = np.array(
    [
        [0.0, 900.0, -150.0, 0.0],
        [0.0, 120.0, 800.0, 0.0],
        [-3000.0, 20.0, -10.0, 5.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
# mirrored, rotated view: negative J_i44 and a rotated (u, v) block
J_MIRROR = np.array(
    [
        [0.0, -300.0, 700.0, 0.0],
        [0.0, -650.0, -250.0, 0.0],
        [2500.0, 0.0, 15.0, 0.0],
        [0.0, 0.0, 0.0, -1.0],
    ]
)
# a real scene breaks Sec. 2.2's property iii a little: omega_x, omega_y then also turn phi (J_i42, J_i43 != 0)
J_COUPLED = J_TRUE.copy()
J_COUPLED[3, 1:3] = [0.3, -0.2]
NOISE = np.array([0.3, 0.3, 0.3, 0.002])  # px, px, px, rad
S0 = np.array([250.0, 200.0, 60.0, math.radians(40.0)])
DT = 0.01


def simulate(controller, J_true, s0=S0, target=PAPER_TARGET, duration=80.0, seed=0, noise=NOISE, dropout=None):
    """Closed loop on s_{k+1} = s_k + J_true W_k dt; returns arrays t, stage names, true s, commands."""
    rng = np.random.default_rng(seed)
    s = np.array(s0, dtype=float)
    ts, stages, ss, ws = [], [], [], []
    for k in range(int(round(duration / DT))):
        measured = s + rng.normal(size=4) * noise
        valid = None if dropout is None else dropout(k * DT)
        stages.append(controller.stage)
        command = controller.step(measured, target, DT, valid)
        ts.append(k * DT)
        ss.append(s.copy())
        ws.append(command)
        s = s + J_true @ command * DT
    return np.array(ts), np.array(stages), np.array(ss), np.array(ws)


def _errors(ss, target=PAPER_TARGET):
    return feature_error(target, ss)


# ---------------------------------------------------------------------------------------------------------------
# identification
# ---------------------------------------------------------------------------------------------------------------
def test_least_squares_slope_reduces_to_eq8_with_two_samples():
    x = np.array([0.0, 0.3])
    y = np.array([[1.0, 5.0], [4.0, -1.0]])
    np.testing.assert_allclose(ij.slope_least_squares(x, y), ij.eq8_two_point(y[1] - y[0], 0.1, 3.0))
    xs = np.linspace(0, 1, 50)
    assert ij.slope_least_squares(xs, 2.0 + 7.5 * xs) == pytest.approx(7.5)
    with pytest.raises(ValueError):
        ij.slope_least_squares([1.0, 1.0], [0.0, 1.0])


@pytest.mark.parametrize("back_and_forth", [False, True])
def test_probe_identifier_recovers_all_eq8_entries(back_and_forth):
    settings = ServoSettings()
    probes = ij.probes_for_entries(ij.EQ8_ENTRIES, settings.probe_speeds, 2.0, back_and_forth)
    assert [p.dof for p in probes] == [0, 1, 2, 3]
    ident = ij.ProbeIdentifier(probes)
    rng = np.random.default_rng(1)
    s = S0.copy()
    commands = []
    while True:
        command = ident.step(s + rng.normal(size=4) * NOISE, DT)
        if command is None:
            break
        assert np.count_nonzero(command) == 1  # one DOF at a time (Eq. 8)
        commands.append(command)
        s = s + J_TRUE @ command * DT
    assert len(commands) == 4 * 200
    J_hat = ident.fill(np.zeros((4, 4)))
    big = np.abs(J_TRUE) >= 100.0
    rel = np.abs(J_hat - J_TRUE)[big] / np.abs(J_TRUE)[big]
    assert rel.max() < 0.03, rel
    assert np.abs(J_hat - J_TRUE)[J_TRUE == 0.0].max() == 0.0  # entries outside Eq. 8 stay untouched
    assert abs(J_hat[3, 3] - 1.0) < 0.03
    small = [(2, 1), (2, 2), (2, 3)]  # J_i32..34: small couplings; noise-limited (~1.5-3 px/rad std here)
    assert max(abs(J_hat[r, c] - J_TRUE[r, c]) for r, c in small) < 8.0
    assert set(ident.estimates) == set(ij.EQ8_ENTRIES) and not ident.failed


def test_probe_identifier_unwraps_phi_across_pi():
    ident = ij.ProbeIdentifier([ij.Probe(ij.OMEGA_Z, math.radians(3.0), 3.0, (ij.PHI,))])
    phi = math.radians(175.0)
    while (command := ident.step([0.0, 0.0, 0.0, lf_wrap(phi)], DT)) is not None:
        phi += command[3] * DT  # crosses +180 deg after ~1.7 s
    assert ident.estimates[(ij.PHI, ij.OMEGA_Z)] == pytest.approx(1.0, rel=1e-6)


def test_probe_identifier_tolerates_dropouts_and_reports_total_loss():
    probe = ij.Probe(ij.OMEGA_Z, math.radians(3.0), 3.0, (ij.PHI,))
    ident = ij.ProbeIdentifier([probe])
    s = S0.copy()
    k = 0
    while (command := ident.step(s, DT, valid=[True, True, True, k % 3 != 0])) is not None:
        s = s + J_TRUE @ command * DT
        k += 1
    assert ident.estimates[(ij.PHI, ij.OMEGA_Z)] == pytest.approx(1.0, rel=1e-9)
    lost = ij.ProbeIdentifier([probe])
    while lost.step(s, DT, valid=[False] * 4) is not None:
        pass
    assert lost.failed == [(ij.PHI, ij.OMEGA_Z)] and not lost.estimates


def test_stage_entries_are_the_papers():
    names = {stage: [ij.entry_name(*e) for e in entries] for stage, entries in ij.STAGE_ENTRIES.items()}
    assert names == {"phi": ["J_i44"], "uv": ["J_i12", "J_i13", "J_i22", "J_i23"], "alpha": ["J_i31"]}
    assert [ij.entry_name(*e) for e in ij.EQ8_ENTRIES] == [
        "J_i12", "J_i13", "J_i22", "J_i23", "J_i31", "J_i32", "J_i33", "J_i34", "J_i44"
    ]


# ---------------------------------------------------------------------------------------------------------------
# Eq. 9 pieces
# ---------------------------------------------------------------------------------------------------------------
def test_saturation_preserves_direction_and_limits():
    w_max = np.array([0.005, 0.05, 0.05, 0.09])
    command = np.array([0.001, 0.2, -0.1, 0.0])
    sat = saturate(command, w_max)
    assert np.all(np.abs(sat) <= w_max + 1e-15)
    assert sat[1] == pytest.approx(0.05)
    np.testing.assert_allclose(sat / np.linalg.norm(sat), command / np.linalg.norm(command))
    small = np.array([0.001, 0.01, 0.0, 0.0])
    np.testing.assert_array_equal(saturate(small, w_max), small)


def test_eq9_full_law_is_lambda_J_inverse_error():
    err = np.array([10.0, -5.0, 3.0, 0.2])
    command = eq9_command(J_TRUE, err, 0.5)
    np.testing.assert_allclose(J_TRUE @ command, 0.5 * err)
    phi_only = eq9_command(J_TRUE, err, 0.5, rows=(3,), dofs=(3,))
    np.testing.assert_allclose(phi_only, [0, 0, 0, 0.1])


# ---------------------------------------------------------------------------------------------------------------
# staged controller (Sec. 2.3)
# ---------------------------------------------------------------------------------------------------------------
STAGE_ORDER = ["identify_phi", "phi", "identify_uv", "uv", "identify_alpha", "alpha", "done"]


def _spans(stages):
    """{stage: (first index, last index)} of a stage-name array."""
    return {name: (int(np.argmax(stages == name)), int(len(stages) - 1 - np.argmax(stages[::-1] == name))) for name in set(stages)}


@pytest.mark.parametrize("J_true", [J_TRUE, J_MIRROR, J_COUPLED], ids=["nominal", "mirrored", "phi-coupled"])
def test_staged_controller_converges_stage_by_stage(J_true):
    settings = ServoSettings()
    ctrl = StagedVisualServo(settings)
    t, stages, ss, ws = simulate(ctrl, J_true)
    err = _errors(ss)
    assert [name for name, _ in ctrl.stage_log] == STAGE_ORDER
    assert ctrl.converged
    span = _spans(stages)
    # identification of phi lasts the paper's 3 s and only moves omega_z
    assert t[span["phi"][0]] == pytest.approx(3.0, abs=1.5 * DT)
    assert np.count_nonzero(ws[: span["phi"][0], :3]) == 0
    # phase 1: pure rotation about z_c; saturated, so |e_phi| falls linearly at |J44| * omega_z_max
    a, b = span["phi"]
    assert np.count_nonzero(ws[a : b + 1, :3]) == 0
    saturated = np.abs(np.abs(ws[a : b + 1, 3]) - settings.w_max[3]) < 1e-12
    assert saturated[:100].all() and saturated.sum() > 500
    idx = np.arange(a, a + saturated.sum())
    slope, intercept = np.polyfit(t[idx], np.abs(err[idx, 3]), 1)
    assert slope == pytest.approx(-abs(J_true[3, 3]) * settings.w_max[3], rel=0.02)
    residual = np.abs(np.abs(err[idx, 3]) - (slope * t[idx] + intercept)).max()
    assert residual < math.radians(0.1)  # linear, not exponential
    assert abs(err[b, 3]) <= settings.tol_phi_rad
    # phase 1 leaves u_c, v_c and alpha unservoed: still far from the target when phi has converged
    assert np.abs(err[b, :2]).max() > 20.0
    # phase 2: u_c, v_c converge while phi is held
    a2, b2 = span["uv"]
    assert np.abs(err[a2 + 300 : b2 + 1, 3]).max() < settings.tol_phi_rad  # held (after the probes' disturbance)
    assert np.all(np.abs(err[b2, :2]) <= settings.tol_uv_px)
    assert np.abs(err[b2, 2]) > 10.0  # alpha not yet
    assert np.count_nonzero(ws[a2 : b2 + 1, 0]) == 0  # no d_dot before phase 3
    # phase 3: alpha converges with the others kept; J_i31 identified within a few %
    assert np.all(np.abs(err[-1]) <= settings.tolerances)
    np.testing.assert_allclose(ctrl.J_hat[[0, 0, 1, 1, 2, 3], [1, 2, 1, 2, 0, 3]],
                               J_true[[0, 0, 1, 1, 2, 3], [1, 2, 1, 2, 0, 3]], rtol=0.03)
    assert np.all(ctrl.J_hat[2, 1:] == 0.0)  # J_i32..34 not identified (paper)
    assert np.all(np.abs(ws) <= np.asarray(settings.w_max) + 1e-12)


def test_staged_phi_error_wraps_the_short_way():
    target = PAPER_TARGET.copy()
    target[3] = math.radians(-170.0)
    ctrl = StagedVisualServo(J_init=J_TRUE, identify=False)
    s = S0.copy()
    s[3] = math.radians(170.0)
    command = ctrl.step(s, target, DT)
    assert ctrl.stage == "phi" and command[3] > 0.0  # +20 deg through +-180, not -340 deg


def test_staged_holds_still_while_a_needed_feature_is_invalid():
    ctrl = StagedVisualServo(J_init=J_TRUE, identify=False)
    np.testing.assert_array_equal(ctrl.step(S0, PAPER_TARGET, DT, valid=[True, True, True, False]), np.zeros(4))
    assert ctrl.step(S0, PAPER_TARGET, DT, valid=[False, False, False, True])[3] != 0.0  # phase 1 needs phi only
    t, stages, ss, _ = simulate(StagedVisualServo(), J_TRUE, dropout=lambda time: [True, True, True, (time % 1.0) > 0.2])
    assert stages[-1] == "done"


def test_identification_without_valid_samples_fails_cleanly():
    ctrl = StagedVisualServo()
    for _ in range(400):
        command = ctrl.step(S0, PAPER_TARGET, DT, valid=[False] * 4)
    assert ctrl.stage == "failed" and "J_i44" in ctrl.failure
    np.testing.assert_array_equal(command, np.zeros(4))


def test_direct_controller_converges_all_at_once():
    settings = ServoSettings()
    ctrl = DirectVisualServo(settings)
    t, stages, ss, ws = simulate(ctrl, J_TRUE)
    err = _errors(ss)
    assert [name for name, _ in ctrl.stage_log] == ["identify", "servo", "done"]
    assert ctrl.converged and np.all(np.abs(err[-1]) <= settings.tolerances)
    a, b = _spans(stages)["servo"]
    assert t[a] == pytest.approx(9.0, abs=1.5 * DT)  # 3 probes of 2 s + omega_z 3 s
    ratio = np.abs(err[a + 1 :]) / np.abs(err[a])
    # every feature is being servoed from the first instant: all errors shrink together
    mid = int(np.argmax(np.all(ratio < 0.5, axis=1)))
    assert np.all(ratio[mid] < 0.5) and t[a + 1 + mid] - t[a] < 15.0
    assert np.all(np.abs(ws[a : a + 50]) > 0.0)  # all four DOFs active from the start
    rel = np.abs(ctrl.J_hat - J_TRUE)[np.abs(J_TRUE) >= 100] / np.abs(J_TRUE)[np.abs(J_TRUE) >= 100]
    assert rel.max() < 0.03


def test_direct_controller_fails_cleanly_when_alpha_is_never_seen_and_phi_first_recovers():
    """VesselClamping's start: the LED (alpha) hidden until phi turns the tool. The up-front probes get no alpha
    samples (held values must not count: they would fit J_i3k = 0); phase 1 first makes it visible."""
    hidden = lambda t: np.array([True, True, False, True])  # noqa: E731
    ctrl = DirectVisualServo(ServoSettings())
    simulate(ctrl, J_TRUE, duration=12.0, dropout=hidden)
    assert ctrl.stage == "failed" and all(name in ctrl.failure for name in ("J_i31", "J_i32", "J_i33", "J_i34"))
    settings = ServoSettings()
    ctrl = PhiFirstDirectVisualServo(settings)
    visible_after = lambda t: np.array([True, True, t > 5.0, True])  # noqa: E731
    t, stages, ss, ws = simulate(ctrl, J_TRUE, dropout=visible_after, duration=100.0)
    assert [name for name, _ in ctrl.stage_log] == ["identify_phi", "phi", "identify", "servo", "done"]
    assert ctrl.converged and np.all(np.abs(_errors(ss)[-1]) <= settings.tolerances)


def test_settings_validation():
    with pytest.raises(ValueError, match="gain"):
        ServoSettings(gain=0.0)
    with pytest.raises(ValueError, match="w_max"):
        ServoSettings(w_max=(1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="J_init"):
        StagedVisualServo(identify=False)
