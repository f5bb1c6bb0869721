"""Native vector env of SurgEnvs/CleaningSuction-v0/v1/v2 (``obs_mode="features"``): N envs, one ``mujoco.rollout``
call and one compiled liquid call per control step.

The step, batched over the envs:

* the arm (:class:`~surg_envs.vector.batch_arm.BatchArm`): the tip-twist action through ``J_N^{-1}`` (one batched
  solve), the tared F/T wrench, ``J_N``, the closure, the arm's observation blocks, terminations and reward terms;
* the physics (:class:`~surg_envs.vector.batch_physics.BatchPhysics`) with read-out sensors for the cannula's sites
  (nozzle, lasers, LED) and a MuJoCo ``contact`` sensor (``reduce="netforce"``) between the nozzle and the organ,
  whose net force is the single env's ``SuctionPhysics.tissue_force`` (the sum of ``mj_contactForce`` over the
  nozzle-organ contacts, rotated to the world) without reconstructing the contacts;
* the solver warm start of the envs whose nozzle may touch the organ in the next step: ``mujoco.rollout`` returns
  none, and its finite-difference estimate (``batch_physics``) is off by ~``|qacc|`` with the ``implicitfast``
  integrator; the weld's solution does not care to ~1e-13, a contact's does (the nozzle's force drifted by 1e-4 N
  in three steps). For those envs the last substep's ``qacc``, which is the single env's ``qacc_warmstart``, is
  recomputed by one ``mj_forward`` from the state before that substep (``pre_last``/``last_ctrl``; it converges
  to the single env's to ~1e-16). A NumPy bound (nozzle height above the organ's top, plus travel) clears the
  other envs;
* the ray casts: the nozzle's jet and the two laser beams (``mj_ray`` against the organ's geom group) and the
  camera's lines of sight to the spots and the LED. The organ is static and the camera fixed, so one scratch
  ``MjData`` (the template's, after its forward) serves every env with its own ``MjModel`` (its episode's height
  field); with the warm-start forwards above, these are the only per-env MuJoCo calls of a step (MuJoCo has no
  batched ray cast), about six rays per env;
* the liquid (:class:`~surg_envs.physiology.liquid_batch.LiquidBatch`, bit-identical to the single layer), the
  Eq. 6 features with pixel noise and hold (NumPy over the batch), the coverage and liquid maps (one ``bincount``),
  the task terminations, rewards and ``info``.

Each env's noise comes from its own generator in blocks (``vector/base.py: NoiseBlocks``): the single env draws,
per step, the F/T noise (6), the pixel noise (3 x 2, ``rng.normal``: the same stream, scaled) and the encoder noise
(12), nothing else. Resets run the single env's own code (a template env built with the same kwargs, which also
validates them) with the env's generator, then copy its state into the batch rows.

Semantics as ``SyncVectorEnv`` over the single env (autoreset, ``info`` batching, per-env seeding, the same errors);
trajectories equal the single env's to ~1e-11 (the rollout's solver warm start away from the organ:
``batch_physics``; ``tests/test_vector_suction.py`` checks 1e-9 through contacts and resets). A step whose
physics MuJoCo resets ends like the single env's unstable step (last observation, the reward of a terminating step
from the last valid state, truncated, ``sim_unstable``); its ``unstable_reason`` names no MuJoCo warning (the
rollout returns none). Not reproduced from the single env's generic validity check
(``MujocoTaskEnv._invalid_reason``, which only acts on a state its cheap test cannot clear): the runaway speed, the
constraint, passive and actuator force limits and the weld's violation limit (the rollout returns no ``efc_*``);
MuJoCo's own instability resets and non-finite observations or rewards are checked. ``obs_mode="pixels"``
(rendering) is the ``SyncVectorEnv`` fallback (:func:`make_cleaning_suction_vector_env`).
"""

from __future__ import annotations

import mujoco
import numpy as np

