"""Native vector env of SurgEnvs/VesselClamping-v0/-v1/-v2 (``obs_mode="features"``): N envs stepped together,
the task maths NumPy over the batch.

Physics: :class:`~surg_envs.vector.data_physics.DataPhysics`, one live ``MjData`` per env stepped by ``mj_step`` on
a thread pool (one call per control step for the batch), not ``mujoco.rollout``: the vessel lying on the organ makes
the contact solve depend on the solver's warm start, which the rollout does not return (``data_physics.py`` says
why; with the rollout's estimated warm start the state drifts from the single env's by ~1e-8 a step).

The arm's part of the step (tip-twist action mapping through ``J_N^{-1}``, tared F/T wrench, ``J_N``, closure, arm
observation blocks, terminations and reward terms) is :class:`~surg_envs.vector.batch_arm.BatchArm` on the read-out
sensors of each env's last substep. The image side is NumPy over the batch: the pinhole projection of the two laser
spots and the LED into each env's endoscope (``Camera.project_rows``' arithmetic), the tracker's visibility, pixel
noise, hold and the Eq. 6 features (``LaserFeatureTracker.measure_rows``), the feature error, the clamp test, the
reward terms (with v2's termination charge), the terminations and ``info``.

Per env, after the batch's step (MuJoCo calls on each env's data, as the single env makes them after ``mj_step``; in
the main thread, as on the physics threads their many short GIL hand-offs cost more CPU than they save, measured):
the two laser beams are ray-cast against the tissue (``mj_ray``, ``LaserSpots``), the lines of sight from the
endoscope to the spots and to the LED are cast (``Camera.unoccluded_rows``) and the jaws' contacts with the tissue
are read (``ClampingPhysics.contacts``: jaw on vessel, squeeze per jaw, net tissue force), with the single env's own
objects.

Per-env seeding and noise: env ``i`` draws exactly the single env's numbers: the tracker's 6 pixel normals, then
the F/T and encoder normals, one stream per step (``vector/base.py: NoiseBlocks``). Resets run the single env's
code (a template :class:`VesselClampingEnv` with the same kwargs, so the same validation errors) with env ``i``'s
generator: camera pose, arm placement and settle, target; its ``MjData``, per-episode model fields (wall, robot base,
endoscope pose) and draws are then copied into the batch.

Not batched (:func:`make_vessel_clamping_vector_env` returns the documented ``SyncVectorEnv`` fallback,
``surg_envs/vector/fallback.py``): ``obs_mode="pixels"`` (rendering) and ``spot_dropout_prob > 0`` (its uniform
draws interleave with the normals). Not reproduced from the single env's generic validity check (as in the other
native envs): the constraint/passive/actuator force, speed and equality-violation limits (``_invalid_reason``);
MuJoCo's warnings (its instability resets) and non-finite activations are checked as the single env does.
"""

from __future__ import annotations

import mujoco
import numpy as np

from surg_envs.envs import trocar_math as tm
from surg_envs.envs.vessel_clamping import _LED_OCCLUDER_MASK, DEG, FEATURE_SCALE, FEATURE_TERM_CAP, \
    VesselClampingEnv
from surg_envs.geometry import camera as cam_geom
from surg_envs.models import clamping as scene
from surg_envs.sensors.laser_features import wrap_angle
from surg_envs.tasks.reward_terms import TERMINATION, remaining_steps
from surg_envs.vector.base import NativeVectorEnv, parse_vector_args
from surg_envs.vector.batch_arm import EPISODE_MODEL_FIELDS, BatchArm, arm_readouts
from surg_envs.vector.batch_physics import add_readout_sensors
from surg_envs.vector.data_physics import DataPhysics

#: model fields a clamping episode's reset changes: the arm's and the endoscope's pose
CLAMPING_MODEL_FIELDS = EPISODE_MODEL_FIELDS + ("cam_pos", "cam_quat", "cam_fovy")
_LED_TOLERANCE = 1.5e-3  # m, as the single env's LED line of sight


