"""Compiled per-step maths of the native BeatingHeart vector env (Numba): the batch's bookkeeping around the rollout
in two passes over the rows instead of ~150 small NumPy calls.

:func:`before_physics` is the action mapping: the clip and its count, the commanded spatial acceleration
(``acceleration`` mode: the scaled action; ``twist`` mode: ``twist_gain (a v_max - T_r)``), Eq. 20's generalised force
(``models/heart.py: spatial_acceleration_force``) and the contact bound's travel of the coming step
(``vector/heart.py: BeatingHeartVectorEnv._travel`` and ``near_contact``).

:func:`after_physics` is everything after the rollout that does not call MuJoCo: the heart pose of Eq. 7 at the
new time (``physiology/heart_motion.py: HeartMotionModel.pose``: the Fourier coordinates of both components, their
quaternions and the group product), the tip's ellipsoid distance (``vector/heart.py: ellipsoid_norm``), the
reference stage (``heart_math.reference_stage``), the measured pose (noise, ``quat_from_rotvec`` then
``quat_mul``), the observation blocks (relative errors of Eq. 11-12: ``heart_math.relative_pose``,
``position_error``, ``rotation_error``; ``models/heart.py: tool_twist``) and Eq. 12 against the true pose
(``heart_math.pose_errors``: ``J_tran``, ``J_rot``, the errors in mm and deg).

The functions mirror those NumPy references operation by operation (the same formulas, sums in the same order, no
fast-math), but the sines, cosines and arc functions are libm's rather than NumPy's, so results can differ from the
NumPy path in the last bit; ``tests/test_vector_envs.py`` holds the two paths and the single env within 1e-9 of
each other. Compiled on first use (a few seconds, once per process, nothing written to disk); where Numba is
missing or fails to compile, :func:`kernels` returns None and the vector env keeps its NumPy path.
"""

from __future__ import annotations

__all__ = ["OBS_SIZE", "kernels"]

#: the observation columns :func:`after_physics` writes (``beating_heart.OBS_BLOCKS``; privileged blocks follow)
OBS_SIZE = 36

_kernels = None
_failed = False


def kernels():
    """``(before_physics, after_physics, motion_poses)`` (compiled on their first call), or None without Numba (the
    NumPy path then runs)."""
    global _kernels, _failed
    if _kernels is None and not _failed:
        try:
            _kernels = _compile()
        except Exception:  # noqa: BLE001 - no Numba, or no compiler for this platform: the NumPy path runs
            _failed = True
    return _kernels