from surg_envs.envs import trocar_math as tm
from surg_envs.envs.cleaning_suction import MAX_VERTICES, REF_VOLUME, CleaningSuctionEnv
from surg_envs.geometry.camera import DEFAULT_NEAR
from surg_envs.models.suction import ORGAN_GROUP, build_model, build_spec
from surg_envs.physiology.liquid_batch import LiquidBatch
from surg_envs.tasks.reward_terms import TERMINATION, remaining_steps
from surg_envs.vector.base import NativeVectorEnv, parse_vector_args
from surg_envs.vector.batch_arm import EPISODE_MODEL_FIELDS, BatchArm, arm_readouts
from surg_envs.vector.batch_physics import FULL, BatchPhysics, add_readout_sensors, readout_name, sensor_slice

#: the cannula's sites read each step: the jet and the two beams (origin and +z axis), the LED (position)
EMITTERS = ("cannula_nozzle", "cannula_laser_1", "cannula_laser_2")
LED = "cannula_led"
TISSUE_SENSOR = "_readout_tissue_contact"
_CONTACT_FOUND, _CONTACT_FORCE = 1, 2  # mjtConDataField bits
_REDUCE_NETFORCE = 3
MAX_RANGE = 1.0  # m: LaserSpots' default beam range (the single env's jet and beams)
OCCLUSION_TOLERANCE = 1e-3  # m: LaserSpots' and Camera.unoccluded's default
#: m: an env whose nozzle site is within this (plus twice its travel in a control step) above its organ's highest
#: point gets its solver warm start recomputed exactly (the nozzle sphere reaches 5 mm below the site)
CONTACT_PAD = 0.02


def _readouts() -> list[tuple[str, str, str]]:
    return [("site", s, k) for s in EMITTERS for k in ("pos", "zaxis")] + [("site", LED, "pos")]


def add_tissue_contact_sensor(spec: mujoco.MjSpec, geom1: str, geom2: str, name: str = TISSUE_SENSOR) -> None:
    """A MuJoCo ``contact`` sensor of the contacts between two geoms: ``found`` (how many) and their net force in
    the world frame (``reduce="netforce"``), 4 numbers."""
    s = spec.add_sensor()
    s.name = name
    s.type = mujoco.mjtSensor.mjSENS_CONTACT
    s.objtype, s.objname = mujoco.mjtObj.mjOBJ_GEOM, geom1
    s.reftype, s.refname = mujoco.mjtObj.mjOBJ_GEOM, geom2
    s.intprm = [_CONTACT_FOUND | _CONTACT_FORCE, _REDUCE_NETFORCE, 1]


class _TemplateCleaningSuction(CleaningSuctionEnv):
    """The single env, compiled with the read-out and contact sensors the batch needs (no effect on the dynamics)."""

    def _build_model(self, physics_dt: float) -> mujoco.MjModel:
        spec = build_spec(physics_dt)
        add_readout_sensors(spec, arm_readouts(build_model(physics_dt)) + _readouts())
        add_tissue_contact_sensor(spec, "cannula_nozzle", "organ")
        return spec.compile()


def make_cleaning_suction_vector_env(num_envs: int = 1, **kwargs):
    """CleaningSuction's vector entry point: the native :class:`CleaningSuctionVectorEnv` for the features
    observation, the ``SyncVectorEnv`` fallback (``CleaningSuctionSyncVectorEnv``) for ``obs_mode="pixels"`` and
    for the arm's ``action_mode="fulcrum_twist"`` (its Eq. 5 force loop is the single env's, not batched)."""
    if kwargs.get("obs_mode", "features") == "pixels" or kwargs.get("action_mode") == "fulcrum_twist":
        from surg_envs.vector.fallback import CleaningSuctionSyncVectorEnv

        return CleaningSuctionSyncVectorEnv(num_envs, **kwargs)
    return CleaningSuctionVectorEnv(num_envs, **kwargs)


