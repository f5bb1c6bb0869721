"""A thin MuJoCo base for the suite's environments.

It owns what every env needs and nothing task-specific: loading the MJCF from package data, stepping the physics
several substeps per control step with instability detection, the ``reset``/``step`` skeleton with its shared
``info`` keys, headless rendering (shadows and reflections off), pickling/deep-copying (the renderer is dropped and
rebuilt lazily) and the declared ``policy_params()`` contract. Task logic lives in the subclasses, in small hooks
as in Gymnasium's MuJoCo envs:

``_reset_task(options)`` -> ``_apply_action(a)`` -> physics -> ``_after_physics()`` -> ``_observation()`` ->
``_info()`` -> ``_termination_reason(info)`` -> ``_reward_terms(info, terminated)`` -> ``_truncation_reason()``.
"""

from __future__ import annotations

import math
from importlib import resources

import gymnasium as gym
import mujoco
import numpy as np

from surg_envs.envs.obs_layout import ObsLayout
from surg_envs.tasks.reward_terms import RewardTerms
from surg_envs.validation import check_action, check_choice, check_number

RENDER_MODES = ("rgb_array", "depth_array")


def load_model(xml_name: str) -> mujoco.MjModel:
    """Compile an MJCF file shipped in ``surg_envs/models/assets``."""
    path = resources.files("surg_envs.models") / "assets" / xml_name
    with resources.as_file(path) as p:
        return mujoco.MjModel.from_xml_path(str(p))


def substeps_for(control_freq: float, physics_dt: float) -> int:
    """Number of physics steps per control step; the control period must be an integer multiple of ``physics_dt``.

    Raises ``ValueError`` naming ``control_freq`` or ``physics_dt`` otherwise.
    """
    physics_dt = check_number("physics_dt", physics_dt, 1e-5, 0.002)
    control_freq = check_number("control_freq", control_freq, 1.0, 1.0 / physics_dt)
    ratio = 1.0 / (control_freq * physics_dt)
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > 1e-6 * max(1.0, ratio):
        raise ValueError(
            f"control_freq={control_freq:g} Hz gives a control period of {1.0 / control_freq:g} s, which must be an "
            f"integer multiple of physics_dt={physics_dt:g} s (valid control_freq: 1/(k*physics_dt) for integer "
            f"k >= 1, e.g. {1.0 / (5 * physics_dt):g} or {1.0 / (10 * physics_dt):g} Hz)"
        )
    return n