def _compile():  # noqa: C901 - one closure so that nothing compiles at import
    import math

    import numpy as np
    from numba import njit

    jit = njit(cache=False, fastmath=False, nogil=True)

    @jit
    def quat_mul(a, b, out):  # pragma: no cover - compiled; se3.quat_mul (Hamilton product)
        w1, x1, y1, z1 = a[0], a[1], a[2], a[3]
        w2, x2, y2, z2 = b[0], b[1], b[2], b[3]
        out[0] = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
        out[1] = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
        out[2] = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
        out[3] = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2

    @jit
    def quat_to_mat(q, r):  # pragma: no cover - compiled; se3.quat_to_mat (normalised first)
        n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        w, x, y, z = q[0] / n, q[1] / n, q[2] / n, q[3] / n
        r[0, 0] = 1 - 2 * (y * y + z * z)
        r[0, 1] = 2 * (x * y - w * z)
        r[0, 2] = 2 * (x * z + w * y)
        r[1, 0] = 2 * (x * y + w * z)
        r[1, 1] = 1 - 2 * (x * x + z * z)
        r[1, 2] = 2 * (y * z - w * x)
        r[2, 0] = 2 * (x * z - w * y)
        r[2, 1] = 2 * (y * z + w * x)
        r[2, 2] = 1 - 2 * (x * x + y * y)

    @jit
    def quat_from_rotvec(v, q):  # pragma: no cover - compiled; se3.quat_from_rotvec (batched branch)
        theta = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        half = 0.5 * theta
        k = math.sin(half) / theta if theta > 1e-12 else 0.5 - theta ** 2 / 48.0
        q[0] = math.cos(half)
        q[1], q[2], q[3] = k * v[0], k * v[1], k * v[2]

    @jit
    def rotvec_from_quat(q, out):  # pragma: no cover - compiled; se3.rotvec_from_quat (batched branch)
        n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        w, x, y, z = q[0] / n, q[1] / n, q[2] / n, q[3] / n
        if w < 0:
            w, x, y, z = -w, -x, -y, -z
        s = math.sqrt(x * x + y * y + z * z)
        k = 2.0 * math.atan2(s, w) / s if s > 1e-12 else 2.0
        out[0], out[1], out[2] = k * x, k * y, k * z

    @jit
    def fourier(phi, scale, rot_cos, rot_sin, pos_cos, pos_sin, r, p):  # pragma: no cover - compiled
        """PeriodicComponent.coords: x = sum_k a_k (cos(2 pi k phi) - 1) + b_k sin(2 pi k phi), times scale."""
        tp = 2.0 * np.pi * phi
        for j in range(3):
            rc = 0.0
            rs = 0.0
            pc = 0.0
            ps = 0.0
            for k in range(rot_cos.shape[0]):
                ang = tp * (k + 1)
                c = math.cos(ang) - 1.0
                s = math.sin(ang)
                rc += c * rot_cos[k, j]
                rs += s * rot_sin[k, j]
                pc += c * pos_cos[k, j]
                ps += s * pos_sin[k, j]
            r[j] = (rc + rs) * scale
            p[j] = (pc + ps) * scale

    @jit
    def heart_pose(phi_d, phi_h, amp, resp, card, rest, resp_scale, card_scale, q, p):  # pragma: no cover
        """Eq. 7: H_h^0 = H_d^0(phi_d) H_h^d(phi_h), q = q_d q_h, p = p_d + rest + R_d p_h (HeartMotionModel.pose)."""
        r_d = np.empty(3)
        p_d = np.empty(3)
        r_h = np.empty(3)
        p_h = np.empty(3)
        fourier(phi_d, resp_scale, resp[0], resp[1], resp[2], resp[3], r_d, p_d)
        fourier(phi_h, card_scale * amp, card[0], card[1], card[2], card[3], r_h, p_h)
        q_d = np.empty(4)
        q_c = np.empty(4)
        quat_from_rotvec(r_d, q_d)
        quat_from_rotvec(r_h, q_c)
        quat_mul(q_d, q_c, q)
        rd = np.empty((3, 3))
        quat_to_mat(q_d, rd)
        for i in range(3):
            p[i] = (p_d[i] + rest[i]) + ((rd[i, 0] * p_h[0] + rd[i, 2] * p_h[2]) + rd[i, 1] * p_h[1])

    @jit
    def motion_poses(phi_d, phi_h, amp, resp, card, rest, resp_scale, card_scale):  # pragma: no cover
        """Eq. 7 over a batch: (quat (n, 4), pos (n, 3))."""
        n = phi_d.shape[0]
        q = np.empty((n, 4))
        p = np.empty((n, 3))
        for j in range(n):
            heart_pose(phi_d[j], phi_h[j], amp[j], resp, card, rest, resp_scale, card_scale, q[j], p[j])
        return q, p

    @jit
    def tool_twist(r, pos, omega_b, p_dot, out):  # pragma: no cover - compiled; models/heart.py: tool_twist
        for i in range(3):
            out[i] = (r[i, 0] * omega_b[0] + r[i, 2] * omega_b[2]) + r[i, 1] * omega_b[1]
        out[3] = p_dot[0] - (out[1] * pos[2] - out[2] * pos[1])
        out[4] = p_dot[1] - (out[2] * pos[0] - out[0] * pos[2])
        out[5] = p_dot[2] - (out[0] * pos[1] - out[1] * pos[0])

    @jit
    def before_physics(a, qpos, qvel, pos0, quat0, vel0, omega0, twist_mode, scale, twist_gain, mass, inertia,
                       arm, dt, scaled, tip_radius, margin, pad, min_size, cull, force, near):  # pragma: no cover
        """The action mapping and the contact bound of the coming step (module docstring); returns the rows whose
        action was clipped. ``force``, ``near``: outputs."""
        n = a.shape[0]
        clipped = np.zeros(n, dtype=np.bool_)
        r = np.empty((3, 3))
        acc = np.empty(6)
        tw = np.empty(6)
        w = np.empty(3)
        for j in range(n):
            pos = qpos[j, pos0:pos0 + 3]
            omega_b = qvel[j, omega0:omega0 + 3]
            p_dot = qvel[j, vel0:vel0 + 3]
            quat_to_mat(qpos[j, quat0:quat0 + 4], r)
            for i in range(6):
                x = a[j, i]
                c = min(max(x, -1.0), 1.0)
                if c != x:
                    clipped[j] = True
                acc[i] = c * scale[i]
            if twist_mode:
                tool_twist(r, pos, omega_b, p_dot, tw)
                for i in range(6):
                    acc[i] = twist_gain * (acc[i] - tw[i])
            # Eq. 20: p_ddot = a + alpha x p + w x p_dot, tau = I R^T alpha + w_b x I w_b
            for i in range(3):
                w[i] = (r[i, 0] * omega_b[0] + r[i, 2] * omega_b[2]) + r[i, 1] * omega_b[1]
            al0, al1, al2 = acc[0], acc[1], acc[2]
            force[j, 0] = mass * ((acc[3] + (al1 * pos[2] - al2 * pos[1])) + (w[1] * p_dot[2] - w[2] * p_dot[1]))
            force[j, 1] = mass * ((acc[4] + (al2 * pos[0] - al0 * pos[2])) + (w[2] * p_dot[0] - w[0] * p_dot[2]))
            force[j, 2] = mass * ((acc[5] + (al0 * pos[1] - al1 * pos[0])) + (w[0] * p_dot[1] - w[1] * p_dot[0]))
            i0, i1, i2 = inertia[0] * omega_b[0], inertia[1] * omega_b[1], inertia[2] * omega_b[2]
            for i in range(3):
                rt_alpha = r[0, i] * al0 + r[1, i] * al1 + r[2, i] * al2
                force[j, 3 + i] = inertia[i] * rt_alpha
            force[j, 3] += omega_b[1] * i2 - omega_b[2] * i1
            force[j, 4] += omega_b[2] * i0 - omega_b[0] * i2
            force[j, 5] += omega_b[0] * i1 - omega_b[1] * i0
            if not cull:
                near[j] = True
                continue
            # the travel bound (BeatingHeartVectorEnv._travel): 2 ((v + w arm) dt + acc dt^2 / 2) + 1 mm
            sw = math.sqrt(omega_b[0] ** 2 + omega_b[1] ** 2 + omega_b[2] ** 2)
            sv = math.sqrt(p_dot[0] ** 2 + p_dot[1] ** 2 + p_dot[2] ** 2)
            sf = math.sqrt(force[j, 0] ** 2 + force[j, 1] ** 2 + force[j, 2] ** 2)
            sa = math.sqrt((force[j, 3] / inertia[0]) ** 2 + (force[j, 4] / inertia[1]) ** 2
                           + (force[j, 5] / inertia[2]) ** 2)
            lin = sf / mass + sa * arm + sw * sw * arm
            travel = 2.0 * ((sv + sw * arm) * dt + 0.5 * lin * dt * dt) + 1e-3
            near[j] = scaled[j] <= 1.0 + (tip_radius + (margin + travel) + pad) / min_size
        return clipped

    @jit
    def after_physics(t, qpos, qvel, pos0, quat0, vel0, omega0, phi_d, phi_h, amp, obs_h, ecg, resp, card, rest,
                      resp_scale, card_scale, lat_q, lat_p, z, noise_pos, noise_rot, cull, tip_pos, ell_pos, ell_rot,
                      ell_size, fig4, deltas, e_mats, e_quats, k_p, k_rot, q_h, p_h, scaled, obs, err,
                      stage):  # pragma: no cover - compiled
        """Everything after the rollout but MuJoCo's collision call (module docstring). Outputs: ``q_h``, ``p_h``
        (true heart pose), ``scaled`` (tip's ellipsoid norm), ``obs`` (float64, the non-privileged blocks),
        ``err`` (J_tran, J_rot, position error mm, orientation error deg, delta), ``stage`` (turned, reduced).
        ``lat_q``/``lat_p``: the delayed measured pose (zero rows: no latency); ``z``: the noise (zero columns:
        none)."""
        n = t.shape[0]
        latency = lat_q.shape[0] > 0
        k = z.shape[1]
        r_t = np.empty((3, 3))
        r_h = np.empty((3, 3))
        r_m = np.empty((3, 3))
        r_rel = np.empty((3, 3))
        q_m = np.empty(4)
        p_m = np.empty(3)
        dq = np.empty(4)
        rv = np.empty(3)
        v = np.empty(3)
        tmp = np.empty(4)
        pe = np.empty(3)
        rel = np.empty(4)
        for j in range(n):
            pos = qpos[j, pos0:pos0 + 3]
            quat = qpos[j, quat0:quat0 + 4]
            heart_pose(phi_d[j], phi_h[j], amp[j], resp, card, rest, resp_scale, card_scale, q_h[j], p_h[j])
            quat_to_mat(quat, r_t)
            quat_to_mat(q_h[j], r_h)
            if cull:  # ellipsoid_norm of the tip centre against the myocardium
                acc = 0.0
                for i in range(3):
                    tip_i = pos[i] + ((r_t[i, 0] * tip_pos[0] + r_t[i, 2] * tip_pos[2]) + r_t[i, 1] * tip_pos[1])
                    ell_i = p_h[j, i] + ((r_h[i, 0] * ell_pos[0] + r_h[i, 2] * ell_pos[2]) + r_h[i, 1] * ell_pos[1])
                    v[i] = tip_i - ell_i
                for i in range(3):  # (R_h E)^T (tip - ell) / size
                    col = 0.0
                    for m in range(3):
                        e_mi = (r_h[m, 0] * ell_rot[0, i] + r_h[m, 2] * ell_rot[2, i]) + r_h[m, 1] * ell_rot[1, i]
                        col += e_mi * v[m]
                    x = col / ell_size[i]
                    acc += x * x
                scaled[j] = math.sqrt(acc)
            else:
                scaled[j] = -np.inf
            turned = fig4 and t[j] >= 7.0 - 1e-9
            reduced = fig4 and t[j] >= 14.0 - 1e-9
            stage[j, 0], stage[j, 1] = turned, reduced
            delta = deltas[1] if reduced else deltas[0]
            e = e_mats[1] if turned else e_mats[0]
            e_q = e_quats[1] if turned else e_quats[0]
            # the measured pose: latency, then position and rotation noise
            if latency:
                q_m[:] = lat_q[j]
                p_m[:] = lat_p[j]
            else:
                q_m[:] = q_h[j]
                p_m[:] = p_h[j]
            if noise_pos > 0:
                for i in range(3):
                    p_m[i] = p_m[i] + noise_pos * z[j, i]
            if noise_rot > 0:
                for i in range(3):
                    rv[i] = noise_rot * z[j, k - 3 + i]
                quat_from_rotvec(rv, dq)
                quat_mul(dq, q_m, tmp)
                q_m[:] = tmp
            quat_to_mat(q_m, r_m)
            o = obs[j]
            o[0:3] = p_m
            s = -1.0 if q_m[0] < 0 else 1.0
            for i in range(4):
                o[3 + i] = s * q_m[i]
            o[7:10] = pos
            s = -1.0 if quat[0] < 0 else 1.0
            for i in range(4):
                o[10 + i] = s * quat[i]
            tool_twist(r_t, pos, qvel[j, omega0:omega0 + 3], qvel[j, vel0:vel0 + 3], o[14:20])
            o[20] = delta
            o[21:25] = e_q
            o[25] = math.sin(2 * math.pi * phi_d[j])
            o[26] = math.cos(2 * math.pi * phi_d[j])
            o[27] = math.sin(2 * math.pi * obs_h[j])
            o[28] = math.cos(2 * math.pi * obs_h[j])
            o[29] = ecg[j]
            # relative errors of Eq. 12 from the measured pose (relative_pose, position_error, rotation_error)
            for i in range(3):
                for c in range(3):
                    r_rel[i, c] = r_m[0, i] * r_t[0, c] + r_m[1, i] * r_t[1, c] + r_m[2, i] * r_t[2, c]
            for i in range(3):
                p_rel = (r_m[0, i] * (pos[0] - p_m[0]) + r_m[1, i] * (pos[1] - p_m[1])) + r_m[2, i] * (pos[2] - p_m[2])
                o[30 + i] = p_rel - delta * r_rel[i, 2]
            tmp[0], tmp[1], tmp[2], tmp[3] = q_m[0], -q_m[1], -q_m[2], -q_m[3]
            quat_mul(tmp, quat, rel)
            tmp[0], tmp[1], tmp[2], tmp[3] = e_q[0], -e_q[1], -e_q[2], -e_q[3]
            quat_mul(tmp, rel, dq)
            rotvec_from_quat(dq, o[33:36])
            # Eq. 12 against the true pose (pose_errors)
            for i in range(3):
                for c in range(3):
                    r_rel[i, c] = r_h[0, i] * r_t[0, c] + r_h[1, i] * r_t[1, c] + r_h[2, i] * r_t[2, c]
            for i in range(3):
                p_rel = ((r_h[0, i] * (pos[0] - p_h[j, 0]) + r_h[1, i] * (pos[1] - p_h[j, 1]))
                         + r_h[2, i] * (pos[2] - p_h[j, 2]))
                pe[i] = p_rel - delta * r_rel[i, 2]
            err[j, 0] = 0.5 * k_p * ((pe[0] * pe[0] + pe[2] * pe[2]) + pe[1] * pe[1])
            j_rot = 0.0
            tr = 0.0
            for i in range(3):
                col = e[0, i] * r_rel[0, i] + e[1, i] * r_rel[1, i] + e[2, i] * r_rel[2, i]
                j_rot += k_rot[i] * (1.0 - col)
                tr += col
            err[j, 1] = j_rot
            err[j, 2] = math.sqrt(pe[0] * pe[0] + pe[1] * pe[1] + pe[2] * pe[2]) * 1e3
            cos_angle = min(max((tr - 1.0) / 2.0, -1.0), 1.0)
            err[j, 3] = math.degrees(math.acos(cos_angle))
            err[j, 4] = delta

    return before_physics, after_physics, motion_poses