class CleaningSuctionVectorEnv(NativeVectorEnv):
    """``num_envs`` CleaningSuction envs stepped together (module docstring). Args: ``num_envs``, ``nthread``
    (threads of the rollout pool and of the liquid; default ``min(cpu_count, num_envs)``), ``autoreset_mode`` and
    the single env's kwargs (``obs_mode="features"``). ``reset(options=...)`` takes the single env's options and
    Gymnasium's ``reset_mask``. Rendering is not supported (``vectorization_mode="sync"``)."""

    def __init__(self, num_envs: int = 1, *, nthread: int | None = None, autoreset_mode="next_step",
                 render_mode: str | None = None, **kwargs):
        n, mode, nthread = parse_vector_args(num_envs, autoreset_mode, nthread, render_mode)
        if kwargs.get("obs_mode", "features") != "features":
            raise ValueError(f"obs_mode must be 'features' for the native vector env, got {kwargs['obs_mode']!r} "
                             "(make_cleaning_suction_vector_env falls back to SyncVectorEnv for 'pixels')")
        self.template = t = _TemplateCleaningSuction(**kwargs)
        self._init_base(n, mode, t)
        m = t.model
        self.physics = ph = BatchPhysics(m, n, t.n_substeps, nthread)
        self.arm = BatchArm(t.arm, m, n)
        self.liquid = LiquidBatch(t.liquid, n, nthread=ph.nthread)
        self._emit = [(sensor_slice(m, readout_name(s, "pos")), sensor_slice(m, readout_name(s, "zaxis")))
                      for s in EMITTERS]
        self._led = sensor_slice(m, readout_name(LED, "pos"))
        self._tissue = sensor_slice(m, TISSUE_SENSOR)
        # the scratch data the rays are cast in: the organ's (static) pose and the fixed camera
        self._ray_data = mujoco.MjData(m)
        mujoco.mj_forward(m, self._ray_data)
        self._warm_data = mujoco.MjData(m)
        self._tip_linvel = self.arm.sensor("tool_tip_linvel")
        self._tip_angvel = self.arm.sensor("tool_tip_angvel")
        self.organ_top = np.full(n, np.inf)
        self._mask = np.zeros(6, dtype=np.uint8)
        self._mask[ORGAN_GROUP] = 1
        self._gid = np.zeros(1, dtype=np.int32)
        cam = t.scope.cam_id
        self._cam_pos = self._ray_data.cam_xpos[cam].copy()
        self._cam_mat = self._ray_data.cam_xmat[cam].copy()
        (k00, k01, k02), (_, k11, k12), _ = np.asarray(t.K, dtype=float).tolist()
        self._K = (k00, k01, k02, k11, k12)
        self._hfield = slice(int(m.hfield_adr[t.physics.hfield_id]),
                             int(m.hfield_adr[t.physics.hfield_id] + m.hfield_nrow[t.physics.hfield_id]
                                 * m.hfield_ncol[t.physics.hfield_id]))
        self._k_arm = self.arm.k_noise
        self._k_pix = 6 if t.tracker.pixel_noise_std != 0.0 else 0
        self._init_noise(self._k_arm + self._k_pix)
        nb = t.map_shape[0] * t.map_shape[1]
        shape = t.liquid.shape
        self._nb = nb
        self.region_mask = np.zeros((n,) + shape, dtype=bool)
        self.cell_block = np.full((n,) + shape, -1, dtype=np.int64)
        self.n_region_block = np.zeros((n, nb))
        self.outline = np.zeros((n, 2 * MAX_VERTICES))
        self.outline_n = np.zeros(n)
        f = lambda dtype=float: np.zeros(n, dtype=dtype)  # noqa: E731
        self.coverage, self.cov_rewarded, self.spilled = f(), f(), f()
        self.jet_missed, self.jetted = f(), f()
        self.tissue_force, self.max_tissue, self.nozzle_distance = f(), f(), f()
        self.sucking, self.finished, self.just_finished = f(bool), f(bool), f(bool)
        self.success, self.cost = f(bool), f()
        self.impact = np.zeros((n, 3))
        self.has_impact = f(bool)
        self.pump = f()
        self.steps = f(np.int64)
        self.n_clipped = f(np.int64)
        self.held = np.zeros((n, 4))  # the feature tracker's held values
        self._weights = t.rewards.weights
        self._weights_dict = dict(t.rewards.weights)

    # ------------------------------------------------------------- reset
    def _reset_one(self, i: int, options: dict) -> None:
        """Reset env ``i`` with the single env's code (template) and env ``i``'s generator; load the batch rows."""
        obs, info = self._template_reset(i, options, EPISODE_MODEL_FIELDS)
        t, ph = self.template, self.physics
        ph.models[i].hfield_data[self._hfield] = t.model.hfield_data[self._hfield]
        self.arm.load_row(i, t.arm)
        self.arm.measure(np.array([i]), ph.sensordata[[i]])
        self.liquid.load(i, t.liquid)
        self.organ_top[i] = float(t.liquid.z.max())
        self.region_mask[i] = t._region_mask
        self.cell_block[i] = t._cell_block
        self.n_region_block[i] = t._n_region_block
        k = len(t._region)
        self.outline[i] = np.vstack([t._region, np.repeat(t._region[-1:], MAX_VERTICES - k, axis=0)]).ravel()
        self.outline_n[i] = k
        self.coverage[i] = t._coverage
        self.cov_rewarded[i] = t._cov_rewarded
        self.spilled[i] = t._spilled
        self.jet_missed[i], self.jetted[i] = t.jet_missed, t.jetted
        self.tissue_force[i], self.max_tissue[i] = t._tissue_force, t._max_tissue
        self.nozzle_distance[i] = t._nozzle_distance
        self.has_impact[i] = t._impact is not None
        self.impact[i] = t._impact if t._impact is not None else 0.0
        self.sucking[i], self.finished[i], self.just_finished[i] = t._sucking_tissue, t._finished, t._just_finished
        self.success[i], self.cost[i] = t._success, t._cost
        self.pump[i] = t._pump
        self.steps[i] = 0
        self.n_clipped[i] = 0
        self.held[i] = t.tracker._last
        self._obs[i] = obs
        self._store_info(i, info)

    # ------------------------------------------------------------- sensing
    def _cast(self, idx: np.ndarray, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """``(len(idx), k)`` distances of the rays ``origins``/``dirs`` ``(len(idx), k, 3)`` to env ``idx``'s organ
        (``mj_ray``, organ geom group only; -1 where they miss)."""
        out = np.empty(origins.shape[:2])
        models, data, mask, gid = self.physics.models, self._ray_data, self._mask, self._gid
        for r, i in enumerate(idx.tolist()):
            mi = models[i]
            for k in range(origins.shape[1]):
                out[r, k] = mujoco.mj_ray(mi, data, origins[r, k], dirs[r, k], mask, 1, -1, gid)
        return out

    def _project(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``Camera.project_rows`` over a batch of world points ``(..., 3)``: pixels ``(..., 2)``, in-front flags and
        in-image flags (the same arithmetic, elementwise)."""
        cx, cy, cz = self._cam_pos.tolist()
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = self._cam_mat.tolist()
        k00, k01, k02, k11, k12 = self._K
        dx, dy, dz = p[..., 0] - cx, p[..., 1] - cy, p[..., 2] - cz
        depth = -(dx * r02 + dy * r12 + dz * r22)
        front = depth > DEFAULT_NEAR
        safe = np.where(front, depth, 1.0)
        x = dx * r00 + dy * r10 + dz * r20
        y = -(dx * r01 + dy * r11 + dz * r21)
        u = k00 * x / safe + k01 * y / safe + k02
        v = k11 * y / safe + k12
        t = self.template
        ok = front & (0.0 <= u) & (u < t.scope.width) & (0.0 <= v) & (v < t.scope.height)
        return np.stack([u, v], axis=-1), front, ok

    def _unoccluded(self, idx: np.ndarray, points: np.ndarray, check: np.ndarray) -> np.ndarray:
        """``Camera.unoccluded_rows`` against the organ for the points ``(len(idx), k, 3)`` where ``check``."""
        c = self._cam_pos
        d = points - c
        dist = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2])
        out = np.ones(check.shape, dtype=bool)
        rows, ks = np.nonzero(check & (dist >= 1e-9))
        models, data, mask, gid = self.physics.models, self._ray_data, self._mask, self._gid
        for r, k in zip(rows.tolist(), ks.tolist()):
            dd = dist[r, k]
            direction = np.array((d[r, k, 0] / dd, d[r, k, 1] / dd, d[r, k, 2] / dd))
            hit = mujoco.mj_ray(models[idx[r]], data, c, direction, mask, 1, -1, gid)
            out[r, k] = not (0.0 <= hit < dd - OCCLUSION_TOLERANCE)
        return out

    def _measure(self, idx: np.ndarray) -> None:
        """The single env's ``_measure`` and ``_marker_pixels``: the jet and beam casts, the spots' and the LED's
        images and visibility, the tissue contact force."""
        sd = self.physics.sensordata[idx]
        origins = np.stack([sd[:, p] for p, _ in self._emit], axis=1)  # (n, 3, 3)
        dirs = np.stack([sd[:, z] for _, z in self._emit], axis=1)
        dist = self._cast(idx, origins, dirs)
        hit = (0.0 <= dist) & (dist <= MAX_RANGE)
        pts = np.where(hit[..., None], origins + np.where(hit, dist, 0.0)[..., None] * dirs, origins)
        self.nozzle_distance[idx] = np.where(hit[:, 0], dist[:, 0], -1.0)
        self.has_impact[idx] = hit[:, 0]
        self.impact[idx] = pts[:, 0]
        markers = np.concatenate([pts[:, 1:], sd[:, self._led][:, None]], axis=1)  # p1, p2 spots, p3 LED
        uv, front, in_image = self._project(markers)
        in_image[:, :2] &= hit[:, 1:]
        self._marker_uv = np.where(front[..., None], uv, 0.0)  # no image: NaN in the single env, then 0
        self._marker_vis = in_image & self._unoccluded(idx, markers, in_image)
        f = sd[:, self._tissue]
        force = np.sqrt(f[:, 1] * f[:, 1] + f[:, 2] * f[:, 2] + f[:, 3] * f[:, 3])
        self.tissue_force[idx] = np.where(f[:, 0] > 0, force, 0.0)
        self.max_tissue[idx] = np.maximum(self.max_tissue[idx], self.tissue_force[idx])

    def _features(self, idx: np.ndarray, noise: np.ndarray):
        """``LaserFeatureTracker.measure_rows`` over the batch: noisy marker images, Eq. 6 with the hold."""
        t = self.template.tracker
        uv, vis = self._marker_uv, self._marker_vis
        if self._k_pix:
            noisy = uv + (0.0 + t.pixel_noise_std * noise.reshape(-1, 3, 2))
        else:
            noisy = uv
        noisy = np.where(vis[..., None], noisy, 0.0)
        (u1, v1), (u2, v2), (u3, v3) = (noisy[:, k].T for k in range(3))
        du, dv = u2 - u1, v2 - v1
        pair = vis[:, 0] & vis[:, 1] & (np.sqrt(du * du + dv * dv) >= t.min_separation_px)
        led = pair & vis[:, 2]
        s = self.held[idx].copy() if t.hold == "last" else np.zeros((len(idx), 4))
        with np.errstate(invalid="ignore", divide="ignore"):
            alpha = np.abs(du * (v3 - v1) - dv * (u3 - u1)) / np.hypot(du, dv)
        s[:, 0] = np.where(pair, 0.5 * (u1 + u2), s[:, 0])
        s[:, 1] = np.where(pair, 0.5 * (v1 + v2), s[:, 1])
        s[:, 3] = np.where(pair, np.arctan2(dv, du), s[:, 3])
        s[:, 2] = np.where(led, alpha, s[:, 2])
        self.held[idx] = s
        valid = np.stack([pair, pair, led, pair], axis=1)
        return s, valid, noisy

    def _maps(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The coverage and liquid maps of envs ``idx`` (the single env's ``_maps``; one ``bincount`` each)."""
        n, nb, lq = len(idx), self._nb, self.liquid
        blocks = self.cell_block[idx]
        offset = (np.arange(n) * nb)[:, None, None]
        clean = self.region_mask[idx] & (lq.c[idx] < lq.clean_threshold)
        n_clean = np.bincount((blocks + offset)[clean], minlength=n * nb).reshape(n, nb)
        nr = self.n_region_block[idx]
        cov = np.where(nr > 0, n_clean / np.maximum(nr, 1), -1.0)
        seen = blocks >= 0
        vol = np.bincount((blocks + offset)[seen], weights=lq.depth[idx][seen], minlength=n * nb).reshape(n, nb)
        return cov, vol * (lq.cell_area * 1e9)

    def _observe(self, idx: np.ndarray) -> np.ndarray:
        t = self.template
        lay = t.layout
        sl = lay.slices
        n = len(idx)
        normals = self._step_noise(idx) if (self._k_arm + self._k_pix) else np.zeros((n, 0))
        k_ft = 6 if t.arm.ft_sensor._noisy else 0
        arm_normals = np.concatenate([normals[:, :k_ft], normals[:, k_ft + self._k_pix:]], axis=1)
        obs = np.zeros((n, lay.size), dtype=np.float32)
        arm = self.arm
        arm.write_sensor(obs, sl, idx, arm_normals)
        s, valid, points = self._features(idx, normals[:, k_ft:k_ft + self._k_pix])
        obs[:, sl["features"]] = s
        obs[:, sl["feature_valid"]] = valid
        obs[:, sl["led_pixel"]] = points[:, 2]
        obs[:, sl["pump"]] = self.pump[idx][:, None]
        obs[:, sl["time_fraction"]] = np.minimum(self.physics.time[idx] / t.horizon_s, 1.0)[:, None]
        obs[:, sl["outline_n"]] = self.outline_n[idx][:, None]
        obs[:, sl["outline"]] = self.outline[idx]
        cov, vol = self._maps(idx)
        obs[:, sl["coverage_map"]] = cov
        obs[:, sl["liquid_map"]] = vol
        arm.write_kinematics(obs, sl, idx, self.physics.state[idx], arm_normals)
        np.clip(obs, lay.low, lay.high, out=obs)
        return obs

    # ------------------------------------------------------------- liquid accounting
    def _spilled_volume(self, idx, spill_outside):
        lq = self.liquid
        return (spill_outside + lq.counter("liquid_outflow")[idx] + lq.counter("jet_off_patch")[idx]
                + self.jet_missed[idx])

    def _in_patient(self, idx, volume):
        lq = self.liquid
        return volume + lq.counter("liquid_outflow")[idx] + lq.counter("jet_off_patch")[idx] + self.jet_missed[idx]

    # ---------------------------------------------------------------- step
    def _step_rows(self, idx, a, reward, terminated, truncated, info) -> None:
        a = self._clip_actions(idx, a)
        t = self.template
        ph, arm = self.physics, self.arm
        cmd, saturated = arm.joint_command(a[:, :6], idx)
        ph.ctrl[np.ix_(idx, arm.act)] = cmd
        self.pump[idx] = a[:, 6]
        t_before = ph.time[idx].copy()
        stable = ph.step(idx)
        bad, good = idx[~stable], idx[stable]
        if len(bad):
            self._unstable_rows(bad, a[~stable], t_before[~stable] + t.control_dt, reward, truncated, info)
        if not len(good):
            return
        a, saturated = a[stable], saturated[stable]
        self.steps[good] += 1
        self._exact_warmstart(good)
        arm.measure(good, ph.sensordata[good])
        self._measure(good)
        self._step_liquid(good)
        tissue = self.tissue_force[good]
        cost = (arm.cost(good) > 0) | (tissue > t.tissue_force_limit) | self.sucking[good]
        self.cost[good] = cost.astype(float)
        self.success[good] &= ~cost
        obs = self._observe(good)
        lq = self.liquid
        volume = lq.volume(good)
        spill_outside = lq.spill_outside(self.region_mask[good], good)
        jetted = self.jetted[good]
        in_patient = self._in_patient(good, volume)
        spilled = self._spilled_volume(good, spill_outside)
        with np.errstate(invalid="ignore", divide="ignore"):
            residual = np.where(jetted > 0, np.minimum(1.0, in_patient / jetted), 0.0)
            spill_frac = np.where(jetted > 0, spilled / jetted, 0.0)
        coverage = self.coverage[good]
        sucked = lq.counter("liquid_sucked")[good]
        # terminations (the single env's _termination_reason, in its order)
        fin = (~self.finished[good] & (self.pump[good] == 0.0) & (sucked > 0) & (coverage >= t.coverage_goal)
               & (residual <= t.residual_goal))
        self.finished[good] |= fin
        self.just_finished[good] |= fin
        code = arm.termination_codes(good, ph.state[good])
        reasons = np.asarray(tm.TERMINATION_REASONS, dtype=object)[code]
        reasons[tissue > t.hard_tissue_force_limit] = "tissue_force_limit"
        reasons[fin] = "finished"
        term = reasons != ""
        # rewards (the single env's _reward_terms)
        d_spill = spilled - self.spilled[good]
        self.spilled[good] = spilled
        cleaning = coverage - self.cov_rewarded[good]
        self.cov_rewarded[good] = coverage
        finished_term = self.just_finished[good].astype(float)
        self.just_finished[good] = False
        lat, rate = arm.reward_terms(good, a[:, :6])
        pump = self.pump[good]
        terms = {"cleaning": cleaning, "residual_liquid": in_patient / REF_VOLUME * t.control_dt,
                 "spill": d_spill / REF_VOLUME, "tissue_force": (tissue / t.tissue_force_limit) ** 2,
                 "tissue_suction": np.where(self.sucking[good], np.abs(pump), 0.0), "finished": finished_term,
                 "time": np.ones(len(good)), "lateral_force": lat, "action_rate": rate}
        if "dirty" in self._weights:
            terms["dirty"] = 1.0 - coverage
        time = ph.time[good]
        if t.termination is not None:
            terms[TERMINATION] = self._termination_term(time, term & ~fin)
        rew = t.rewards.combine_batch(terms)
        finite = np.isfinite(rew) & np.isfinite(obs).all(axis=1)
        if not finite.all():  # a non-finite observation or reward: the single env's unstable step, from the last
            nf = ~finite      # valid state (its info rows are still the last step's)
            self._unstable_rows(good[nf], a[nf], t_before[stable][nf] + t.control_dt, reward, truncated, info)
            good, a, saturated, obs, rew, term, reasons, time = (x[finite] for x in (
                good, a, saturated, obs, rew, term, reasons, time))
            terms = {k: v[finite] for k, v in terms.items()}
            tissue, coverage, residual, spill_frac = tissue[finite], coverage[finite], residual[finite], \
                spill_frac[finite]
            jetted, volume, sucked, pump, fin = jetted[finite], volume[finite], sucked[finite], pump[finite], \
                fin[finite]
        horizon = (self.steps[good] >= t._horizon_steps) & ~term
        reasons[horizon] = "horizon"
        self._obs[good] = obs
        reward[good] = rew
        terminated[good] = term
        truncated[good] = horizon
        arm.write_info(info, good, ph.state[good], saturated)
        info["coverage"][good] = coverage
        info["residual_liquid"][good] = residual
        info["spill_outside_region"][good] = spill_frac
        info["liquid_jetted_m3"][good] = jetted
        info["liquid_supplied_m3"][good] = lq.counter("liquid_in")[good]
        info["liquid_on_surface_m3"][good] = volume
        info["liquid_sucked_m3"][good] = sucked
        info["liquid_outflow_m3"][good] = lq.counter("liquid_outflow")[good]
        info["jet_missed_m3"][good] = self.jet_missed[good] + lq.counter("jet_off_patch")[good]
        info["tissue_force_N"][good] = tissue
        info["max_tissue_force_N"][good] = self.max_tissue[good]
        info["sucking_tissue"][good] = self.sucking[good]
        info["nozzle_distance_m"][good] = self.nozzle_distance[good]
        info["pump"][good] = pump
        info["cost"][good] = self.cost[good]
        info["success"][good] = fin & self.success[good]
        info["finished"][good] = self.finished[good]
        self._write_step_end(info, good, time, terms, reasons, self.n_clipped[good])
        info["is_success"][good] = False  # CleaningSuction counts no truncated episode as a success

    def _exact_warmstart(self, idx: np.ndarray) -> None:
        """Recompute the solver warm start of the envs ``idx`` whose nozzle may touch the organ in the next control
        step: the last substep's ``qacc`` by ``mj_forward`` from the state before it (module docstring)."""
        ph = self.physics
        sd = ph.sensordata[idx]
        v, w = sd[:, self._tip_linvel], sd[:, self._tip_angvel]
        travel = 2.0 * (np.sqrt((v * v).sum(axis=1)) + 0.05 * np.sqrt((w * w).sum(axis=1))) * self.template.control_dt
        z = sd[:, self._emit[0][0]][:, 2]
        near = idx[z - self.organ_top[idx] < CONTACT_PAD + travel]
        d = self._warm_data
        for i in near.tolist():
            mi = ph.models[i]
            mujoco.mj_setState(mi, d, ph.pre_last[i], FULL)
            mujoco.mj_setState(mi, d, ph.last_ctrl[i], ph.control_spec)
            d.qacc_warmstart[:] = ph.warmstart[i]
            mujoco.mj_forward(mi, d)
            ph.warmstart[i] = d.qacc

    def _termination_term(self, time: np.ndarray, charged: np.ndarray) -> np.ndarray:
        """``TerminationCharge.term`` over the batch."""
        c = self.template.termination
        n = remaining_steps(c.horizon_s, time, c.control_dt)
        if c.charge_steps:
            n = np.minimum(n, float(c.charge_steps))
        return np.where(charged, c.per_step * n, 0.0)

    def _step_liquid(self, idx: np.ndarray) -> None:
        """The single env's ``_step_liquid``: the pump's jet or suction at the nozzle-axis impact, one batch step."""
        t = self.template
        dt = t.control_dt
        pump = self.pump[idx]
        has = self.has_impact[idx]
        impact = self.impact[idx]
        flow = pump * t.max_flow
        irrigating = pump > 0
        self.jetted[idx] += np.where(irrigating, flow * dt, 0.0)
        self.jet_missed[idx] += np.where(irrigating & ~has, flow * dt, 0.0)
        jet = np.zeros((len(idx), 3))
        on = irrigating & has
        jet[on, :2] = impact[on, :2]
        jet[on, 2] = flow[on]
        sucking = pump < 0
        self.sucking[idx] = sucking & (self.tissue_force[idx] > t.contact_threshold)
        suck = sucking & has & (self.nozzle_distance[idx] <= t.suction_reach)
        suction = np.zeros((len(idx), 3))
        suction[suck, :2] = impact[suck, :2]
        suction[suck, 2] = -pump[suck] * t.suction_rate
        self.liquid.step(dt, idx, jet, suction)
        self.coverage[idx] = self.liquid.coverage(self.region_mask[idx], idx)

    def _unstable_rows(self, rows, a, time, reward, truncated, info) -> None:
        """The physics of envs ``rows`` blew up: last valid observation, the reward of a terminating step from the
        last valid state (``MujocoTaskEnv._unstable_step``), truncated, flagged; the envs reset on the next step."""
        t = self.template
        lq = self.liquid
        last = self._info.arrays
        volume = lq.volume(rows)
        spilled = self._spilled_volume(rows, lq.spill_outside(self.region_mask[rows], rows))
        d_spill = spilled - self.spilled[rows]
        self.spilled[rows] = spilled
        cleaning = last["coverage"][rows] - self.cov_rewarded[rows]
        self.cov_rewarded[rows] = last["coverage"][rows]
        finished_term = self.just_finished[rows].astype(float)
        self.just_finished[rows] = False
        lat, rate = self.arm.reward_terms(rows, a[:, :6])
        tissue = self.tissue_force[rows]
        terms = {"cleaning": cleaning, "residual_liquid": self._in_patient(rows, volume) / REF_VOLUME * t.control_dt,
                 "spill": d_spill / REF_VOLUME, "tissue_force": (tissue / t.tissue_force_limit) ** 2,
                 "tissue_suction": np.where(self.sucking[rows], np.abs(self.pump[rows]), 0.0),
                 "finished": finished_term, "time": np.ones(len(rows)), "lateral_force": lat, "action_rate": rate}
        if "dirty" in self._weights:
            terms["dirty"] = 1.0 - last["coverage"][rows]
        if t.termination is not None:
            terms[TERMINATION] = self._termination_term(time, np.ones(len(rows), dtype=bool))
        rew = t.rewards.combine_batch(terms)
        ok = np.isfinite(rew)
        reward[rows] = np.where(ok, rew, 0.0)
        for k, v in terms.items():
            info["reward_terms"][k][rows] = np.where(ok, v, 0.0)
        truncated[rows] = True
        info["sim_unstable"][rows] = True
        info["termination_reason"][rows] = "sim_unstable"
        info["unstable_reason"][rows] = "MuJoCo reset the state (rollout)"
        info["n_clipped_actions"][rows] = self.n_clipped[rows]
        info["is_success"][rows] = False
        info["success"][rows] = False

    def close(self, **kwargs):
        self.liquid.close()
        super().close(**kwargs)