class MujocoTaskEnv(gym.Env):
    """Base class: model, data, substepping, instability flag, the step/reset skeleton, rendering, pickling.

    Subclasses call ``super().__init__(xml_name, ...)``, set ``self.layout`` (an :class:`ObsLayout`),
    ``self.rewards`` (:class:`RewardTerms`), ``self.horizon_s`` and the spaces, and implement the hooks.
    Every ``info`` carries ``reward_terms``, ``reward_weights``, ``termination_reason``, ``sim_unstable``,
    ``n_clipped_actions`` and ``is_success`` (True only on the last step of a successful episode), with the same
    keys at reset, at every step and on an unstable step. A step whose physics goes unstable ends the episode (truncated) with the last valid
    observation, reward 0 and ``termination_reason = "sim_unstable"``.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 100}
    layout: ObsLayout
    rewards: RewardTerms
    horizon_s: float
    action_mode: str

    def __init__(self, xml_name: str, control_freq: float, physics_dt: float, render_mode: str | None = None,
                 width: int = 640, height: int = 480, camera: str | None = None):
        if render_mode is not None:
            check_choice("render_mode", render_mode, RENDER_MODES)
        self.render_mode = render_mode
        self.n_substeps = substeps_for(control_freq, physics_dt)
        self.control_dt = self.n_substeps * physics_dt
        self.width = int(check_number("width", width, 16, 4096))
        self.height = int(check_number("height", height, 16, 4096))
        self.model = self._load_model(xml_name)
        self.model.opt.timestep = physics_dt
        self.model.vis.global_.offwidth = max(self.width, int(self.model.vis.global_.offwidth))
        self.model.vis.global_.offheight = max(self.height, int(self.model.vis.global_.offheight))
        if camera is not None and mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            names = [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(self.model.ncam)]
            raise ValueError(f"camera must be one of {names}, got {camera!r}")
        self.camera = camera
        self.data = mujoco.MjData(self.model)
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / self.control_dt)))
        self._renderer = None
        self._warning_count = 0
        self._n_clipped = 0
        self._last_obs = None
        self._last_info: dict = {}

    def _load_model(self, xml_name: str) -> mujoco.MjModel:
        """Compile the scene (the native vector envs override this to add read-out sensors)."""
        return load_model(xml_name)

    # ------------------------------------------------------------ the contract
    def policy_params(self) -> dict:
        """Static, public facts a controller may use, and nothing it should estimate: ``control_dt`` (s),
        ``obs_layout`` (block name -> ``(start, stop)``), ``action_mode``, plus the env's own keys
        (:meth:`_policy_params`). Controllers (``baselines/``) see only this and the observation."""
        return {"control_dt": self.control_dt, "obs_layout": self.layout.ranges(), "action_mode": self.action_mode,
                **self._policy_params()}

    def _policy_params(self) -> dict:
        return {}

    # -------------------------------------------------------------- skeleton
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._n_clipped = 0
        self._reset_task(dict(options or {}))
        obs = self._observation()
        info = self._info()
        info.update(reward_terms=self.rewards.zero_terms(), reward_weights=dict(self.rewards.weights),
                    termination_reason="", n_clipped_actions=self._n_clipped, is_success=False)
        self._last_obs, self._last_info = obs, info
        return obs, info

    def step(self, action):
        self._apply_action(self._clip_action(action))
        if not self._step_physics():
            return self._unstable_step()
        self._after_physics()
        obs = self._observation()
        info = self._info()
        reason = self._termination_reason(info)
        terminated = bool(reason)
        terms = self._reward_terms(info, terminated)
        reward = self.rewards.combine(terms)
        truncated = False
        if not terminated:
            reason = self._truncation_reason()
            truncated = bool(reason)
        info.update(reward_terms=terms, reward_weights=dict(self.rewards.weights), termination_reason=reason,
                    n_clipped_actions=self._n_clipped,
                    is_success=bool(truncated and self._episode_succeeded(info, reason)))
        self._last_obs, self._last_info = obs, info
        return obs, reward, terminated, truncated, info

    def _episode_succeeded(self, info: dict, reason: str) -> bool:
        """Whether an episode that ends now, truncated for ``reason``, counts as a success
        (``info["is_success"]``, read by SB3 and rl-zoo3 at episode end; False on every other step)."""
        return False

    def _truncation_reason(self) -> str:
        """``"horizon"`` once ``horizon_s`` of simulated time have passed; subclasses may add reasons."""
        return "horizon" if self.data.time >= self.horizon_s - 1e-9 else ""

    def _unstable_step(self):
        """The physics blew up: end the episode with the last valid observation, reward 0 and a flag."""
        info = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self._last_info.items()}
        info.update(sim_unstable=True, termination_reason="sim_unstable", reward_terms=self.rewards.zero_terms(),
                    reward_weights=dict(self.rewards.weights), n_clipped_actions=self._n_clipped, is_success=False,
                    **self._unstable_info())
        return self._last_obs.copy(), 0.0, False, True, info

    # hooks ----------------------------------------------------------------
    def _reset_task(self, options: dict) -> None:
        raise NotImplementedError

    def _apply_action(self, action: np.ndarray) -> None:
        raise NotImplementedError

    def _after_physics(self) -> None:
        """Update task state from the new physics state (before the observation is read)."""

    def _observation(self) -> np.ndarray:
        raise NotImplementedError

    def _info(self) -> dict:
        raise NotImplementedError

    def _termination_reason(self, info: dict) -> str:
        return ""

    def _reward_terms(self, info: dict, terminated: bool) -> dict[str, float]:
        raise NotImplementedError

    def _unstable_info(self) -> dict:
        """Entries of the unstable step's ``info`` that differ from the last valid step's."""
        return {}

    # ------------------------------------------------------------------ physics
    def _warnings_total(self) -> int:
        return int(self.data.warning.number.sum())  # a live view into mjData.warning

    def _reset_warnings(self) -> None:
        self._warning_count = self._warnings_total()

    def _step_physics(self, nstep: int | None = None) -> bool:
        """Advance ``nstep`` physics steps (default: one control period). Return True if the simulation stayed
        stable: no new MuJoCo warning and a finite state. MuJoCo itself checks every step for NaN or huge
        positions, velocities and accelerations (mj_checkPos/Vel/Acc), resets the state and counts a warning;
        the activation (integrated actuator state) is checked here."""
        mujoco.mj_step(self.model, self.data, nstep=self.n_substeps if nstep is None else nstep)
        total = self._warnings_total()
        stable = total == self._warning_count
        self._warning_count = total
        if stable and self.model.na and not math.isfinite(float(self.data.act.sum())):
            stable = False
        return stable

    # ----------------------------------------------------------------- actions
    def _clip_action(self, action) -> np.ndarray:
        """Reject NaN/inf and wrong shapes (``ValueError``), clip to [-1, 1] and count clipped actions in
        ``self._n_clipped`` (reported as ``info["n_clipped_actions"]``)."""
        a = check_action(action, self.action_space.shape)
        clipped = np.clip(a, -1.0, 1.0)
        if not np.array_equal(clipped, a):
            self._n_clipped += 1
        return clipped

    # ---------------------------------------------------------------- rendering
    def render(self):
        """Render the current state with MuJoCo's offscreen renderer (``MUJOCO_GL=egl`` works headless).

        ``rgb_array`` returns an ``(height, width, 3)`` uint8 image; ``depth_array`` an ``(height, width)`` float32
        image of metric depth (m). Shadows and reflections are off; multisample anti-aliasing is off for frames of
        at most 128x128 pixels.
        """
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array' to make().")
            return None
        if self._renderer is None:
            # 4x multisampling halves the frame rate of small frames in software rendering, for no benefit to an
            # 84x84 observation: it is off up to 128x128 pixels, on above
            self.model.vis.quality.offsamples = 0 if self.width * self.height <= 128 * 128 else 4
            self._renderer = mujoco.Renderer(self.model, height=self.height, width=self.width)
            flags = self._renderer.scene.flags
            flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
            if self.render_mode == "depth_array":
                self._renderer.enable_depth_rendering()
        camera = -1 if self.camera is None else self.camera
        self._renderer.update_scene(self.data, camera=camera)
        return self._renderer.render().copy()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()

    # ----------------------------------------------------------------- pickling
    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._bind()

    def _bind(self) -> None:
        """Re-create cached views into ``self.data`` (after construction and after unpickling)."""
