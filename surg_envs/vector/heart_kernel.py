"""Compiled per-step maths of the native BeatingHeart vector env (Numba): the batch's bookkeeping around the rollout
in three passes over the rows instead of ~150 small NumPy calls.

:func:`before_physics` is the action mapping: the clip and its count, the commanded spatial acceleration
(``acceleration`` mode: the scaled action; ``twist`` mode: ``twist_gain (a v_max - T_r)``), Eq. 20's generalised force
(``models/heart.py: spatial_acceleration_force``) and the contact bound's travel of the coming step
(``vector/heart.py: BeatingHeartVectorEnv._travel`` and ``near_contact``).

:func:`after_physics` is everything after the rollout that does not call MuJoCo or draw: the state's validity (finite,
speeds under ``MAX_SPEED``), the breath and beat cycle look-ups and the monitor's phase from the detected R peaks
(``physiology/batch_signals.py: BatchHeartSignals._cycle``, ``_monitor``, ``ecg.monitor_phases``: the same hints,
the same exact fallback count), the ECG sample (``ecg_at``), the heart pose of Eq. 7 at the new time
(``physiology/heart_motion.py: HeartMotionModel.pose``: the Fourier coordinates of both components, their
quaternions and the group product), the tip's ellipsoid distance and the contact bound (``vector/heart.py:
ellipsoid_norm``, ``near_contact``), the reference stage (``heart_math.reference_stage``), the measured pose
(noise: ``quat_from_rotvec`` then ``quat_mul``), the observation blocks (relative errors of Eq. 11-12:
``heart_math.relative_pose``, ``position_error``, ``rotation_error``; ``models/heart.py: tool_twist``) and Eq. 12
against the true pose (``heart_math.pose_errors``: ``J_tran``, ``J_rot``, the errors in mm and deg).

:func:`outcome` is the step's ends and reward once MuJoCo has counted the contacts: collision, runaway, the reward
terms of ``heart_math.reward_terms`` (both forms) and their weighted sum, the validity order of the single env.

The functions mirror those NumPy references operation by operation (the same formulas, sums in the same order, no
fast-math), but the sines, cosines, logarithms and arc functions are libm's rather than NumPy's, so results can
differ from the NumPy path in the last bit; ``tests/test_vector_envs.py`` holds the two paths within 1e-9 of each
other and ``tests/test_vector_heart.py`` the compiled one within 1e-9 of the single env. Compiled on first use (a
few seconds, once per process, nothing written to disk); where Numba is missing or fails to compile,
:func:`kernels` returns None and the vector env keeps its NumPy path (``compiled=False`` asks for it).
"""

from __future__ import annotations

from surg_envs.physiology.ecg import MONITOR_PHASE_TOP as MONITOR_TOP
from surg_envs.physiology.lazy_compile import LazyKernel
from surg_envs.physiology.timing import CYCLE_PHASE_TOP as CYCLE_TOP

__all__ = ["OBS_SIZE", "kernels"]

#: the observation columns :func:`after_physics` writes (``beating_heart.OBS_BLOCKS``; privileged blocks follow)
OBS_SIZE = 36


