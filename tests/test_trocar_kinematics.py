"""Reference cases for the pure trocar kinematics (Krupa et al., Eqs. 1-3)."""

import numpy as np
import pytest

from surg_envs.geometry import trocar_kinematics as tk


def test_A_is_selection_of_eq2():
    A = tk.selection_matrix_A()
    assert A.shape == (6, 4)
    W = np.array([0.01, 0.2, -0.3, 0.4])
    r_p = A @ W
    np.testing.assert_array_equal(r_p, [0, 0, 0.01, 0.2, -0.3, 0.4])
    np.testing.assert_array_equal(tk.trocar_twist_from_command(W), r_p)


def test_A_twist_has_zero_lateral_velocity_at_P():
    rng = np.random.default_rng(0)
    for _ in range(20):
        W = rng.normal(size=4)
        r_p = tk.selection_matrix_A() @ W
        assert np.all(r_p[:2] == 0.0)
        d = rng.uniform(0.01, 0.4)
        # carried to the tip, then back to the trocar point: still no lateral velocity there
        np.testing.assert_allclose(tk.lateral_velocity_at_trocar(tk.tip_twist_from_command(W, d), d), 0.0,
                                   atol=1e-15)


def test_M_hand_computed_case():
    # pure rotation omega = (0.1, 0.2, 0) rad/s at P, tip 0.15 m further along z_c:
    # v(O_c) = omega x (0, 0, d) = (omega_y d, -omega_x d, 0) = (0.03, -0.015, 0)
    r_p = np.array([0, 0, 0, 0.1, 0.2, 0.0])
    r_c = tk.transport_matrix_M(0.15) @ r_p
    np.testing.assert_allclose(r_c, [0.03, -0.015, 0, 0.1, 0.2, 0.0])
    np.testing.assert_allclose(tk.tip_twist_from_trocar_twist(r_p, 0.15), r_c)


def test_M_equals_cross_product_transport():
    rng = np.random.default_rng(1)
    for _ in range(20):
        r_p = rng.normal(size=6)
        d = rng.uniform(-0.5, 0.5)
        expected_v = r_p[:3] + np.cross(r_p[3:], np.array([0.0, 0.0, d]))
        r_c = tk.transport_matrix_M(d) @ r_p
        np.testing.assert_allclose(r_c[:3], expected_v)
        np.testing.assert_allclose(r_c[3:], r_p[3:])


@pytest.mark.parametrize("d", [0.0, 0.05, 0.2, 0.39])
def test_round_trips_are_identities(d):
    rng = np.random.default_rng(2)
    r = rng.normal(size=6)
    np.testing.assert_allclose(tk.trocar_twist_from_tip_twist(tk.tip_twist_from_trocar_twist(r, d), d), r)
    np.testing.assert_allclose(tk.transport_matrix_M(d) @ tk.transport_matrix_M(-d), np.eye(6))
    W = rng.normal(size=4)
    np.testing.assert_allclose(tk.command_from_tip_twist(tk.tip_twist_from_command(W, d)), W)


def test_wrong_depth_gives_lateral_velocity_proportional_to_error():
    W = np.array([0.0, 0.02, -0.01, 0.0])
    r_c = tk.tip_twist_from_command(W, 0.3)  # executed assuming d_hat = 0.3
    lat = tk.lateral_velocity_at_trocar(r_c, 0.1)  # true trocar at d = 0.1
    # v(P) = (d_hat - d) * (omega_y, -omega_x)
    np.testing.assert_allclose(lat, [0.2 * -0.01, -0.2 * 0.02])


def test_functions_do_not_modify_inputs_and_check_shapes():
    r = np.arange(6.0)
    r0 = r.copy()
    tk.tip_twist_from_trocar_twist(r, 0.1)
    np.testing.assert_array_equal(r, r0)
    with pytest.raises(ValueError, match="shape"):
        tk.trocar_twist_from_command(np.zeros(3))
    with pytest.raises(ValueError, match="shape"):
        tk.tip_twist_from_trocar_twist(np.zeros(4), 0.1)


def test_allocation_free_form_matches_and_writes_in_place():
    from surg_envs.geometry.trocar_kinematics import tip_twist_from_trocar_twist

    rng = np.random.default_rng(3)
    for _ in range(20):
        r, d = rng.normal(size=6), rng.uniform(0.0, 0.4)
        want = tip_twist_from_trocar_twist(r, d)
        buf = r.copy()
        out = tip_twist_from_trocar_twist(buf, d, out=buf)
        assert out is buf
        np.testing.assert_array_equal(buf, want)
        other = np.zeros(6)
        tip_twist_from_trocar_twist(r, d, out=other)
        np.testing.assert_array_equal(other, want)
