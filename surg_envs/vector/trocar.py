"""Native vector env of SurgEnvs/TrocarTeleop-v0/-v1: N envs, one ``mujoco.rollout`` call per control step.

The step is batched end to end: the tip-twist action mapping (Eq. 4's ``J_N^{-1}``, one batched LAPACK solve),
the physics (:class:`~surg_envs.vector.batch_physics.BatchPhysics`), the F/T wrench with the tool-weight tare, the
Jacobian for the next action, the observation, the terminations, the reward terms and ``info``, all with the
batched functions the single env also calls (``surg_envs/envs/trocar_math.py``). Each env's observation noise
comes from its own generator (per-env seeding: env ``i`` draws exactly the numbers the single env seeded alike
would draw), in blocks of steps (``vector/base.py: NoiseBlocks``): one array gather a step.

Resets reuse the single env's own code: a template :class:`TrocarTeleopEnv` (built with the same kwargs, so it
also validates them and raises the same errors) runs the episode draw, the inverse kinematics and the settle for
the env being reset with that env's generator; its state, model parameters and per-episode draws are then copied
into the batch arrays. Resets are rare (one per episode), steps are not.
"""

from __future__ import annotations

import mujoco
import numpy as np

from surg_envs.envs import trocar_math as tm
from surg_envs.envs.trocar_teleop import TrocarTeleopEnv
from surg_envs.tasks.surgeon_commands import command_values
from surg_envs.vector.base import NativeVectorEnv, parse_vector_args
from surg_envs.vector.batch_arm import EPISODE_MODEL_FIELDS, BatchArm, compile_with_arm_readouts
from surg_envs.vector.batch_physics import BatchPhysics


class _TemplateTrocarTeleop(TrocarTeleopEnv):
    """The single env, compiled with the read-out sensors the batch needs (they do not act on the dynamics)."""

    def _load_model(self, xml_name: str) -> mujoco.MjModel:
        return compile_with_arm_readouts(xml_name)


