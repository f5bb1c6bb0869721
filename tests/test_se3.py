"""SE(3) helpers (surg_envs/geometry/se3.py): conventions of Duindam & Sastry, Sec. II."""

import numpy as np
import pytest

from surg_envs.geometry import se3


@pytest.fixture
def rng():
    return np.random.default_rng(0)


def test_hamilton_product_is_matrix_product_and_grassman_is_swapped(rng):
    for _ in range(50):
        q, p = se3.quat_normalize(rng.normal(size=4)), se3.quat_normalize(rng.normal(size=4))
        np.testing.assert_allclose(se3.quat_to_mat(se3.quat_mul(q, p)), se3.quat_to_mat(q) @ se3.quat_to_mat(p),
                                   atol=1e-12)
        # the paper's Eq. 3: (q0, q) o (p0, p) = (q0 p0 - q.p, q0 p + p0 q + p x q)
        grassman = np.concatenate([[q[0] * p[0] - q[1:] @ p[1:]], q[0] * p[1:] + p[0] * q[1:] + np.cross(p[1:], q[1:])])
        np.testing.assert_allclose(grassman, se3.quat_mul(p, q), atol=1e-12)
        # batched and single paths agree
        np.testing.assert_allclose(se3.quat_mul(q[None], p[None])[0], se3.quat_mul(q, p), atol=1e-15)


def test_conversions_round_trip(rng):
    for _ in range(100):
        q = se3.quat_canonical(se3.quat_normalize(rng.normal(size=4)))
        np.testing.assert_allclose(se3.mat_to_quat(se3.quat_to_mat(q)), q, atol=1e-12)
        r = rng.normal(size=3)
        r *= min(1.0, 3.0 / np.linalg.norm(r))  # angle below pi
        np.testing.assert_allclose(se3.rotvec_from_quat(se3.quat_from_rotvec(r)), r, atol=1e-12)
        np.testing.assert_allclose(se3.log_so3(se3.exp_so3(r)), r, atol=1e-10)
    assert se3.rotation_angle(se3.quat_from_rotvec([0, 0, 1e-9]), np.array([1.0, 0, 0, 0])) == pytest.approx(1e-9)


def test_adjoint_composes_and_maps_twists(rng):
    def random_pose():
        return se3.pose(se3.exp_so3(rng.normal(size=3)), rng.normal(size=3))

    h1, h2 = random_pose(), random_pose()
    np.testing.assert_allclose(se3.adjoint(h1 @ h2), se3.adjoint(h1) @ se3.adjoint(h2), atol=1e-12)
    np.testing.assert_allclose(se3.pose_inv(h1) @ h1, np.eye(4), atol=1e-12)
    # Eq. 5 with c = a: T^ = H_dot H^-1; the twist (omega, p_dot - omega x p) reproduces it
    w, p, p_dot = rng.normal(size=3), h1[:3, 3], rng.normal(size=3)
    h_dot = np.zeros((4, 4))
    h_dot[:3, :3] = se3.hat(w) @ h1[:3, :3]
    h_dot[:3, 3] = p_dot
    t_hat = h_dot @ se3.pose_inv(h1)
    tw = se3.twist_from_motion(p, p_dot, w)
    np.testing.assert_allclose(t_hat[:3, :3], se3.hat(tw[:3]), atol=1e-12)
    np.testing.assert_allclose(t_hat[:3, 3], tw[3:], atol=1e-12)


def test_cross_matches_numpy(rng):
    a, b = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    np.testing.assert_allclose(se3.cross(a, b), np.cross(a, b), atol=1e-15)
    np.testing.assert_allclose(se3.cross(a[0], b[0]), np.cross(a[0], b[0]), atol=1e-15)


def test_mat_rotation_angle_matches_the_quaternion_angle(rng):
    r = rng.normal(size=(50, 3))
    r *= (rng.uniform(1e-3, np.pi - 1e-3, 50) / np.linalg.norm(r, axis=1))[:, None]
    ra, rb = se3.exp_so3(rng.normal(size=(50, 3))), se3.exp_so3(r)
    np.testing.assert_allclose(se3.mat_rotation_angle(ra, ra @ rb), np.linalg.norm(r, axis=1), atol=1e-6)
    assert se3.mat_rotation_angle(np.eye(3), np.eye(3)) == 0.0
