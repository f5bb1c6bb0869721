"""Native vector env of SurgEnvs/BeatingHeart-v0 to -v3: N envs, one ``mujoco.rollout`` call per control step.

The physics of all N tools advances in one :class:`~surg_envs.vector.batch_physics.BatchPhysics` call whose
per-step inputs are each env's applied generalised force (Eq. 20's force for the commanded spatial acceleration)
and its heart's mocap pose. The heart motion (Eq. 7), the phases, the ECG, the observation, the Eq. 12 cost and
reward, the reference schedule and the terminations are computed over the batch by three compiled kernels
(``surg_envs/vector/heart_kernel.py``, Numba: the action's force before the rollout, the observation and Eq. 12
after it, the ends and reward after the contact count), which mirror the functions the single env calls; the
NumPy path (``compiled=False``, or where Numba is unavailable) calls those functions themselves
(``surg_envs/envs/heart_math.py``, ``surg_envs/models/heart.py``, ``surg_envs/physiology/batch_signals.py``).
Per-env Python in a step: the MuJoCo collision call (``mj_kinematics`` + ``mj_collision``, as the single env's
``update_contacts``) for the envs whose tool tip is near the heart: a conservative bound (tip sphere against the
myocardium ellipsoid grown by the tip radius, :func:`near_contact`) proves ``ncon = 0`` for the others. Each env's
observation noise comes from its own generator (per-env seeding) in blocks of steps (``vector/base.py:
NoiseBlocks``), one gather a step.

Resets run the single env's code (a template :class:`BeatingHeartEnv` built with the same kwargs, so it validates
them with the same errors) with env ``i``'s generator and episode count, then copy the state and the episode's
signals into the batch.

Native for the synthetic inputs (motion model, simulated ECG: every registered version's default). A recording
(``heart_recording``) or a supplied ECG (``ecg``) goes through :func:`make_beating_heart_vector_env` to the
documented fallback (``surg_envs/vector/fallback.py``: the single envs in a ``SyncVectorEnv``).

Not reproduced from the single env's generic validity check: the constraint-force and passive/actuator-force
limits (the rollout returns no ``efc_force``; the tool is a free body without actuators, whose only constraint is
the heart contact that ends the episode); non-finite states, MuJoCo's own instability resets and runaway speeds
are checked.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from surg_envs.envs import heart_math as hm
from surg_envs.envs.beating_heart import K_P, OBS_BLOCKS, BeatingHeartEnv
from surg_envs.envs.mujoco_env import MAX_SPEED
from surg_envs.geometry import se3
from surg_envs.models.heart import spatial_acceleration_force, tool_twist
from surg_envs.physiology import batch_rotations as br
from surg_envs.physiology import ecg_kernel
from surg_envs.physiology.batch_signals import BatchHeartSignals, is_synthetic
from surg_envs.physiology.heart_signals import LEAD_IN_S
from surg_envs.validation import check_bool
from surg_envs.vector import heart_kernel
from surg_envs.vector.base import NativeVectorEnv, parse_vector_args
from surg_envs.vector.batch_physics import FULL, BatchPhysics

_ST = mujoco.mjtState
CONTROL = int(_ST.mjSTATE_QFRC_APPLIED) | int(_ST.mjSTATE_MOCAP_POS) | int(_ST.mjSTATE_MOCAP_QUAT)
#: slack of the contact bound (m): far above the collision routines' tolerances, far below the tip's 2 mm
NEAR_PAD_M = 2e-4
_EMPTY4, _EMPTY3 = np.zeros((0, 4)), np.zeros((0, 3))
_REASONS = np.array(["", "collision", "runaway", "horizon"], dtype=object)


def collision_pairs(model: mujoco.MjModel) -> list[tuple[int, int]]:
    """Geom pairs of different bodies whose contype/conaffinity let MuJoCo collide them (explicit pairs count
    too)."""
    pairs = [(int(model.pair_geom1[k]), int(model.pair_geom2[k])) for k in range(model.npair)]
    for g1 in range(model.ngeom):
        for g2 in range(g1 + 1, model.ngeom):
            if model.geom_bodyid[g1] == model.geom_bodyid[g2]:
                continue
            if (model.geom_contype[g1] & model.geom_conaffinity[g2]) or (model.geom_contype[g2] &
                                                                         model.geom_conaffinity[g1]):
                pairs.append((g1, g2))
    return pairs


def ellipsoid_norm(point, ell_centre, ell_rot, ell_size) -> np.ndarray:
    """``|A^{-1} x|``: ``x`` the point in the ellipsoid's frame, ``A`` its semi-axes (1 on the surface)."""
    x = np.einsum("...ji,...j->...i", ell_rot, point - ell_centre) / ell_size
    return np.sqrt(np.einsum("...i,...i->...", x, x))