class _TemplateVesselClamping(VesselClampingEnv):
    """The single env, compiled with the arm's read-out sensors (they do not act on the dynamics)."""

    def _build_scene(self, organ: scene.OrganShape) -> mujoco.MjModel:
        spec = scene.build_spec(organ, self.vessel_shape, self.vessel_on_organ, self.stiff_clamp_contacts)
        add_readout_sensors(spec, arm_readouts(spec.compile()))
        return spec.compile()


def project_batch(points: np.ndarray, cam_pos: np.ndarray, cam_xmat: np.ndarray, K: np.ndarray, width: int,
                  height: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixels ``(N, k, 2)`` (NaN where behind the near plane) and in-image flags ``(N, k)`` of world points
    ``(N, k, 3)`` in per-env cameras (``cam_pos`` ``(N, 3)``, ``cam_xmat`` ``(N, 9)`` row-major): the pinhole model
    of :meth:`surg_envs.sensors.camera.Camera.project_rows` (camera x right, y up, looking along -z; v down), the
    same operations in the same order."""
    d = points - cam_pos[:, None, :]
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    r = cam_xmat[:, None, :]
    depth = -(dx * r[..., 2] + dy * r[..., 5] + dz * r[..., 8])
    x = dx * r[..., 0] + dy * r[..., 3] + dz * r[..., 6]
    y = -(dx * r[..., 1] + dy * r[..., 4] + dz * r[..., 7])
    front = depth > cam_geom.DEFAULT_NEAR
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * x / depth + K[0, 1] * y / depth + K[0, 2]
        v = K[1, 1] * y / depth + K[1, 2]
    uv = np.stack([u, v], axis=-1)
    uv[~front] = np.nan
    ok = front & (0.0 <= u) & (u < width) & (0.0 <= v) & (v < height)
    return uv, ok


def eq6_features(u1, v1, u2, v2, u3, v3) -> np.ndarray:
    """Eq. 6 over a batch ``(N, 4)``: ``(u_c, v_c, alpha, phi)``, the arithmetic of ``laser_features._features``
    (``np.hypot`` / ``np.arctan2`` for ``math.hypot`` / ``math.atan2``: equal to within 1 ulp)."""
    du, dv = u2 - u1, v2 - v1
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha = np.abs(du * (v3 - v1) - dv * (u3 - u1)) / np.hypot(du, dv)
    return np.stack([0.5 * (u1 + u2), 0.5 * (v1 + v2), alpha, np.arctan2(dv, du)], axis=1)


class VesselClampingVectorEnv(NativeVectorEnv):
    """``num_envs`` VesselClamping envs (``obs_mode="features"``) stepped together (``gymnasium.make_vec(id,
    num_envs=N, vectorization_mode="vector_entry_point")``; module docstring).

    Same semantics as ``SyncVectorEnv`` over the single env: Gymnasium 1.x autoreset (``autoreset_mode``
    ``"next_step"``, the default, or ``"same_step"`` with ``info["final_obs"]``/``info["final_info"]``), ``info``
    batched with ``_key`` masks, env ``i`` seeded with ``seed + i`` (or ``seed[i]``), the single env's trajectories
    for the same seeds (bit-identical physics; ``J_N``'s LU solve and the hypotenuses differ from the single env's
    in the last bits), the same bad-input errors.
    ``reset(options=...)`` takes the single env's options (applied to every env reset) and ``reset_mask``.

    Args: ``num_envs``, ``nthread`` (threads of the rollout pool and of the per-env sensing loop; default
    ``min(cpu_count, num_envs)``), ``autoreset_mode``, and the single env's kwargs. No rendering.
    """

    def __init__(self, num_envs: int = 1, *, nthread: int | None = None, autoreset_mode="next_step",
                 render_mode: str | None = None, **kwargs):
        n, mode, nthread = parse_vector_args(num_envs, autoreset_mode, nthread, render_mode)
        self.template = t = _TemplateVesselClamping(**kwargs)
        if t.obs_mode != "features" or t.spot_dropout_prob > 0.0:
            t.close()
            raise ValueError("VesselClampingVectorEnv batches obs_mode='features' without spot dropout; use "
                             "make_vessel_clamping_vector_env (the SyncVectorEnv fallback) for "
                             f"obs_mode={t.obs_mode!r}, spot_dropout_prob={t.spot_dropout_prob:g}")
        self._init_base(n, mode, t)
        self.physics = ph = DataPhysics(t.model, n, t.n_substeps, nthread)
        self.arm = BatchArm(t.arm, t.model, n)
        self._k_pixel = 6 if t.tracker.pixel_noise_std > 0.0 else 0
        self._init_noise(self._k_pixel + self.arm.k_noise)
        c = t.clamp
        self._jaw_act = c.jaw_act
        self._jaw_q = 1 + c.jaw_qadr  # columns of the full physics state
        self._cam = t.endoscope.cam_id
        self._K = t.endoscope._intrinsics().copy()  # the per-episode fovy is constant (camera_fovy + error)
        self._led_sid, self._tip_bid = c.led_sid, c.tip_bid
        self._clamps = [scene.ClampingPhysics(m, d) for m, d in zip(ph.models, ph.datas)]
        # per-env episode arrays
        self.cam_pos = np.zeros((n, 3))
        self.cam_xmat = np.tile(np.eye(3).ravel(), (n, 1))
        self.target = np.zeros((n, 4))
        self.s_true = np.zeros((n, 4))
        self.held = np.zeros((n, 4))  # the tracker's held features
        self.closure = np.zeros(n)
        self.violated = np.zeros(n, dtype=bool)
        self.steps = np.zeros(n, dtype=np.int64)
        self.n_clipped = np.zeros(n, dtype=np.int64)
        # the per-env MuJoCo loop's outputs
        self._points = np.zeros((n, 3, 3))  # beam 1, beam 2 spots (the emitter where no hit), LED
        self._hit = np.zeros((n, 2), dtype=bool)
        self._clear = np.zeros((n, 3), dtype=bool)  # lines of sight to spot 1, spot 2, LED unobstructed
        self._on = np.zeros((n, 2), dtype=bool)
        self._squeeze = np.zeros((n, 2))
        self._tissue = np.zeros(n)

    # ------------------------------------------------------------- resets
    def _reset_one(self, i: int, options: dict) -> None:
        """Reset env ``i`` with the single env's code (template) and env ``i``'s generator; load the batch rows."""
        obs, info = self._template_reset(i, options, CLAMPING_MODEL_FIELDS)
        t, ph = self.template, self.physics
        self.arm.load_row(i, t.arm)
        self.arm.measure(np.array([i]), ph.sensordata[[i]])
        self.cam_pos[i] = t.data.cam_xpos[self._cam]
        self.cam_xmat[i] = t.data.cam_xmat[self._cam]
        self.target[i] = t._target
        self.s_true[i] = t._s_true
        self.held[i] = t.tracker._last
        self.closure[i] = t._closure
        self.violated[i] = t._violated
        self.steps[i] = 0
        self.n_clipped[i] = 0
        self._obs[i] = obs
        self._store_info(i, info)

    # ------------------------------------------------------- MuJoCo queries
    def _sense_one(self, i: int, d: mujoco.MjData) -> None:
        """Env ``i``'s MuJoCo queries on its data after its step: the beams, the lines of sight to the
        spots and the LED, the jaw contacts; the single env's ``LaserSpots``, ``Camera`` and ``ClampingPhysics``
        code on env ``i``'s data."""
        t = self.template
        spots, cam = t.spots, t.endoscope
        points, hit, _, _ = spots._cast(d)
        led = d.site_xpos[self._led_sid].tolist()
        clear = cam.unoccluded_rows(d, points, spots._occluder_mask, tolerance=spots.occlusion_tolerance)
        clear += cam.unoccluded_rows(d, [led], _LED_OCCLUDER_MASK, bodyexclude=self._tip_bid,
                                     tolerance=_LED_TOLERANCE)
        self._points[i, :2] = points
        self._points[i, 2] = led
        self._hit[i] = hit
        self._clear[i] = clear
        c = self._clamps[i].contacts()
        self._on[i] = c["jaw_on_vessel"]
        self._squeeze[i] = c["squeeze_N"]
        self._tissue[i] = c["tissue_force_N"]

    # ---------------------------------------------------------------- step
    def _step_rows(self, idx, a, reward, terminated, truncated, info) -> None:
        a = self._clip_actions(idx, a)
        t = self.template
        ph = self.physics
        arm = self.arm
        cmd, saturated = arm.joint_command(a[:, :6], idx)
        closure = np.minimum(np.maximum(a[:, 6], 0.0), 1.0)
        ph.ctrl[np.ix_(idx, arm.act)] = cmd
        ph.ctrl[np.ix_(idx, self._jaw_act)] = closure[:, None]
        self.closure[idx] = closure
        stable = ph.step(idx)
        bad, good = idx[~stable], idx[stable]
        if len(bad):
            self._unstable_rows(bad, a[~stable], reward, truncated, info)
        if not len(good):
            return
        a = a[stable]
        self.steps[good] += 1
        arm.measure(good, ph.sensordata[good])
        datas = ph.datas
        for i in good.tolist():
            self._sense_one(i, datas[i])
        n = len(good)
        k = self._k_pixel + arm.k_noise
        normals = self._step_noise(good) if k else np.zeros((n, 0))
        # the spots and the LED in the image (LaserSpots.update, the LED test of VesselClampingEnv._sense)
        uv, ok = project_batch(self._points[good], self.cam_pos[good], self.cam_xmat[good], self._K, t.image_width,
                               t.image_height)
        hit = self._hit[good]
        clear = self._clear[good]
        spot_in = ok[:, :2] & hit
        spot_occ = spot_in & ~clear[:, :2]
        led_in = ok[:, 2]
        led_occ = led_in & ~clear[:, 2]
        visible = np.concatenate([spot_in & ~spot_occ, (led_in & ~led_occ)[:, None]], axis=1)
        reading_s, valid, vis = self._track(good, np.nan_to_num(uv, nan=0.0), visible, normals[:, :self._k_pixel])
        all_hit = hit.all(axis=1)
        fresh = all_hit & spot_in.all(axis=1) & led_in
        if fresh.any():
            p = uv[fresh]
            self.s_true[good[fresh]] = eq6_features(p[:, 0, 0], p[:, 0, 1], p[:, 1, 0], p[:, 1, 1], p[:, 2, 0],
                                                    p[:, 2, 1])
        s_true = self.s_true[good]
        err = self.target[good] - s_true
        err[:, 3] = wrap_angle(err[:, 3])
        converged = (np.abs(err) <= t.tolerances).all(axis=1) & all_hit
        st = ph.state[good]
        opening = st[:, self._jaw_q[0]] + st[:, self._jaw_q[1]]
        on, squeeze, tissue = self._on[good], self._squeeze[good], self._tissue[good]
        lo, hi = t.clamp_opening_m
        clamped = converged & (self.closure[good] >= 0.99) & on.all(axis=1) & (lo <= opening) & (opening <= hi) \
            & (squeeze.min(axis=1) >= t.clamp_min_squeeze)
        over = (arm.lateral[good] > arm.arm.force_limit) | (tissue > t.tissue_force_limit)
        cost = np.where(over, 1.0, 0.0)
        self.violated[good] |= over
        success = clamped & ~self.violated[good]
        # observation (VesselClampingEnv._observation, features mode)
        lay = t.layout
        sl = lay.slices
        obs = np.empty((n, lay.size), dtype=np.float32)
        obs[:, sl["target"]] = self.target[good]
        arm_normals = normals[:, self._k_pixel:]
        arm.write_sensor(obs, sl, good, arm_normals)
        obs[:, sl["jaw_opening"]] = opening[:, None]
        arm.write_kinematics(obs, sl, good, st, arm_normals)
        obs[:, sl["image_size"]] = (t.image_width, t.image_height)
        if t.privileged:
            arm.write_privileged(obs, sl, good, st)
        obs[:, sl["features"]] = reading_s
        obs[:, sl["feature_valid"]] = valid
        obs[:, sl["marker_visible"]] = vis
        np.clip(obs, lay.low, lay.high, out=obs)
        self._obs[good] = obs
        # terminations, rewards
        code = arm.termination_codes(good, st)
        reasons = np.asarray(tm.TERMINATION_REASONS, dtype=object)[code]
        reasons[(code == 0) & (tissue > t.tissue_force_hard_limit)] = "tissue_force_limit"
        term = reasons != ""
        time = st[:, 0]
        lat, rate = arm.reward_terms(good, a[:, :6])
        terms = self._task_terms(err, vis, tissue, clamped)
        terms.update(lateral_force=lat, action_rate=rate)
        if t.termination is not None:
            terms[TERMINATION] = self._charge(time, term)
        reward[good] = t.rewards.combine_batch(terms)
        horizon = (self.steps[good] >= t.max_episode_steps) & ~term
        reasons[horizon] = "horizon"
        terminated[good] = term
        truncated[good] = horizon
        # info rows (VesselClampingEnv._info and the skeleton's keys)
        arm.write_info(info, good, st, saturated[stable])
        info["features"][good] = reading_s
        info["features_true"][good] = s_true
        info["feature_error"][good] = err
        info["feature_error_px"][good] = np.hypot(err[:, 0], err[:, 1])
        info["alpha_error_px"][good] = np.abs(err[:, 2])
        info["phi_error_deg"][good] = np.abs(err[:, 3]) / DEG
        info["features_converged"][good] = converged
        info["marker_visible"][good] = vis
        info["spot_in_image"][good] = spot_in
        info["spot_occluded"][good] = spot_occ
        info["led_occluded"][good] = led_occ
        info["jaw_opening_m"][good] = opening
        info["jaw_command"][good] = self.closure[good]
        info["jaw_on_vessel"][good] = on
        info["squeeze_N"][good] = squeeze
        info["tissue_force_N"][good] = tissue
        info["clamped"][good] = clamped
        info["cost"][good] = cost
        info["success"][good] = success
        self._write_step_end(info, good, time, terms, reasons, self.n_clipped[good])
        info["is_success"][good] = horizon & success

    def _track(self, idx, points, flags, normals):
        """``LaserFeatureTracker.measure_rows`` over a batch: marker images ``points`` ``(N, 3, 2)`` (0 where none),
        ``flags`` ``(N, 3)``, the pixel-noise normals ``(N, 6)``; returns ``(s, valid, visible)`` and updates the
        held features of envs ``idx``."""
        tr = self.template.tracker
        u, v = points[..., 0], points[..., 1]
        vis = flags & np.isfinite(u) & np.isfinite(v)
        if tr.width is not None:
            vis &= (0 <= u) & (u < tr.width) & (0 <= v) & (v < tr.height)
        if tr.pixel_noise_std != 0.0:
            noisy = points + (0.0 + tr.pixel_noise_std * normals.reshape(-1, 3, 2))
        else:
            noisy = points.copy()
        noisy[~vis] = 0.0
        n = len(idx)
        s = self.held[idx].copy() if tr.hold == "last" else np.zeros((n, 4))
        valid = np.zeros((n, 4), dtype=bool)
        (u1, v1), (u2, v2), (u3, v3) = (noisy[:, j].T for j in range(3))
        du, dv = u2 - u1, v2 - v1
        pair = vis[:, 0] & vis[:, 1] & (np.sqrt(du * du + dv * dv) >= tr.min_separation_px)
        if pair.any():
            f = eq6_features(u1, v1, u2, v2, u3, v3)
            for j in (0, 1, 3):
                s[pair, j] = f[pair, j]
            valid[pair] = [True, True, False, True]
            both = pair & vis[:, 2]
            s[both, 2] = f[both, 2]
            valid[both, 2] = True
        self.held[idx] = s
        return s, valid, vis

    def _task_terms(self, err, visible, tissue, clamped) -> dict:
        """The clamping reward terms (``VesselClampingEnv._reward_terms`` but the arm's and the charge)."""
        t = self.template
        e = np.minimum((err / FEATURE_SCALE) ** 2, FEATURE_TERM_CAP)
        return {"features": (((e[:, 0] + e[:, 1]) + e[:, 2]) + e[:, 3]) / 4.0,
                "visibility": 1.0 - visible.sum(axis=1) / 3.0,
                "tissue_force": (tissue / t.tissue_force_limit) ** 2,
                "clamp": np.where(clamped, 1.0, 0.0)}

    def _charge(self, time: np.ndarray, charged: np.ndarray) -> np.ndarray:
        """v2's ``termination`` term (``TerminationCharge.term``) over a batch."""
        c = self.template.termination
        steps = remaining_steps(c.horizon_s, time, c.control_dt)
        if c.charge_steps:
            steps = np.minimum(steps, float(c.charge_steps))
        return np.where(charged, c.per_step * steps, 0.0)

    def _unstable_rows(self, rows, a, reward, truncated, info) -> None:
        """The physics of envs ``rows`` blew up: the last valid observation, truncated, flagged, and the reward of
        a terminating step from the last valid state (``MujocoTaskEnv._unstable_step``); they reset next step."""
        t = self.template
        terms = self._task_terms(info["feature_error"][rows], info["marker_visible"][rows],
                                 info["tissue_force_N"][rows], info["clamped"][rows])
        lat, rate = self.arm.reward_terms(rows, a[:, :6])
        terms.update(lateral_force=lat, action_rate=rate)
        if t.termination is not None:
            terms[TERMINATION] = self._charge(info["time_s"][rows] + t.control_dt, np.ones(len(rows), dtype=bool))
        r = t.rewards.combine_batch(terms)
        ok = np.isfinite(r)
        reward[rows] = np.where(ok, r, 0.0)
        truncated[rows] = True
        for key, v in terms.items():
            info["reward_terms"][key][rows] = np.where(ok, v, 0.0)
        info["sim_unstable"][rows] = True
        info["termination_reason"][rows] = "sim_unstable"
        info["unstable_reason"][rows] = ["MuJoCo warning: " + self.physics.warning_text(i) for i in rows.tolist()]
        info["n_clipped_actions"][rows] = self.n_clipped[rows]
        info["is_success"][rows] = False
        info["success"][rows] = False
        info["clamped"][rows] = False


def make_vessel_clamping_vector_env(num_envs: int = 1, **kwargs):
    """VesselClamping's vector entry point: the native :class:`VesselClampingVectorEnv` for ``obs_mode="features"``
    without spot dropout, the documented ``SyncVectorEnv`` fallback (``VesselClampingSyncVectorEnv``) for the
    endoscope pixels, for ``spot_dropout_prob > 0`` and for the arm's ``action_mode="fulcrum_twist"`` (its Eq. 5
    force loop is the single env's, not batched)."""
    if kwargs.get("obs_mode", "features") != "features" or kwargs.get("spot_dropout_prob", 0.0) or \
            kwargs.get("action_mode") == "fulcrum_twist":
        from surg_envs.vector.fallback import VesselClampingSyncVectorEnv

        return VesselClampingSyncVectorEnv(num_envs, **kwargs)
    return VesselClampingVectorEnv(num_envs, **kwargs)