def kernels():
    """``(before_physics, after_physics, motion_poses, outcome)`` (compiled on their first call), or None without
    Numba (the NumPy path then runs)."""
    return _kernels.get()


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
    def fourier(phi, scale, coef, r, p):  # pragma: no cover - compiled
        """PeriodicComponent.coords: x = sum_k a_k (cos(2 pi k phi) - 1) + b_k sin(2 pi k phi), times scale
        (``coef``: rot_cos, rot_sin, pos_cos, pos_sin stacked; sums over k in order, as NumPy's einsum)."""
        tp = 2.0 * np.pi * phi
        for j in range(3):
            r[j] = 0.0
            p[j] = 0.0
        for j in range(3, 6):
            r[j] = 0.0
            p[j] = 0.0
        for k in range(coef.shape[1]):
            ang = tp * (k + 1)
            c = math.cos(ang) - 1.0
            s = math.sin(ang)
            for j in range(3):
                r[j] += c * coef[0, k, j]
                r[3 + j] += s * coef[1, k, j]
                p[j] += c * coef[2, k, j]
                p[3 + j] += s * coef[3, k, j]
        for j in range(3):
            r[j] = (r[j] + r[3 + j]) * scale
            p[j] = (p[j] + p[3 + j]) * scale

    @jit
    def heart_pose(phi_d, phi_h, amp, resp, card, rest, resp_scale, card_scale, q, p, w):  # pragma: no cover
        """Eq. 7: H_h^0 = H_d^0(phi_d) H_h^d(phi_h), q = q_d q_h, p = p_d + rest + R_d p_h (HeartMotionModel.pose);
        ``w``: scratch of 40."""
        r_d, p_d, r_h, p_h = w[0:6], w[6:12], w[12:18], w[18:24]
        q_d, q_c = w[24:28], w[28:32]
        fourier(phi_d, resp_scale, resp, r_d, p_d)
        fourier(phi_h, card_scale * amp, card, r_h, p_h)
        quat_from_rotvec(r_d, q_d)
        quat_from_rotvec(r_h, q_c)
        quat_mul(q_d, q_c, q)
        n = math.sqrt(q_d[0] * q_d[0] + q_d[1] * q_d[1] + q_d[2] * q_d[2] + q_d[3] * q_d[3])
        qw, x, y, z = q_d[0] / n, q_d[1] / n, q_d[2] / n, q_d[3] / n  # quat_to_mat's rows
        h0, h1, h2 = p_h[0], p_h[1], p_h[2]
        p[0] = (p_d[0] + rest[0]) + (((1 - 2 * (y * y + z * z)) * h0 + (2 * (x * z + qw * y)) * h2)
                                     + (2 * (x * y - qw * z)) * h1)
        p[1] = (p_d[1] + rest[1]) + (((2 * (x * y + qw * z)) * h0 + (2 * (y * z - qw * x)) * h2)
                                     + (1 - 2 * (x * x + z * z)) * h1)
        p[2] = (p_d[2] + rest[2]) + (((2 * (x * z - qw * y)) * h0 + (1 - 2 * (x * x + y * y)) * h2)
                                     + (2 * (y * z + qw * x)) * h1)

    @jit
    def cycle(a, size, hint, i, t, keep):  # pragma: no cover - compiled
        """BatchHeartSignals._cycle of row ``i``: (index, phase) of the cycle holding ``t`` (the hint first, else
        padded_cycle_index: the count of starts <= t minus one, clipped to [0, size - 2]); ramp_phase."""
        k = hint[i]
        t0, t1 = a[i, k], a[i, k + 1]
        if not (t0 <= t and t < t1):
            c = 0
            for m in range(a.shape[1]):
                if a[i, m] <= t:
                    c += 1
            k = min(max(c - 1, 0), size[i] - 2)
            t0, t1 = a[i, k], a[i, k + 1]
            if keep:
                hint[i] = k
        return k, min(max((t - t0) / (t1 - t0), 0.0), CYCLE_TOP)

    @jit
    def monitor(peaks, det, hint, i, t, period):  # pragma: no cover - compiled
        """BatchHeartSignals._monitor / ecg.monitor_phases of row ``i``: the ramp since the latest detected R peak
        over the last RR interval (the nominal period before two), 0 before the first detection."""
        k = hint[i]
        seen = True if k < 0 else det[i, k] <= t
        if not (seen and det[i, k + 1] > t):
            c = 0
            for m in range(det.shape[1]):
                if det[i, m] <= t:
                    c += 1
            k = c - 1
            hint[i] = k
        if k < 0:
            return 0.0
        rr = peaks[i, k] - peaks[i, k - 1] if k >= 1 else period
        return min(max((t - peaks[i, k]) / rr, 0.0), MONITOR_TOP)

    @jit
    def ecg_sample(ecg_t, ecg, i, t):  # pragma: no cover - compiled
        """BatchHeartSignals.ecg_at of row ``i``: the latest sample at ``t`` (searchsorted right, minus one)."""
        lo, hi = 0, ecg_t.shape[0]
        while lo < hi:
            mid = (lo + hi) // 2
            if ecg_t[mid] <= t:
                lo = mid + 1
            else:
                hi = mid
        j = min(lo - 1, ecg_t.shape[0] - 1)
        if j < 0:
            j += ecg_t.shape[0]
        return ecg[i, j]

    @jit
    def motion_poses(phi_d, phi_h, amp, resp, card, rest, resp_scale, card_scale):  # pragma: no cover
        """Eq. 7 over a batch: (quat (n, 4), pos (n, 3))."""
        n = phi_d.shape[0]
        q = np.empty((n, 4))
        p = np.empty((n, 3))
        w = np.empty(40)
        for j in range(n):
            heart_pose(phi_d[j], phi_h[j], amp[j], resp, card, rest, resp_scale, card_scale, q[j], p[j], w)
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
    def after_physics(idx, st, qpos, qvel, pos0, quat0, vel0, omega0, max_speed, br_a, br_size, br_k, bt_a,
                      bt_size, bt_k, amp_a, pk_a, det_a, det_k, period, ecg_t, ecg, resp, card, rest, resp_scale,
                      card_scale, lat_q, lat_p, z, noise_pos, noise_rot, cull, tip_pos, ell_pos, ell_rot, ell_size,
                      tip_radius, margin, pad, min_size, fig4, deltas, e_mats, e_quats, k_p, k_rot, q_h, p_h,
                      scaled, obs, err, flags, phases):  # pragma: no cover - compiled
        """Everything after the rollout but MuJoCo's collision call (module docstring), for the rows ``idx`` of the
        signal arrays (``st``, ``qpos``, ``qvel``: their states). The schedule, monitor and ECG look-ups update
        their hints (``br_k``, ``bt_k``, ``det_k``) as ``BatchHeartSignals`` does (the caller has extended the lazy
        ECGs). Outputs: ``q_h``, ``p_h`` (true heart pose), ``scaled`` (the tip's ellipsoid norm), ``obs``
        (float64, the non-privileged blocks), ``err`` (J_tran, J_rot, position error mm, orientation error deg,
        delta), ``flags`` (turned, reduced, near the heart now: ``near_contact``, an invalid state: not finite or
        a speed over ``max_speed``), ``phases`` (true phi_d, true phi_h, observed phi_h). ``lat_q``/``lat_p``:
        the delayed measured pose (zero rows: no latency); ``z``: the noise (zero columns: none)."""
        n = idx.shape[0]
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
        w = np.empty(40)
        near_bound = 1.0 + (tip_radius + (margin + 0.0) + pad) / min_size
        for j in range(n):
            row = idx[j]
            tj = st[j, 0]
            # the state's validity: finite, speeds below max_speed
            bad = False
            for c in range(st.shape[1]):
                if not math.isfinite(st[j, c]):
                    bad = True
            if not bad:
                for c in range(qvel.shape[1]):
                    if abs(qvel[j, c]) > max_speed:
                        bad = True
            flags[j, 3] = bad
            # the phases, the beat amplitude, the monitor's phase and the ECG sample at the new time
            _, phi_d = cycle(br_a, br_size, br_k, row, tj, True)
            kb, phi_h = cycle(bt_a, bt_size, bt_k, row, tj, True)
            obs_h = monitor(pk_a, det_a, det_k, row, tj, period)
            phases[j, 0], phases[j, 1], phases[j, 2] = phi_d, phi_h, obs_h
            pos = qpos[j, pos0:pos0 + 3]
            quat = qpos[j, quat0:quat0 + 4]
            heart_pose(phi_d, phi_h, amp_a[row, kb], resp, card, rest, resp_scale, card_scale, q_h[j], p_h[j], w)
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
            flags[j, 2] = scaled[j] <= near_bound
            turned = fig4 and tj >= 7.0 - 1e-9
            reduced = fig4 and tj >= 14.0 - 1e-9
            flags[j, 0], flags[j, 1] = turned, reduced
            delta = deltas[1] if reduced else deltas[0]
            e = e_mats[1] if turned else e_mats[0]
            e_q = e_quats[1] if turned else e_quats[0]
            # the measured pose: latency, then position and rotation noise
            # (element loops, not slice assignments: those cost Numba seconds of compile time each)
            for i in range(4):
                q_m[i] = lat_q[j, i] if latency else q_h[j, i]
            for i in range(3):
                p_m[i] = lat_p[j, i] if latency else p_h[j, i]
            if noise_pos > 0:
                for i in range(3):
                    p_m[i] = p_m[i] + noise_pos * z[j, i]
            if noise_rot > 0:
                for i in range(3):
                    rv[i] = noise_rot * z[j, k - 3 + i]
                quat_from_rotvec(rv, dq)
                quat_mul(dq, q_m, tmp)
                for i in range(4):
                    q_m[i] = tmp[i]
            quat_to_mat(q_m, r_m)
            o = obs[j]
            for i in range(3):
                o[i] = p_m[i]
                o[7 + i] = pos[i]
            s = -1.0 if q_m[0] < 0 else 1.0
            for i in range(4):
                o[3 + i] = s * q_m[i]
            s = -1.0 if quat[0] < 0 else 1.0
            for i in range(4):
                o[10 + i] = s * quat[i]
            tool_twist(r_t, pos, qvel[j, omega0:omega0 + 3], qvel[j, vel0:vel0 + 3], o[14:20])
            o[20] = delta
            for i in range(4):
                o[21 + i] = e_q[i]
            o[25] = math.sin(2 * math.pi * phi_d)
            o[26] = math.cos(2 * math.pi * phi_d)
            o[27] = math.sin(2 * math.pi * obs_h)
            o[28] = math.cos(2 * math.pi * obs_h)
            o[29] = ecg_sample(ecg_t, ecg, row, tj)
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

    @jit
    def remaining_steps(horizon_s, t, control_dt):  # pragma: no cover - compiled; reward_terms.remaining_steps
        """max(0, round((horizon_s - t) / control_dt)), rounding half to even as np.round."""
        x = (horizon_s - t) / control_dt
        f = math.floor(x)
        d = x - f  # exact
        if d > 0.5 or (d == 0.5 and f % 2.0 != 0.0):
            f += 1.0
        return max(0.0, f)

    @jit
    def outcome(ncon, stable, invalid, j_tran, j_rot, err_mm, t, steps, horizon_steps, runaway_distance, horizon_s,
                control_dt, log_form, j_runaway, weights, obs, reward, terms, flags):  # pragma: no cover - compiled
        """The step's ends and reward (``BeatingHeartVectorEnv._outcome_numpy``): collision (``ncon > 0``), runaway
        (the position error beyond ``runaway_distance``), the terms of ``heart_math.reward_terms`` (``log_form``:
        ``log1p`` of each J and ``remaining * log1p(J_runaway)``, else the J and ``remaining * J_runaway``;
        ``remaining`` the control steps left on a terminating step) and their weighted sum in the weights' order
        (position, orientation, termination); ``bad``: a MuJoCo instability, an invalid state unless the env
        terminated itself, a non-finite observation or reward; the horizon. Outputs: ``reward``, ``terms``
        ``(n, 3)``, ``flags`` (collision, runaway, terminated, bad, horizon)."""
        j_term = math.log1p(j_runaway) if log_form else j_runaway
        for j in range(ncon.shape[0]):
            collision = ncon[j] > 0
            runaway = (not collision) and err_mm[j] * 1e-3 > runaway_distance
            term = collision or runaway
            remaining = remaining_steps(horizon_s, t[j], control_dt) if term else 0.0
            if log_form:
                terms[j, 0] = math.log1p(j_tran[j])
                terms[j, 1] = math.log1p(j_rot[j])
            else:
                terms[j, 0] = j_tran[j]
                terms[j, 1] = j_rot[j]
            terms[j, 2] = remaining * j_term
            r = (weights[0] * terms[j, 0] + weights[1] * terms[j, 1]) + weights[2] * terms[j, 2]
            reward[j] = r
            finite = math.isfinite(r)
            for c in range(obs.shape[1]):
                if not math.isfinite(obs[j, c]):
                    finite = False
            bad = (not stable[j]) or (invalid[j] and not term) or not finite
            flags[j, 0], flags[j, 1], flags[j, 2], flags[j, 3] = collision, runaway, term, bad
            flags[j, 4] = (not bad) and (not term) and steps[j] >= horizon_steps

    return before_physics, after_physics, motion_poses, outcome


_kernels = LazyKernel(_compile)