class TrocarTeleopVectorEnv(NativeVectorEnv):
    """``num_envs`` TrocarTeleop envs stepped together (``gymnasium.make_vec(id, num_envs=N,
    vectorization_mode="vector_entry_point")``).

    Same semantics as ``SyncVectorEnv`` over the single env: Gymnasium 1.x autoreset (``autoreset_mode``
    ``"next_step"``, the default, or ``"same_step"`` with ``info["final_obs"]``/``info["final_info"]``), ``info``
    batched with ``_key`` masks, env ``i`` seeded with ``seed + i`` (or ``seed[i]``), identical trajectories to the
    single env for the same seeds (to ~1e-13: the rollout's solver warm start, ``J_N``'s solve and the hypotenuse
    differ from the single env's in the last bits), the same bad-input errors. ``reset(options=...)`` takes the
    single env's options (applied to every env reset) and Gymnasium's ``reset_mask``.

    Args: ``num_envs``, ``nthread`` (threads of the rollout pool; default ``min(cpu_count, num_envs)``),
    ``autoreset_mode``, and the single env's kwargs. Rendering is not supported (use
    ``vectorization_mode="sync"``).
    """

    def __init__(self, num_envs: int = 1, *, nthread: int | None = None, autoreset_mode="next_step",
                 render_mode: str | None = None, **kwargs):
        n, mode, nthread = parse_vector_args(num_envs, autoreset_mode, nthread, render_mode)
        self.template = t = _TemplateTrocarTeleop(**kwargs)
        self._init_base(n, mode, t)
        arm = t.arm
        self.physics = BatchPhysics(t.model, self.num_envs, t.n_substeps, nthread)
        n = self.num_envs
        self.arm = BatchArm(arm, t.model, n)
        self._k_noise = self.arm.k_noise
        self._init_noise(self._k_noise)
        self._linvel, self._angvel = self.arm.sensor("tool_tip_linvel"), self.arm.sensor("tool_tip_angvel")
        # per-env episode arrays
        self._freq, self._phase, self._weight = np.zeros((n, 4, 3)), np.zeros((n, 4, 3)), np.zeros((n, 4, 3))
        self.achieved = np.zeros((n, 4))
        self.w_star = np.zeros((n, 4))
        self.w_active = np.zeros((n, 4))
        self.success = np.ones(n, dtype=bool)
        self.n_clipped = np.zeros(n, dtype=np.int64)
        self._weights = t.rewards.weights

    # ------------------------------------------------------------- helpers
    def _reset_one(self, i: int, options: dict) -> None:
        """Reset env ``i`` with the single env's code (template) and env ``i``'s generator; load the batch rows."""
        t = self.template
        t._achieved = self.achieved[i].copy()  # the single env's reset info reports the last achieved command
        obs, info = self._template_reset(i, options, EPISODE_MODEL_FIELDS)
        self.arm.load_row(i, t.arm)
        c = t.command
        self._freq[i], self._phase[i], self._weight[i] = c._freq, c._phase, c._weight
        self.w_star[i] = t._w_star
        self.w_active[i] = t._w_active
        self.success[i] = True
        self.n_clipped[i] = 0
        self._measure(np.array([i]))
        self._obs[i] = obs
        self._store_info(i, info)

    def _measure(self, idx: np.ndarray) -> None:
        """Read the last substep's sensors of envs ``idx``: the arm's (:meth:`BatchArm.measure`) and the tip twist."""
        sd = self.physics.sensordata[idx]
        self.arm.measure(idx, sd)
        self.achieved[idx, 0] = sd[:, self._linvel][:, 2]
        self.achieved[idx, 1:] = sd[:, self._angvel]

    def _observe(self, idx: np.ndarray) -> np.ndarray:
        """Fresh observations of envs ``idx`` (float32, clipped to the space), drawing their noise."""
        t = self.template
        lay = t.layout
        sl = lay.slices
        n = len(idx)
        k = self._k_noise
        normals = self._step_noise(idx) if k else np.zeros((n, 0))
        obs = np.empty((n, lay.size), dtype=np.float32)
        arm = self.arm
        arm.write_sensor(obs, sl, idx, normals)
        obs[:, sl["command"]] = self.w_star[idx]
        st = self.physics.state[idx]
        arm.write_kinematics(obs, sl, idx, st, normals)
        if t.privileged:
            arm.write_privileged(obs, sl, idx, st)
        np.clip(obs, lay.low, lay.high, out=obs)
        return obs

    # ---------------------------------------------------------------- step
    def _step_rows(self, idx, a, reward, terminated, truncated, info) -> None:
        a = self._clip_actions(idx, a)
        t = self.template
        ph = self.physics
        cmd, saturated = self.arm.joint_command(a, idx)
        ph.ctrl[np.ix_(idx, self.arm.act)] = cmd
        self.w_active[idx] = self.w_star[idx]
        stable = ph.step(idx)
        bad = idx[~stable]
        good = idx[stable]
        if len(bad):
            self._unstable_rows(bad, truncated, info)
        if not len(good):
            return
        a = a[stable]
        self._measure(good)
        cost = self.arm.cost(good)
        self.success[good] &= cost == 0.0
        time = ph.time[good]
        self.w_star[good] = command_values(t.command.profile, t.command.amplitude, t.command.period, time,
                                           self._freq[good], self._phase[good], self._weight[good])
        self._obs[good] = self._observe(good)
        st = ph.state[good]
        code = self.arm.termination_codes(good, st)
        term = code > 0
        lat, rate = self.arm.reward_terms(good, a)
        terms = {"alive": np.ones(len(good)), "tracking": tm.tracking_term(self.achieved[good], self.w_active[good],
                                                                         t._inv_tracking_scale),
                 "lateral_force": lat, "action_rate": rate}
        reward[good] = t.rewards.combine_batch(terms)
        horizon = (time >= t.horizon_s - 1e-9) & ~term
        reasons = np.asarray(tm.TERMINATION_REASONS, dtype=object)[code]
        reasons[horizon] = "horizon"
        terminated[good] = term
        truncated[good] = horizon
        # info rows
        self.arm.write_info(info, good, st, saturated[stable])
        info["command"][good] = self.w_star[good]
        info["achieved_command"][good] = self.achieved[good]
        info["executed_command"][good] = self.w_active[good]
        info["cost"][good] = cost
        info["success"][good] = self.success[good]
        self._write_step_end(info, good, time, terms, reasons, self.n_clipped[good])
        info["is_success"][good] = horizon & self.success[good]

    def _unstable_rows(self, rows, truncated, info) -> None:
        """The physics of envs ``rows`` blew up: last valid observation, reward 0, truncated, flagged (as the
        single env's ``_unstable_step``); the envs reset on the next step."""
        truncated[rows] = True
        info["sim_unstable"][rows] = True
        info["termination_reason"][rows] = "sim_unstable"
        for v in info["reward_terms"].values():
            v[rows] = 0.0
        info["n_clipped_actions"][rows] = self.n_clipped[rows]
        info["is_success"][rows] = False
        info["success"][rows] = self.success[rows]
        info["executed_command"][rows] = self.w_active[rows]