def near_contact(scaled, tip_radius: float, ell_size, margin) -> np.ndarray:
    """Conservative contact test of a sphere and an ellipsoid (batched): False proves their distance exceeds
    ``margin``. Any point within ``d`` of the ellipsoid ``|A^{-1} x| <= 1`` has ``|A^{-1} x| <= 1 + d / min(A)``
    (``scaled``: :func:`ellipsoid_norm` of the sphere's centre, ``d`` = radius + margin + a slack)."""
    return scaled <= 1.0 + (tip_radius + np.asarray(margin) + NEAR_PAD_M) / float(np.min(ell_size))


def _norm(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("ij,ij->i", x, x))


class BeatingHeartVectorEnv(NativeVectorEnv):
    """``num_envs`` BeatingHeart envs stepped together (module docstring). Same semantics as ``SyncVectorEnv`` over
    the single env (autoreset modes, ``info`` batching, env ``i`` seeded with ``seed + i``, the same kwarg and
    action errors, the same trajectories). Args: ``num_envs``, ``nthread``, ``autoreset_mode``, ``compiled``
    (default True: the Numba kernels of ``heart_kernel.py`` where available; False: the NumPy path) and the single
    env's kwargs (synthetic inputs only; see :func:`make_beating_heart_vector_env`)."""

    def __init__(self, num_envs: int = 1, *, nthread: int | None = None, autoreset_mode="next_step",
                 render_mode: str | None = None, compiled: bool = True, **kwargs):
        n, mode, nthread = parse_vector_args(num_envs, autoreset_mode, nthread, render_mode)
        compiled = check_bool("compiled", compiled)
        self.template = t = BeatingHeartEnv(**kwargs)
        if not is_synthetic(t.signals):
            raise ValueError("the native BeatingHeart vector env takes synthetic inputs only; with heart_recording "
                             "or ecg use make_beating_heart_vector_env (the SyncVectorEnv fallback)")
        if (t.obs_mode != "full" or t.action_mode == "origin_twist" or t.shaping_scales is not None
                or t.termination_charge_steps):
            raise ValueError("the native BeatingHeart vector env takes obs_mode='full', action_mode 'acceleration' "
                             "or 'twist', no shaping_scales and termination_charge_steps=0; for the others use "
                             "make_beating_heart_vector_env (the SyncVectorEnv fallback)")
        self._init_base(n, mode, t)
        m = t.model
        self.physics = ph = BatchPhysics(m, n, t.n_substeps, nthread, CONTROL)
        tp = t.physics
        self._qpos_pos, self._qpos_quat = tp._pos, tp._quat
        self._qvel_lin, self._qvel_ang = tp._vel, tp._omega
        self._frc = slice(tp._vel.start, tp._omega.stop)  # qfrc_applied columns of the tool's dofs
        mo = m.nv + 3 * tp._mocap
        self._mocap_pos = slice(mo, mo + 3)
        mq = m.nv + 3 * m.nmocap + 4 * tp._mocap
        self._mocap_quat = slice(mq, mq + 4)
        self._mocap_id = tp._mocap
        self._mocap_cols = np.r_[np.arange(mo, mo + 3), np.arange(mq, mq + 4)]
        if m.nmocap != 1:  # the heart's pose and quaternion are then one contiguous block of the inputs
            raise ValueError(f"the heart scene must have one mocap body, got {m.nmocap}")
        self.signals = BatchHeartSignals(t.motion, n, t.heart_period)
        # reference stages: E and Delta of (turned, reduced)
        e0, e1 = t.reference_values(False, False)[1], t.reference_values(True, False)[1]
        self._e_mats = np.stack([e0, e1])
        self._e_quats = np.stack([se3.mat_to_quat(e0), se3.mat_to_quat(e1)])
        self._deltas = np.array([t.delta0, t.delta_after_fig4])
        self._setup_contacts(m)
        self._scratch = mujoco.MjData(m)
        # per-env episode state
        self.heart_q = np.zeros((n, 4))
        self.heart_p = np.zeros((n, 3))
        self.turned = np.zeros(n, dtype=bool)
        self.reduced = np.zeros(n, dtype=bool)
        self.steps = np.zeros(n, dtype=np.int64)
        self.n_clipped = np.zeros(n, dtype=np.int64)
        self.episodes = np.zeros(n, dtype=np.int64)
        self._fresh = np.ones(n, dtype=bool)  # no step since the reset
        self.scaled = np.zeros(n)  # ellipsoid_norm of the tip against the heart the next step holds
        self._exact: dict[int, mujoco.MjData] = {}  # envs stepped alone while the tool is near the heart
        self._spare: list[mujoco.MjData] = []  # their MjData once they rejoin the rollout (reset before reuse)
        self._k_noise = 3 * (t.pose_noise_pos_m > 0) + 3 * (t.pose_noise_rot > 0)
        self._init_noise(self._k_noise)
        self._horizon_steps = t.max_episode_steps
        self._weights = t.rewards.weights
        #: the compiled step (``vector/heart_kernel.py``), None for the NumPy path
        self._kernels = heart_kernel.kernels() if compiled else None
        if compiled:  # the ECG passes too: bit for bit the NumPy ones, and this env's resets pay their compile back
            ecg_kernel.warm()
        names = ("position", "orientation", "termination")
        self._kc_outcome = self._kernels is not None and tuple(self._weights) == names
        self._kc_weights = np.array([float(self._weights[k]) for k in names]) if self._kc_outcome else None
        if self._kernels is not None:
            self._setup_kernel_args()
        del ph

    def _setup_kernel_args(self) -> None:
        """The constant inputs of the compiled step (``vector/heart_kernel.py``)."""
        t = self.template
        mo = t.motion
        self._kc_motion = tuple(np.ascontiguousarray(np.stack([c.rot_cos, c.rot_sin, c.pos_cos, c.pos_sin]),
                                                     dtype=float) for c in (mo.respiratory, mo.cardiac))
        self._kc_scales = (np.asarray(mo.rest_position, dtype=float).copy(), float(mo.respiration_scale),
                           float(mo.cardiac_scale))
        self._kc_cols = (self._qpos_pos.start, self._qpos_quat.start, self._qvel_lin.start, self._qvel_ang.start)
        c = self._cull
        if c is None:
            z3 = np.zeros(3)
            self._kc_cull = (False, z3, z3, np.eye(3), np.ones(3))
            self._kc_bound = (0.0, 0.0, NEAR_PAD_M, 1.0, False)
        else:
            self._kc_cull = (True, c["tip_pos"], c["ell_pos"], c["ell_rot"], c["ell_size"])
            self._kc_bound = (c["tip_radius"], c["margin"], NEAR_PAD_M, float(np.min(c["ell_size"])), True)
        twist = t.action_mode != "acceleration"
        self._kc_action = (twist, np.asarray(t._vel_scale if twist else t._acc_scale, dtype=float),
                           float(t.twist_gain), float(t.physics.tool_mass),
                           np.asarray(t.physics.tool_inertia, dtype=float),
                           0.0 if c is None else c["arm"], float(t.control_dt))
        self._kc_ref = (t.reference_schedule == "fig4", self._deltas.astype(float),
                        np.ascontiguousarray(self._e_mats, dtype=float),
                        np.ascontiguousarray(self._e_quats, dtype=float),
                        float(K_P), np.ascontiguousarray(np.broadcast_to(np.asarray(t._k_rot, dtype=float), 3)))
        names = [b.name for b in OBS_BLOCKS]
        if (sum(b.size for b in OBS_BLOCKS) != heart_kernel.OBS_SIZE
                or [b.name for b in t.layout.blocks[:len(names)]] != names):
            raise RuntimeError("the compiled step's observation blocks differ from beating_heart.OBS_BLOCKS")

    # ------------------------------------------------------------ contacts
    def _setup_contacts(self, m: mujoco.MjModel) -> None:
        """Cull the MuJoCo collision calls with :func:`near_contact` when the scene's only collision pair is the
        tool tip's sphere and the myocardium's ellipsoid (as in ``beating_heart.xml``); else call MuJoCo for
        every env."""
        self._cull = None
        pairs = collision_pairs(m)
        if len(pairs) != 1:
            return
        g = mujoco.mjtGeom
        a, b = pairs[0]
        if m.geom_type[a] == g.mjGEOM_ELLIPSOID:
            a, b = b, a
        tool_body = m.body("tool").id
        if (m.geom_type[a] != g.mjGEOM_SPHERE or m.geom_type[b] != g.mjGEOM_ELLIPSOID
                or m.geom_bodyid[a] != tool_body or m.body_mocapid[m.geom_bodyid[b]] != self._mocap_id):
            return
        self._cull = {"tip_pos": m.geom_pos[a].copy(), "tip_quat": m.geom_quat[a].copy(),
                      "tip_radius": float(m.geom_size[a, 0]), "ell_pos": m.geom_pos[b].copy(),
                      "ell_rot": se3.quat_to_mat(m.geom_quat[b]), "ell_size": m.geom_size[b].copy(),
                      "margin": float(m.geom_margin[a] + m.geom_margin[b]),
                      "arm": float(np.linalg.norm(m.geom_pos[a]))}

    def _scaled_distance(self, qpos: np.ndarray, r_tool: np.ndarray, heart_p: np.ndarray, r_heart: np.ndarray
                         ) -> np.ndarray:
        """:func:`ellipsoid_norm` of the tip centre (inf without culling: every env is then near)."""
        c = self._cull
        if c is None:
            return np.full(len(qpos), -np.inf)
        tip = qpos[:, self._qpos_pos] + r_tool @ c["tip_pos"]
        ell = heart_p + r_heart @ c["ell_pos"]
        return ellipsoid_norm(tip, ell, r_heart @ c["ell_rot"], c["ell_size"])

    def _near(self, scaled: np.ndarray, pad=0.0) -> np.ndarray:
        """The envs whose tip may be within ``pad`` of touching the myocardium (:func:`near_contact`)."""
        c = self._cull
        if c is None:
            return np.ones(len(scaled), dtype=bool)
        return near_contact(scaled, c["tip_radius"], c["ell_size"], c["margin"] + pad)

    def _travel(self, qvel: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """A bound on how far the tool tip can move in one control step (m): speed and the commanded
        acceleration (the applied force's, ``f / m``), doubled, plus 1 mm."""
        c = self._cull
        arm = 0.0 if c is None else c["arm"]
        dt = self.template.control_dt
        frc = self.physics.ctrl[idx, self._frc]
        # |omega|, |v|, |f|, |I^-1 tau| in one reduction
        vec = np.concatenate([qvel[:, self._qvel_ang], qvel[:, self._qvel_lin], frc[:, :3],
                              frc[:, 3:] / self.template.physics.tool_inertia], axis=1).reshape(-1, 4, 3)
        w, v, f, alpha = np.sqrt(np.einsum("nki,nki->kn", vec, vec))
        acc = f / self.template.physics.tool_mass + alpha * arm + w * w * arm
        return 2.0 * ((v + w * arm) * dt + 0.5 * acc * dt * dt) + 1e-3

    def _exact_step(self, i: int) -> bool:
        """Step env ``i`` alone on its own ``MjData`` (``mj_step``, the single env's call), keeping its solver warm
        start exact while the tool may touch the heart: a contact's solution depends on the warm start to the
        solver's tolerance, so the rollout's warm start estimate would move the trajectory by ~1e-9. Entering
        this mode, the warm start is the rollout's last substep's ``qacc``, recomputed bit for bit (``mj_forward``
        from the state before that substep; it had no contact, so no solver) or, right after a reset, the
        reset's own."""
        ph = self.physics
        m = ph.models[i]
        d = self._exact.get(i)
        if d is None:
            if self._spare:
                d = self._spare.pop()
                mujoco.mj_resetData(m, d)  # as a fresh MjData of this env's model
            else:
                d = mujoco.MjData(m)
            self._exact[i] = d
            if self._fresh[i]:
                warm = ph.warmstart[i].copy()
            else:
                mujoco.mj_setState(m, d, ph.pre_last[i], FULL)
                mujoco.mj_setState(m, d, ph.last_ctrl[i], CONTROL)
                mujoco.mj_forward(m, d)
                warm = d.qacc.copy()
            mujoco.mj_setState(m, d, ph.state[i], FULL)
            d.qacc_warmstart[:] = warm
        mujoco.mj_setState(m, d, ph.ctrl[i], CONTROL)
        t_expected = d.time + ph.n_substeps * ph.dt
        mujoco.mj_step(m, d, nstep=ph.n_substeps)
        mujoco.mj_getState(m, d, ph.state[i], FULL)
        ph.warmstart[i] = d.qacc_warmstart
        return abs(d.time - t_expected) <= 1e-9

    def _leave_exact(self, i: int) -> None:
        d = self._exact.pop(i, None)
        if d is not None:
            self._spare.append(d)

    def _contacts(self, idx: np.ndarray, qpos: np.ndarray, heart_q: np.ndarray, heart_p: np.ndarray,
                  near: np.ndarray) -> np.ndarray:
        """``ncon`` after the heart moved (the single env's ``update_contacts``), MuJoCo's collision for the envs
        the bound cannot clear (``near``: :meth:`_near` of their tips' clearance)."""
        ncon = np.zeros(len(idx), dtype=np.int64)
        near = np.flatnonzero(near)
        d = self._scratch
        for j in near:
            m = self.physics.models[idx[j]]
            d.qpos[:] = qpos[j]
            d.mocap_pos[self._mocap_id] = heart_p[j]
            d.mocap_quat[self._mocap_id] = heart_q[j]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            ncon[j] = d.ncon
        return ncon

    # --------------------------------------------------------------- reset
    def _reset_one(self, i: int, options: dict) -> None:
        t = self.template
        t._np_random = self._rng(i)
        t._episodes_started = int(self.episodes[i])
        obs, info = t.reset(options=options or None)
        self.episodes[i] = t._episodes_started
        self.physics.load(i, t.data)
        self.signals.load(i, t.signals)
        self.heart_q[i], self.heart_p[i] = t._heart_now
        row = self.physics.state[i:i + 1]
        self.scaled[i] = self._scaled_distance(row[:, 1:], br.quat_to_mat(row[:, 1 + self._qpos_quat.start:
                                                                                1 + self._qpos_quat.stop]),
                                               self.heart_p[i:i + 1], br.quat_to_mat(self.heart_q[i:i + 1]))[0]
        turned, reduced = hm.reference_stage(t.reference_schedule, 0.0)
        self.turned[i], self.reduced[i] = bool(turned), bool(reduced)
        self.steps[i] = 0
        self.n_clipped[i] = 0
        self._fresh[i] = True
        self._leave_exact(i)
        self._obs[i] = obs
        self._store_info(i, info)

    # ---------------------------------------------------------------- step
    def _tool(self, qpos, qvel):
        return (qpos[:, self._qpos_quat], qpos[:, self._qpos_pos], qvel[:, self._qvel_ang],
                qvel[:, self._qvel_lin])

    def _step_rows(self, idx, a, reward, terminated, truncated, info) -> None:
        t = self.template
        ph = self.physics
        st = ph.state[idx]
        qpos, qvel = st[:, 1:1 + ph.nq], st[:, ph._qvel]
        # the action's force; the envs that may touch the heart during the substeps (it holds its pose meanwhile:
        # the tip's clearance now, less how far it can travel)
        near = (self._act_compiled if self._kernels is not None else self._act_numpy)(idx, a, qpos, qvel)
        t_before = st[:, 0]
        stable = np.ones(len(idx), dtype=bool)
        if not near.all():
            stable[~near] = ph.step(idx[~near])
        for j in np.flatnonzero(near):
            stable[j] = self._exact_step(int(idx[j]))
        if self._exact:
            for i in idx[~near]:
                self._leave_exact(int(i))
        self._fresh[idx] = False
        st = ph.state[idx]
        time = st[:, 0]
        self.steps[idx] += 1
        # the heart moves to the new time; the observation, Eq. 12; contacts against the heart
        o = (self._observe_compiled if self._kernels is not None else self._observe_numpy)(idx, st)
        q_h, p_h, phi_d, phi_h, obs_h, scaled, near_now, bad_state, turned, reduced, delta, obs, err = o
        invalid = ~stable | bad_state
        ncon = self._contacts(idx, st[:, 1:1 + ph.nq], q_h, p_h, near_now)
        changed = (delta != self._deltas[self.reduced[idx].astype(int)]) | (turned != self.turned[idx])
        # terminations, reward
        out = (self._outcome_compiled if self._kc_outcome else self._outcome_numpy)(idx, ncon, stable, invalid, time,
                                                                                    err, obs)
        r, terms, collision, runaway, term, bad, horizon = out
        ok = ~bad
        # commit the rows that stepped validly (all of them, the usual case, by plain slices)
        if ok.all() and len(idx) == self.num_envs:
            good, sel = slice(None), slice(None)
        else:
            good, sel = idx[ok], ok
        self._obs[good] = obs[sel]
        ph.ctrl[good, self._mocap_cols[0]:self._mocap_cols[-1] + 1] = np.concatenate([p_h, q_h], axis=1)[sel]
        self.heart_q[good], self.heart_p[good] = q_h[sel], p_h[sel]
        self.scaled[good] = scaled[sel]
        self.turned[good], self.reduced[good] = turned[sel], reduced[sel]
        reward[good] = r[sel]
        terminated[good] = term[sel]
        truncated[good] = horizon[sel]
        if term.any() or horizon.any():
            code = np.where(collision, 1, np.where(runaway, 2, np.where(horizon, 3, 0)))
            info["termination_reason"][good] = _REASONS[code[sel]]
        else:
            info["termination_reason"][good] = ""
        rows = {"position_error_mm": err["position_error_mm"], "orientation_error_deg": err["orientation_error_deg"],
                "J": err["J_tran"] + err["J_rot"], "J_tran": err["J_tran"], "J_rot": err["J_rot"], "delta_m": delta,
                "true_ventilator_phase": phi_d, "true_cardiac_phase": phi_h, "observed_ventilator_phase": phi_d,
                "observed_cardiac_phase": obs_h, "time_s": time, "true_heart_pos": p_h,
                "reference_changed": changed, "is_success": horizon}
        for name, v in rows.items():
            info[name][good] = v[sel]
        info["sim_unstable"][good] = False
        info["unstable_reason"][good] = ""
        info["n_clipped_actions"][good] = self.n_clipped[good]
        for name, v in terms.items():
            info["reward_terms"][name][good] = v[sel]
        if bad.any():
            self._unstable_rows(idx[bad], t_before[bad] + t.control_dt, reward, truncated, info)

    def _outcome_numpy(self, idx, ncon, stable, invalid, time, err, obs) -> tuple:
        """Terminations and reward (NumPy): ``(reward, terms, collision, runaway, terminated, bad, horizon)``; the
        single env's order: a MuJoCo instability first, an invalid state unless the env terminated itself, then
        a non-finite observation or reward."""
        t = self.template
        collision = ncon > 0
        runaway = ~collision & (err["position_error_mm"] * 1e-3 > t.runaway_distance)
        term = collision | runaway
        remaining = np.where(term, hm.remaining_steps(t.horizon_s, time, t.control_dt), 0.0)
        terms = hm.reward_terms(t.reward_form, err["J_tran"], err["J_rot"], remaining, t.j_runaway)
        terms = {k: np.broadcast_to(v, term.shape) for k, v in terms.items()}
        r = t.rewards.combine_batch(terms)
        bad = ~stable | (invalid & ~term) | ~np.isfinite(obs).all(axis=1) | ~np.isfinite(r)
        horizon = ~bad & ~term & (self.steps[idx] >= self._horizon_steps)
        return r, terms, collision, runaway, term, bad, horizon

    def _outcome_compiled(self, idx, ncon, stable, invalid, time, err, obs) -> tuple:
        """:meth:`_outcome_numpy` by the compiled kernel (``heart_kernel.outcome``)."""
        t = self.template
        n = len(idx)
        reward, terms, flags = np.empty(n), np.empty((n, 3)), np.empty((n, 5), dtype=bool)
        self._kernels[3](ncon, stable, invalid, err["J_tran"], err["J_rot"], err["position_error_mm"], time,
                         self.steps[idx], self._horizon_steps, t.runaway_distance,
                         t.horizon_s, t.control_dt, t.reward_form == "log", t.j_runaway, self._kc_weights, obs,
                         reward, terms, flags)
        names = ("position", "orientation", "termination")
        return (reward, {k: terms[:, c] for c, k in enumerate(names)}, flags[:, 0], flags[:, 1], flags[:, 2],
                flags[:, 3], flags[:, 4])

    def _act_numpy(self, idx, a, qpos, qvel) -> np.ndarray:
        """The action's applied force (Eq. 20) into the controls and the rows that may touch the heart during the
        coming step (NumPy)."""
        t = self.template
        clipped = np.clip(a, -1.0, 1.0)
        self.n_clipped[idx] += (clipped != a).any(axis=1)
        tool = self._tool(qpos, qvel)
        r_tool = br.quat_to_mat(tool[0])
        if t.action_mode == "acceleration":
            acc = clipped * t._acc_scale
        else:
            acc = t.twist_gain * (clipped * t._vel_scale - tool_twist(*tool, r=r_tool))
        self.physics.ctrl[idx, self._frc] = spatial_acceleration_force(*tool, acc, t.physics.tool_mass,
                                                                       t.physics.tool_inertia, r=r_tool)
        return self._near(self.scaled[idx], self._travel(qvel, idx))

    def _act_compiled(self, idx, a, qpos, qvel) -> np.ndarray:
        """:meth:`_act_numpy` by the compiled kernel (``heart_kernel.before_physics``)."""
        n = len(idx)
        force = np.empty((n, 6))
        near = np.empty(n, dtype=bool)
        twist, scale, gain, mass, inertia, arm, dt = self._kc_action
        tip_radius, margin, pad, min_size, cull = self._kc_bound
        clipped = self._kernels[0](a, qpos, qvel, *self._kc_cols, twist, scale, gain, mass, inertia, arm, dt,
                                   self.scaled[idx], tip_radius, margin, pad, min_size, cull, force, near)
        self.n_clipped[idx] += clipped
        self.physics.ctrl[idx, self._frc] = force
        return near

    def _privileged(self, idx, time, q_h, p_h) -> list:
        """The privileged observation blocks: true heart pose, twist and its derivative."""
        tw, tw_dot = self.signals.twist(idx, time)
        return [p_h, se3.quat_canonical(q_h), tw, tw_dot]

    def _observe_numpy(self, idx, st) -> tuple:
        """The heart at the new time (Eq. 7), the tip's clearance, the state's validity, the reference stage, the
        observation and Eq. 12 (NumPy, the single env's batched functions) for the rows ``idx`` (``st``: their
        states): ``(q_h, p_h, phi_d, phi_h, observed phi_h, scaled, near, bad state, turned, reduced, delta, obs,
        errors)``."""
        t = self.template
        ph = self.physics
        qpos, qvel = st[:, 1:1 + ph.nq], st[:, ph._qvel]
        time = st[:, 0]
        bad_state = ~np.isfinite(st).all(axis=1)
        bad_state |= np.where(bad_state, True, np.abs(np.nan_to_num(qvel)).max(axis=1) > MAX_SPEED)
        q_h, p_h, phi_d, phi_h = self.signals.pose_and_phases(idx, time)
        q_r, p_r = qpos[:, self._qpos_quat], qpos[:, self._qpos_pos]
        r_tool, r_heart = br.quat_to_mat(q_r), br.quat_to_mat(q_h)
        scaled = self._scaled_distance(qpos, r_tool, p_h, r_heart)
        turned, reduced = hm.reference_stage(t.reference_schedule, time)
        delta = self._deltas[reduced.astype(int)]
        e = self._e_mats[turned.astype(int)]
        e_quat = self._e_quats[turned.astype(int)]
        if t.sensing_latency_s > 0:
            q_m, p_m = self.signals.pose(idx, np.maximum(time - t.sensing_latency_s, -LEAD_IN_S))
            r_m = None
        else:
            q_m, p_m, r_m = q_h, p_h, r_heart
        k = self._k_noise
        if k:
            z = self._step_noise(idx)
            if t.pose_noise_pos_m > 0:
                p_m = p_m + t.pose_noise_pos_m * z[:, :3]
            if t.pose_noise_rot > 0:
                q_m = br.quat_mul(se3.quat_from_rotvec(t.pose_noise_rot * z[:, k - 3:]), q_m)
                r_m = None
        obs_d, obs_h = phi_d, self.signals.monitor_phase(idx, time)
        r_rel, p_rel = hm.relative_pose(q_m, p_m, q_r, p_r, r_m, r_tool)
        cols = [p_m, se3.quat_canonical(q_m), p_r, se3.quat_canonical(q_r),
                tool_twist(*self._tool(qpos, qvel), r=r_tool),
                delta[:, None], e_quat, np.sin(2 * math.pi * obs_d)[:, None], np.cos(2 * math.pi * obs_d)[:, None],
                np.sin(2 * math.pi * obs_h)[:, None], np.cos(2 * math.pi * obs_h)[:, None],
                self.signals.ecg_at(idx, time)[:, None], hm.position_error(r_rel, p_rel, delta),
                hm.rotation_error(e_quat, q_m, q_r)]
        if t.privileged:
            cols += self._privileged(idx, time, q_h, p_h)
        obs = np.concatenate(cols, axis=1).astype(np.float32)
        np.clip(obs, t.layout.low, t.layout.high, out=obs)
        err = hm.pose_errors(q_h, p_h, q_r, p_r, delta, e, K_P, t._k_rot, r_heart, r_tool)
        return (q_h, p_h, phi_d, phi_h, obs_h, scaled, self._near(scaled), bad_state, turned, reduced, delta, obs,
                err)

    def _observe_compiled(self, idx, st) -> tuple:
        """:meth:`_observe_numpy` by the compiled kernel (``heart_kernel.after_physics``, look-ups included); the
        lazy ECG's extension, the noise draws and the privileged blocks stay the NumPy path's."""
        t = self.template
        ph = self.physics
        sig = self.signals
        n = len(idx)
        time = st[:, 0]
        sig._extend(idx, time)
        resp, card = self._kc_motion
        rest, resp_scale, card_scale = self._kc_scales
        if t.sensing_latency_s > 0:
            lat = sig.phases_and_amplitude(idx, np.maximum(time - t.sensing_latency_s, -LEAD_IN_S), keep=False)
            lat_q, lat_p = self._kernels[2](*lat, resp, card, rest, resp_scale, card_scale)
        else:
            lat_q, lat_p = _EMPTY4, _EMPTY3
        z = self._step_noise(idx) if self._k_noise else np.zeros((n, 0))
        q_h, p_h = np.empty((n, 4)), np.empty((n, 3))
        scaled = np.empty(n)
        obs64 = np.empty((n, heart_kernel.OBS_SIZE))
        err = np.empty((n, 5))
        flags = np.empty((n, 4), dtype=bool)
        phases = np.empty((n, 3))
        br, bt = sig.breaths, sig.beats
        self._kernels[1](idx, st, st[:, 1:1 + ph.nq], st[:, ph._qvel], *self._kc_cols, MAX_SPEED, br.a, br.size,
                         br.k, bt.a, bt.size, bt.k, sig.beat_amplitudes.a, sig.peaks.a, sig.detections.a,
                         sig.detections.k, sig.heart_period, sig.ecg_t, sig.ecg, resp, card, rest, resp_scale,
                         card_scale, lat_q, lat_p, z, float(t.pose_noise_pos_m), float(t.pose_noise_rot),
                         *self._kc_cull, *self._kc_bound[:4], *self._kc_ref, q_h, p_h, scaled, obs64, err, flags,
                         phases)
        if t.privileged:
            obs64 = np.concatenate([obs64, *self._privileged(idx, time, q_h, p_h)], axis=1)
        obs = obs64.astype(np.float32)
        np.clip(obs, t.layout.low, t.layout.high, out=obs)
        errors = {"J_tran": err[:, 0], "J_rot": err[:, 1], "position_error_mm": err[:, 2],
                  "orientation_error_deg": err[:, 3]}
        return (q_h, p_h, phases[:, 0], phases[:, 1], phases[:, 2], scaled, flags[:, 2], flags[:, 3], flags[:, 0],
                flags[:, 1], err[:, 4], obs, errors)

    def _unstable_rows(self, rows, t_end, reward, truncated, info) -> None:
        """The single env's ``_unstable_step``: the last valid observation and ``info``, truncated, flagged, the
        reward of a terminating step from the last valid state (clock at the end of this step)."""
        t = self.template
        remaining = hm.remaining_steps(t.horizon_s, t_end, t.control_dt)
        terms = hm.reward_terms(t.reward_form, info["J_tran"][rows], info["J_rot"][rows], remaining, t.j_runaway)
        r = t.rewards.combine_batch(terms)
        fine = np.isfinite(r)
        reward[rows] = np.where(fine, r, 0.0)
        truncated[rows] = True
        for name, v in terms.items():
            info["reward_terms"][name][rows] = np.where(fine, v, 0.0)
        info["sim_unstable"][rows] = True
        info["termination_reason"][rows] = "sim_unstable"
        info["unstable_reason"][rows] = "unstable (batched physics: MuJoCo warning, non-finite or runaway state)"
        info["n_clipped_actions"][rows] = self.n_clipped[rows]
        info["is_success"][rows] = False


def make_beating_heart_vector_env(num_envs: int = 1, **kwargs):
    """BeatingHeart's vector entry point: the native :class:`BeatingHeartVectorEnv` for synthetic inputs, the
    documented ``SyncVectorEnv`` fallback (``BeatingHeartSyncVectorEnv``) with a recording or a supplied ECG, and for
    the learning-experiment interfaces the native env does not batch yet (``obs_mode="relative"``,
    ``action_mode="origin_twist"``, ``shaping_scales``, ``termination_charge_steps``)."""
    if (kwargs.get("heart_recording") is not None or kwargs.get("ecg") is not None
            or kwargs.get("obs_mode", "full") != "full" or kwargs.get("action_mode") == "origin_twist"
            or kwargs.get("shaping_scales") is not None or kwargs.get("termination_charge_steps")):
        from surg_envs.vector.fallback import BeatingHeartSyncVectorEnv

        return BeatingHeartSyncVectorEnv(num_envs, **kwargs)
    return BeatingHeartVectorEnv(num_envs, **kwargs)
