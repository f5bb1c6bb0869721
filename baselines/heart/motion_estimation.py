"""Estimation and prediction of quasi-periodic SE(3) heart motion (Duindam & Sastry, Sec. III).

Model (Eqs. 7-10). Each periodic component is a weighted sum of basis functions of its phase (Eq. 8):
``Q_d(phi) = sum_j a_j B_j(phi)``, ``Q_h(phi) = sum_k b_k B_k(phi)`` (quaternions, 4-vectors a_j, b_k) and
``p_d(phi) = sum_j c_j B_j(phi)``, ``p_h(phi) = sum_k e_k B_k(phi)``. The default basis is 20 equally spaced
triangular windows per component (the paper's Fig. 3); periodic cubic B-splines are offered too (their second
derivative is continuous, the triangular windows' is zero between knots).

Rotation (Eq. 9). We use the paper's simplest metric, ``sum_i w_i |Q_i - Q_d(phi_d,i) * Q_h(phi_h,i)|^2``
(``*`` the Hamilton product; the paper's ``Q_h o Q_d`` with its Eq. 3 convention, see ``surg_envs/geometry/se3.py``),
without the unit-norm constraint, normalising afterwards ("more pragmatically ... normalize the result
afterwards", Sec. III-B). The product is bilinear in (a, b), so it is minimised by alternating least squares:
with b fixed the problem is linear in a and vice versa, each half-step exact. Why this variant: every half-step is
a small linear solve whose normal equations are sums over samples, which is what makes the exact recursive
version below possible; the ``Q^{-1} o Q_d o Q_h`` variant is not linear in either factor alone.
Initialisation ``Q_h = 1``; a fixed number of iterations (default 30).

Translation (Eq. 10): ``p_i = R_d(phi_d,i) p_h(phi_h,i) + p_d(phi_d,i)``, linear in (c, e) once ``R_d`` is known.
``R_d`` between knots is the basis-weighted blend of the fitted rotations at the basis centres,
``R_d(phi) ~ sum_j B_j(phi) R(a_j / |a_j|)`` (for triangular windows: the linear interpolation of the knot
rotations; it differs from the normalised quaternion by second order in the rotation between knots, ~1e-5 rad
here). This keeps Eq. 10 a sum of per-sample terms, again for the recursion.

Gauge (Sec. III-A): ``R_d^0(0) = I`` (the fitted factors are re-expressed as ``(Q_d g^-1, g Q_h)`` with
``g = Q_d(0)/|Q_d(0)|``) and ``p_h^d(0) = 0`` (a stiff penalty on ``sum_k B_k(0) e_k``, 1e4 times the mean
diagonal of the data's normal matrix). A tiny ridge keeps
basis functions whose phases were never visited at zero.

Data weighting: a sliding window (seconds) and/or an exponential forgetting factor ``lambda`` (1/s): sample i
has weight ``exp(-lambda (t - t_i))`` if ``t - t_i < window``.

Recursive version (the paper's future work): :class:`RecursiveMotionEstimator` keeps the weighted sums that the
normal equations of every half-step need (a 4th-order tensor over basis indices and a few smaller ones; the
bases form a partition of unity, so the 2nd- and 3rd-order sums follow from it). A sample updates them in bounded
time (only the 2-4 basis functions that are non-zero at its phases); :meth:`RecursiveMotionEstimator.solve` runs
the same alternating least squares from the sums and gives the batch answer to numerical precision.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from surg_envs.geometry import se3

BASES = ("triangular", "cubic_bspline")


class PeriodicBasis:
    """``n`` equally spaced periodic basis functions on phase [0, 1): centres ``j / n``.

    ``triangular``: ``B_j(phi) = max(0, 1 - n |phi - j/n|)`` (wrapped), support 2/n. ``cubic_bspline``: the
    uniform cubic B-spline centred at ``j/n``, support 4/n. Both sum to one at every phase.
    """

    def __init__(self, n: int = 20, kind: str = "triangular"):
        if kind not in BASES:
            raise ValueError(f"basis must be one of {list(BASES)}, got {kind!r}")
        if not (isinstance(n, (int, np.integer)) and n >= 4):
            raise ValueError(f"n_basis must be an integer >= 4, got {n!r}")
        self.n, self.kind = int(n), kind
        self.support = 1 if kind == "triangular" else 2  # half-width in knot intervals

    def _offsets(self, phi):
        """Knot-relative coordinate ``u = n phi - j`` for the (2 support) basis indices around each phase."""
        x = np.mod(np.asarray(phi, dtype=float), 1.0) * self.n
        base = np.floor(x).astype(int)
        rel = np.arange(-self.support + 1, self.support + 1)  # triangular: 0, 1; bspline: -1, 0, 1, 2
        idx = base[..., None] + rel
        u = x[..., None] - idx
        return np.mod(idx, self.n), u

    def _shape(self, u, order: int):
        if self.kind == "triangular":
            a = np.abs(u)
            if order == 0:
                return np.maximum(0.0, 1.0 - a)
            if order == 1:
                return np.where(a < 1.0, -np.sign(u), 0.0)
            return np.zeros_like(u)
        a = np.abs(u)
        s = np.sign(u)
        inner, outer = a < 1.0, (a >= 1.0) & (a < 2.0)
        if order == 0:
            return np.where(inner, 2.0 / 3.0 - a**2 + 0.5 * a**3, np.where(outer, (2.0 - a) ** 3 / 6.0, 0.0))
        if order == 1:
            return s * np.where(inner, -2.0 * a + 1.5 * a**2, np.where(outer, -0.5 * (2.0 - a) ** 2, 0.0))
        return np.where(inner, -2.0 + 3.0 * a, np.where(outer, 2.0 - a, 0.0))

    def sparse(self, phi, order: int = 0):
        """``(indices, values)``, each of shape ``phi.shape + (2 * support,)``: the non-zero basis functions
        (or their ``order``-th derivative with respect to phase)."""
        idx, u = self._offsets(phi)
        scale = float(self.n) ** order
        return idx, self._shape(u, order) * scale

    def dense(self, phi, order: int = 0) -> np.ndarray:
        """The full ``(len(phi), n)`` matrix of basis values (or derivatives)."""
        phi = np.atleast_1d(np.asarray(phi, dtype=float))
        idx, val = self.sparse(phi, order)
        out = np.zeros((phi.size, self.n))
        np.add.at(out, (np.repeat(np.arange(phi.size), idx.shape[-1]), idx.ravel()), val.ravel())
        return out


@dataclass
class MotionFit:
    """Fitted coefficients: ``a``, ``b`` (n, 4) quaternion, ``c``, ``e`` (n, 3) position (m)."""

    basis_d: PeriodicBasis
    basis_h: PeriodicBasis
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    e: np.ndarray

    @staticmethod
    def _expand(basis, coef, phi, order):
        idx, val = basis.sparse(np.atleast_1d(np.asarray(phi, dtype=float)), order)
        return np.einsum("ns,nsc->nc", val, coef[idx])

    def components(self, phi_d, phi_h):
        """``((q_d, p_d), (q_h, p_h))`` at the given phases (normalised quaternions)."""
        q_d = se3.quat_normalize(self._expand(self.basis_d, self.a, phi_d, 0))
        q_h = se3.quat_normalize(self._expand(self.basis_h, self.b, phi_h, 0))
        return (q_d, self._expand(self.basis_d, self.c, phi_d, 0)), (q_h, self._expand(self.basis_h, self.e, phi_h, 0))

    def pose(self, phi_d, phi_h):
        """``(q, p)`` of ``H_h^0 = H_d^0 H_h^d`` (Eq. 7) at the given phases."""
        (q_d, p_d), (q_h, p_h) = self.components(phi_d, phi_h)
        return se3.compose_pose(q_d, p_d, q_h, p_h)

    @staticmethod
    def _normalised(u, u1, u2):
        """A normalised quaternion and its first two time derivatives from an unnormalised one."""
        n = np.linalg.norm(u, axis=-1, keepdims=True)
        q = u / n
        n1 = np.sum(q * u1, axis=-1, keepdims=True)
        q1 = (u1 - q * n1) / n
        n2 = np.sum(q1 * u1 + q * u2, axis=-1, keepdims=True)
        q2 = (u2 - q1 * n1 - q * n2) / n - q1 * n1 / n
        return q, q1, q2

    def predict(self, phi_d, phi_h, rate_d, rate_h):
        """Pose, twist ``T_h^{0,0}`` and its time derivative, analytically from the basis expansion.

        Args: phases (arrays), phase rates ``d phi / dt`` (1/s; scalars or arrays).
        Returns ``(q, p, twist, twist_dot)``, with twists ``(omega, v)`` in the world frame.
        """
        rd = np.asarray(rate_d, dtype=float)[..., None] if np.ndim(rate_d) else float(rate_d)
        rh = np.asarray(rate_h, dtype=float)[..., None] if np.ndim(rate_h) else float(rate_h)

        def expand3(basis, coefs, phi, rate):
            """Values and first two time derivatives of basis expansions (one basis lookup for all)."""
            idx, u = basis._offsets(np.atleast_1d(np.asarray(phi, dtype=float)))
            out = []
            for order in range(3):
                val = basis._shape(u, order) * (basis.n * rate) ** order
                out.append([np.einsum("ns,nsc->nc", val, c[idx]) for c in coefs])
            return out

        (ud, pd0), (ud1, pd1), (ud2, pd2) = expand3(self.basis_d, (self.a, self.c), phi_d, rd)
        (uh, ph0), (uh1, ph1), (uh2, ph2) = expand3(self.basis_h, (self.b, self.e), phi_h, rh)
        q_d, q_d1, q_d2 = self._normalised(ud, ud1, ud2)
        q_h, q_h1, q_h2 = self._normalised(uh, uh1, uh2)
        p_d, p_d1, p_d2 = pd0, pd1, pd2
        p_h, p_h1, p_h2 = ph0, ph1, ph2
        mul = se3.quat_mul
        q = mul(q_d, q_h)
        q1 = mul(q_d1, q_h) + mul(q_d, q_h1)
        q2 = mul(q_d2, q_h) + 2.0 * mul(q_d1, q_h1) + mul(q_d, q_h2)
        w = se3.quat_angular_velocity(q, q1)
        w1 = se3.quat_angular_acceleration(q, q2)
        # p = p_d + R_d p_h, with R_d' = w_d^ R_d and R_d'' = (w_d'^ + w_d^ w_d^) R_d
        r_d = se3.quat_to_mat(q_d)
        w_d = se3.quat_angular_velocity(q_d, q_d1)
        w_d1 = se3.quat_angular_acceleration(q_d, q_d2)
        rp = np.einsum("nij,nj->ni", r_d, p_h)
        rp1 = np.einsum("nij,nj->ni", r_d, p_h1)
        rp2 = np.einsum("nij,nj->ni", r_d, p_h2)
        p = p_d + rp
        cross = se3.cross
        p1 = p_d1 + cross(w_d, rp) + rp1
        p2 = p_d2 + cross(w_d1, rp) + cross(w_d, cross(w_d, rp)) + 2.0 * cross(w_d, rp1) + rp2
        return q, p, se3.twist_from_motion(p, p1, w), se3.twist_dot_from_motion(p, p1, p2, w, w1)


def _gauge_rotation(a: np.ndarray, b: np.ndarray, basis_d: PeriodicBasis) -> tuple[np.ndarray, np.ndarray]:
    """Re-express ``(a, b)`` so that ``Q_d(0)`` is the identity: ``a_j <- a_j g^-1``, ``b_k <- g b_k``."""
    g = se3.quat_normalize(basis_d.dense([0.0]) @ a)[0]
    scale = np.linalg.norm(basis_d.dense([0.0]) @ a)
    g_inv = se3.quat_conj(g)
    a2 = se3.quat_mul(a, np.broadcast_to(g_inv, a.shape)) / scale
    b2 = se3.quat_mul(np.broadcast_to(g, b.shape), b) * scale
    return a2, b2


def _knot_rotations(a: np.ndarray) -> np.ndarray:
    """Rotation matrices of the normalised coefficients (identity for a basis function with no data)."""
    norm = np.linalg.norm(a, axis=-1, keepdims=True)
    safe = np.where(norm > 1e-12, a / np.where(norm > 1e-12, norm, 1.0), np.array([1.0, 0.0, 0.0, 0.0]))
    return se3.quat_to_mat(safe)


def _gauge_scale(ee: np.ndarray, rel: float) -> float:
    """Weight of the ``p_h(0) = 0`` penalty, relative to the data (so that scaling all weights changes nothing)."""
    return rel * max(float(np.trace(ee)) / ee.shape[0], 1e-300)


def ridge(m: np.ndarray, rel: float = 1e-9) -> np.ndarray:
    """``m`` plus a ridge of ``rel`` times its mean diagonal (keeps rank-deficient normal equations solvable)."""
    return m + rel * max(float(np.trace(m)) / m.shape[0], 1e-300) * np.eye(m.shape[0])


def _translation_system(S, Y, basis_h, knots_r, gauge_weight):
    """Normal equations of Eq. 10 in (c, e) from the sums ``S[j,m,k,l] = sum w B_dj B_dm B_hk B_hl`` and
    ``Y[m,k] = sum w B_dm B_hk p``. Unknown order: c (n_d x 3) then e (n_h x 3), row-major."""
    nd, nh = S.shape[0], S.shape[2]
    D = S.sum(axis=(2, 3))  # sum w B_dj B_dm
    P = S.sum(axis=3)  # sum w B_dj B_dm B_hk
    cc = np.kron(D, np.eye(3))
    ce = np.tensordot(P, knots_r, axes=([1], [0])).transpose(0, 2, 1, 3).reshape(nd * 3, nh * 3)
    rr = np.einsum("mab,nac->mnbc", knots_r, knots_r)  # R_m^T R_n
    ee = np.tensordot(S, rr, axes=([0, 1], [0, 1])).transpose(0, 2, 1, 3).reshape(nh * 3, nh * 3)
    beta = basis_h.dense([0.0])[0]
    ee = ee + _gauge_scale(ee, gauge_weight) * np.kron(np.outer(beta, beta), np.eye(3))
    rhs_c = Y.sum(axis=1).reshape(-1)
    rhs_e = np.einsum("mab,mka->kb", knots_r, Y).reshape(-1)
    m = np.block([[cc, ce], [ce.T, ee]])
    return ridge(m), np.concatenate([rhs_c, rhs_e])


def _als_from_sums(S, U, V, n_iter, b0=None):
    """Alternating least squares of Eq. 9 from the sums ``S`` (as above), ``U[j,k] = sum w B_dj B_hk Mq(Q)``
    and ``V[j,k] = sum w B_dj B_hk Nq(Q)`` with ``right(b)^T Q = Mq(Q) b`` and ``left(a)^T Q = Nq(Q) a``.
    Starts from ``Q_h = 1`` unless ``b0`` is given (warm start)."""
    nd, nh = S.shape[0], S.shape[2]
    b = np.tile([1.0, 0.0, 0.0, 0.0], (nh, 1)) if b0 is None else b0
    a = np.tile([1.0, 0.0, 0.0, 0.0], (nd, 1))
    s2 = S.reshape(nd * nd, nh * nh)
    for _ in range(n_iter):
        g = (s2 @ (b @ b.T).reshape(-1)).reshape(nd, nd)  # sum w B_dj B_dm |Q_h|^2
        rhs = np.einsum("jkab,kb->ja", U, b)
        a = np.linalg.solve(ridge(g), rhs)
        g = ((a @ a.T).reshape(-1) @ s2).reshape(nh, nh)  # sum w B_hk B_hl |Q_d|^2
        rhs = np.einsum("jkab,jb->ka", V, a)
        b = np.linalg.solve(ridge(g), rhs)
    return a, b


# right(b) and left(a) are linear in their argument, right(b) = sum_c b_c right(e_c); hence
# right(b)^T Q = Mq(Q) b with Mq(Q) = _MQ_BASIS @ Q, and left(a)^T Q = Nq(Q) a with Nq(Q) = _NQ_BASIS @ Q
_MQ_BASIS = np.einsum("cij->jci", se3.quat_right(np.eye(4)))
_NQ_BASIS = np.einsum("cij->jci", se3.quat_left(np.eye(4)))


def fit_batch(phi_d, phi_h, quats, positions, weights=None, n_basis: int = 20, basis: str = "triangular",
              n_iter: int = 30, gauge_weight: float = 1e4) -> MotionFit:
    """Fit Eqs. 9-10 to samples directly from their design matrices.

    Args: phases ``phi_d``, ``phi_h`` (n,), measured quaternions (n, 4) and positions (n, 3), weights (n,)
    (default 1). ``n_basis`` functions of kind ``basis`` per component.
    """
    phi_d, phi_h = np.asarray(phi_d, float), np.asarray(phi_h, float)
    quats = se3.quat_hemisphere(np.asarray(quats, float), np.asarray(quats, float)[0])
    positions = np.asarray(positions, float)
    n = phi_d.size
    w = np.ones(n) if weights is None else np.asarray(weights, float)
    bd_basis, bh_basis = PeriodicBasis(n_basis, basis), PeriodicBasis(n_basis, basis)
    Bd, Bh = bd_basis.dense(phi_d), bh_basis.dense(phi_h)
    sw = np.sqrt(w)
    # --- rotation: alternating least squares on Q_i ~ Q_d * Q_h
    a = np.tile([1.0, 0.0, 0.0, 0.0], (n_basis, 1))
    b = np.tile([1.0, 0.0, 0.0, 0.0], (n_basis, 1))
    target = (quats * sw[:, None]).reshape(-1)
    for _ in range(n_iter):
        q_h = Bh @ b
        # Q_d * Q_h = right(Q_h) Q_d = sum_j B_dj right(Q_h) a_j
        design = np.einsum("nj,nab->najb", Bd, se3.quat_right(q_h)).reshape(4 * n, 4 * n_basis) * np.repeat(sw, 4)[:, None]
        m = design.T @ design
        a = np.linalg.solve(ridge(m), design.T @ target).reshape(n_basis, 4)
        q_d = Bd @ a
        design = np.einsum("nk,nab->nakb", Bh, se3.quat_left(q_d)).reshape(4 * n, 4 * n_basis) * np.repeat(sw, 4)[:, None]
        m = design.T @ design
        b = np.linalg.solve(ridge(m), design.T @ target).reshape(n_basis, 4)
    a, b = _gauge_rotation(a, b, bd_basis)
    # --- translation: p_i = R_d(phi_d) p_h(phi_h) + p_d(phi_d), R_d blended from the knot rotations
    knots_r = _knot_rotations(a)
    r_d = np.einsum("nj,jab->nab", Bd, knots_r)
    design_c = np.einsum("nj,ab->najb", Bd, np.eye(3)).reshape(3 * n, 3 * n_basis)
    design_e = np.einsum("nk,nab->nakb", Bh, r_d).reshape(3 * n, 3 * n_basis)
    design = np.hstack([design_c, design_e]) * np.repeat(sw, 3)[:, None]
    m = design.T @ design
    beta = bh_basis.dense([0.0])[0]
    ee = m[3 * n_basis:, 3 * n_basis:]
    m[3 * n_basis:, 3 * n_basis:] += _gauge_scale(ee, gauge_weight) * np.kron(np.outer(beta, beta), np.eye(3))
    x = np.linalg.solve(ridge(m), design.T @ (positions * sw[:, None]).reshape(-1))
    c, e = x[: 3 * n_basis].reshape(n_basis, 3), x[3 * n_basis:].reshape(n_basis, 3)
    return MotionFit(bd_basis, bh_basis, a, b, c, e)


class RecursiveMotionEstimator:
    """Sample-by-sample version of :func:`fit_batch` with a sliding window and/or forgetting factor.

    :meth:`update` adds one sample in bounded time (it touches only the basis functions that are non-zero at the
    sample's phases, plus one sample leaving the window); :meth:`solve` computes the fit from the accumulated sums
    in time independent of the number of samples.

    ``n_basis_d`` (default ``n_basis``): a respiratory basis of its own size (breathing is smoother than the
    heartbeat; fewer respiratory functions separate the components from fewer breaths).

    Weights are ``exp(-lambda (t_now - t_i))``; they are stored relative to a reference time (rescaled when it
    drifts), which leaves the least-squares solution unchanged.
    """

    def __init__(self, n_basis: int = 20, basis: str = "triangular", window_s: float | None = None,
                 forgetting: float = 0.0, n_iter: int = 30, gauge_weight: float = 1e4, n_basis_d: int | None = None):
        self.n_d = n_basis if n_basis_d is None else n_basis_d  # respiratory basis size (default: n_basis)
        self.basis_d, self.basis_h = PeriodicBasis(self.n_d, basis), PeriodicBasis(n_basis, basis)
        self.n = n_basis
        self.window_s = None if window_s is None else float(window_s)
        self.forgetting = float(forgetting)
        self.n_iter, self.gauge_weight = int(n_iter), float(gauge_weight)
        self.reset()

    def reset(self) -> None:
        nd, n = self.n_d, self.n
        self.S = np.zeros((nd, nd, n, n))
        self.U = np.zeros((nd, n, 4, 4))
        self.V = np.zeros((nd, n, 4, 4))
        self.Y = np.zeros((nd, n, 3))
        self.q_ref = None
        self.t_ref = None
        self.count = 0
        self._buffer: deque = deque()

    def _accumulate(self, t, phi_d, phi_h, q, p, sign: float) -> None:
        w = sign * np.exp(self.forgetting * (t - self.t_ref))
        jd, vd = self.basis_d.sparse(phi_d)
        jh, vh = self.basis_h.sparse(phi_h)
        wd = np.outer(vd, vd)
        wh = np.outer(vh, vh)
        self.S[np.ix_(jd, jd, jh, jh)] += w * wd[:, :, None, None] * wh[None, None, :, :]
        dh = np.outer(vd, vh) * w
        self.U[np.ix_(jd, jh)] += dh[:, :, None, None] * (_MQ_BASIS @ q)
        self.V[np.ix_(jd, jh)] += dh[:, :, None, None] * (_NQ_BASIS @ q)
        self.Y[np.ix_(jd, jh)] += dh[:, :, None] * p

    def update(self, t: float, phi_d: float, phi_h: float, q: np.ndarray, p: np.ndarray) -> None:
        """Add the sample measured at time ``t`` (phases in [0, 1), quaternion, position)."""
        q = np.asarray(q, dtype=float)
        p = np.asarray(p, dtype=float)
        if self.q_ref is None:
            self.q_ref, self.t_ref = q.copy(), float(t)
        if q @ self.q_ref < 0:
            q = -q
        if self.forgetting > 0 and self.forgetting * (t - self.t_ref) > 300.0:  # keep the weights in range
            scale = np.exp(-self.forgetting * (t - self.t_ref))
            for arr in (self.S, self.U, self.V, self.Y):
                arr *= scale
            self.t_ref = float(t)
        self._accumulate(t, phi_d, phi_h, q, p, 1.0)
        self.count += 1
        if self.window_s is not None:
            self._buffer.append((t, phi_d, phi_h, q, p))
            while self._buffer and self._buffer[0][0] <= t - self.window_s:
                old = self._buffer.popleft()
                self._accumulate(*old, -1.0)
                self.count -= 1

    def solve(self, warm_start: MotionFit | None = None, n_iter: int | None = None) -> MotionFit:
        """The fit from the accumulated sums. Cold (default) it equals :func:`fit_batch` on the same samples;
        ``warm_start`` (a previous fit) starts the alternating least squares from its cardiac factor, which
        converges in a few iterations (``n_iter``) when the data changed little."""
        b0 = None if warm_start is None else warm_start.b
        a, b = _als_from_sums(self.S, self.U, self.V, self.n_iter if n_iter is None else n_iter, b0)
        a, b = _gauge_rotation(a, b, self.basis_d)
        m, rhs = _translation_system(self.S, self.Y, self.basis_h, _knot_rotations(a), self.gauge_weight)
        x = np.linalg.solve(m, rhs)
        nd = self.n_d
        return MotionFit(self.basis_d, self.basis_h, a, b, x[: 3 * nd].reshape(nd, 3), x[3 * nd:].reshape(-1, 3))
