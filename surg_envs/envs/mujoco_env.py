"""A thin MuJoCo base for the suite's environments.

It owns what every env needs and nothing task-specific: loading the MJCF from package data, stepping the physics
several substeps per control step with instability detection, the ``reset``/``step`` skeleton with its shared
``info`` keys, headless rendering (shadows and reflections off), pickling/deep-copying (the renderer is dropped and
rebuilt lazily) and the declared ``policy_params()`` contract. Task logic lives in the subclasses, in small hooks
as in Gymnasium's MuJoCo envs:

``_reset_task(options)`` -> ``_apply_action(a)`` -> physics -> ``_after_physics()`` -> ``_observation()`` ->
``_info()`` -> ``_termination_reason(info)`` -> ``_reward_terms(info, terminated)`` -> ``_truncation_reason()``.

Physical validity: after the physics of every step the skeleton checks the state generically
(:meth:`MujocoTaskEnv._invalid_reason`: non-finite values, runaway velocities, equality constraints such as a
closed kinematic chain pulled apart, absurd constraint, passive or actuator forces, a non-finite observation or
reward). A step that fails ends the episode like a MuJoCo instability: ``sim_unstable=True``, the reason in
``info["unstable_reason"]``.

MuJoCo's log: MuJoCo writes ``MUJOCO_LOG.TXT`` into the current directory on every warning by default. Importing
this module turns that file off (warnings still go to stderr and are counted in ``mjData.warning``, which is what
flags an unstable step); set ``SURG_ENVS_MUJOCO_LOG=/path/to/file`` to log to a file of your choice.
"""

from __future__ import annotations

import dataclasses
import math
import os
from importlib import resources

import gymnasium as gym
import mujoco
import numpy as np

from surg_envs.envs.obs_layout import ObsLayout
from surg_envs.sensors.camera import headless_renderer
from surg_envs.tasks.reward_terms import RewardTerms
from surg_envs.validation import check_action, check_choice, check_int, check_number

RENDER_MODES = ("rgb_array", "depth_array")
#: limits of the generic physical-validity check (SI units; far beyond anything a valid episode reaches: the
#: trocar's closure residual stays below 6 mm and its forces below 40 N up to the hard force limit)
MAX_EQUALITY_VIOLATION = 0.05  # m or rad: an equality constraint (e.g. the trocar weld) pulled this far apart
MAX_FORCE = 1e5  # N (N m): constraint, passive or actuator force
MAX_SPEED = 1e3  # m/s or rad/s of any degree of freedom
MUJOCO_LOG_ENV = "SURG_ENVS_MUJOCO_LOG"
_MUJOCO_DEFAULT_LOG = "MUJOCO_LOG.TXT"


def configure_mujoco_log() -> str | None:
    """Keep MuJoCo's warning log out of the current directory (and so out of the user's checkout).

    MuJoCo (``mujoco.MjLogConfig``, MuJoCo >= 3.4) logs warnings to the console and to the file
    ``MUJOCO_LOG.TXT`` relative to the current directory. This turns the file off, unless the environment
    variable ``SURG_ENVS_MUJOCO_LOG`` names a file to log to instead. A configuration the user set themselves
    (another file name than MuJoCo's default) is left alone. Returns the log file in use, or None.
    """
    config_cls = getattr(mujoco, "MjLogConfig", None)
    if config_cls is None:  # older MuJoCo: the file cannot be redirected from Python
        return None
    cfg = config_cls.get()
    wanted = os.environ.get(MUJOCO_LOG_ENV)
    if wanted:
        cfg.logto_file, cfg.logfile = True, os.path.abspath(wanted)
    elif cfg.logfile in ("", _MUJOCO_DEFAULT_LOG):
        cfg.logto_file = False
    cfg.set()
    return cfg.logfile if cfg.logto_file else None


configure_mujoco_log()


def load_model(xml_name: str) -> mujoco.MjModel:
    """Compile an MJCF file shipped in ``surg_envs/models/assets``."""
    path = resources.files("surg_envs.models") / "assets" / xml_name
    with resources.as_file(path) as p:
        return mujoco.MjModel.from_xml_path(str(p))


def _all_finite(obs) -> bool:
    """Whether an observation (an array, or a dict of arrays such as pixels + state) holds only finite values."""
    if isinstance(obs, dict):
        return all(_all_finite(v) for v in obs.values())
    if type(obs) is np.ndarray:  # np.sum's reduction without its Python wrapper
        return math.isfinite(float(np.add.reduce(obs, axis=None, dtype=np.float64)))
    return math.isfinite(float(np.sum(obs, dtype=np.float64)))


#: thresholds of :func:`surely_valid`: a sum of squares below ``(MAX / 2)^2`` clears an array of the matching check
_SPEED2 = (0.5 * MAX_SPEED) ** 2
_FORCE2 = (0.5 * MAX_FORCE) ** 2
_EQUALITY2 = (0.5 * MAX_EQUALITY_VIOLATION) ** 2


def surely_valid(d: mujoco.MjData) -> bool:
    """A sufficient condition for :meth:`MujocoTaskEnv._invalid_reason` to find nothing, from one sum of squares
    ``x.dot(x)`` per array (about 10 us, where the full check's reductions and masks take 60-80): a finite sum of
    squares bounds every element (so the element sum of ``qpos``, ``act``, ``sensordata`` is finite too), one below
    ``(MAX / 2)^2`` bounds ``max |x|`` below the check's limit, and every constraint's ``efc_pos`` bounds the
    equality rows'. NaN or inf fail it. False only means "run the full check", which says why (or finds nothing)."""
    qpos, act, sensordata = d.qpos, d.act, d.sensordata
    if not (math.isfinite(qpos.dot(qpos)) and math.isfinite(act.dot(act))
            and math.isfinite(sensordata.dot(sensordata))):
        return False
    qvel, passive, actuator = d.qvel, d.qfrc_passive, d.actuator_force
    if not (qvel.dot(qvel) < _SPEED2 and passive.dot(passive) < _FORCE2 and actuator.dot(actuator) < _FORCE2):
        return False
    if d.nefc:
        pos, force = d.efc_pos, d.efc_force
        return bool(pos.dot(pos) < _EQUALITY2 and force.dot(force) < _FORCE2)
    return True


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
    ``unstable_reason`` (``""`` unless the step went unstable), ``n_clipped_actions`` and ``is_success`` (True
    only on the last step of a successful episode), with the same
    keys at reset, at every step and on an unstable step. A step whose physics goes unstable or leaves its
    physical validity (:meth:`_invalid_reason`) ends the episode (truncated) with the last valid observation,
    ``termination_reason = "sim_unstable"`` and the reward of a terminating step from the last valid state
    (:meth:`_unstable_step`), so that a blown-up episode never scores better than a crash.

    Lifecycle: ``step()`` before the first ``reset()`` or after a step that terminated or truncated the episode
    raises a one-line ``RuntimeError`` (Gymnasium's vector envs and SB3 reset a finished sub-env before stepping
    it again). The horizon is counted in control steps (``ceil(horizon_s / control_dt)``), not by comparing the
    accumulated simulation time, so long horizons end on the right step.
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
        physics_dt = check_number("physics_dt", physics_dt, 1e-5, 0.002)
        self.n_substeps = substeps_for(control_freq, physics_dt)
        self.control_dt = self.n_substeps * physics_dt
        self.width = check_int("width", width, 16, 4096)
        self.height = check_int("height", height, 16, 4096)
        self.model = self._load_model(xml_name)
        self.model.opt.timestep = physics_dt
        self.model.vis.global_.offwidth = max(self.width, int(self.model.vis.global_.offwidth))
        self.model.vis.global_.offheight = max(self.height, int(self.model.vis.global_.offheight))
        if camera is not None and not isinstance(camera, str):
            raise ValueError(f"camera must be a camera name (str), got {camera!r}")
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
        self._needs_reset = "step() called before reset()"
        self._steps = 0

    # ------------------------------------------------------------ the spec
    @property
    def max_episode_steps(self) -> int:
        """The horizon in control steps, ``ceil(horizon_s / control_dt)`` (the step the env truncates itself on)."""
        return max(1, math.ceil(self.horizon_s / self.control_dt - 1e-6))

    @property
    def spec(self):
        """The ``EnvSpec`` that ``gymnasium.make`` attached, with ``max_episode_steps`` set to this env's own
        horizon in steps (:attr:`max_episode_steps`, so it follows a user's ``horizon_s``/``control_freq``).

        The env truncates itself at ``horizon_s``; the registered specs keep ``max_episode_steps=None`` so that
        ``gymnasium.make`` adds no ``TimeLimit`` that would cut a longer user horizon. ``gymnasium.make(env.spec)``
        then wraps a ``TimeLimit`` on exactly the step the env ends on itself, which changes nothing."""
        spec = self.__dict__.get("_spec")
        if spec is None or "horizon_s" not in self.__dict__ or spec.max_episode_steps == self.max_episode_steps:
            return spec
        spec = self.__dict__["_spec"] = dataclasses.replace(spec, max_episode_steps=self.max_episode_steps)
        return spec

    @spec.setter
    def spec(self, value) -> None:
        self.__dict__["_spec"] = value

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
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"reset options must be a dict or None, got {options!r}")
        super().reset(seed=seed)
        self._n_clipped = 0
        self._steps = 0
        self._horizon_steps = self.max_episode_steps
        self._reset_task(dict(options or {}))
        obs = self._observation()
        info = self._info()
        info.update(reward_terms=self.rewards.zero_terms(), reward_weights=dict(self.rewards.weights),
                    termination_reason="", unstable_reason="", n_clipped_actions=self._n_clipped, is_success=False)
        if not _all_finite(obs):
            raise RuntimeError(f"{type(self).__name__}.reset() produced a non-finite observation; please report "
                               f"this with the env kwargs and seed")
        self._last_obs, self._last_info = obs, info
        self._needs_reset = ""
        return obs, info

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError(f"{self._needs_reset}: call reset() before step()")
        self._apply_action(self._clip_action(action))
        t_before = float(self.data.time)
        if not self._step_physics():
            return self._unstable_step("MuJoCo warning: " + self._warning_text(), t_before)
        self._steps += 1
        invalid = self._invalid_reason()
        self._after_physics()
        obs = self._observation()
        info = self._info()
        reason = self._termination_reason(info)
        terminated = bool(reason)
        if invalid and not terminated:  # an env's own termination (e.g. "trocar_closure") is the better flag
            return self._unstable_step(invalid, t_before)
        terms = self._reward_terms(info, terminated)
        reward = self.rewards.combine(terms)
        if not (_all_finite(obs) and math.isfinite(reward)):
            return self._unstable_step("non-finite observation or reward", t_before)
        truncated = False
        if not terminated:
            reason = self._truncation_reason()
            truncated = bool(reason)
        info.update(reward_terms=terms, reward_weights=dict(self.rewards.weights), termination_reason=reason,
                    unstable_reason="", n_clipped_actions=self._n_clipped,
                    is_success=bool(truncated and self._episode_succeeded(info, reason)))
        self._last_obs, self._last_info = obs, info
        if terminated or truncated:
            self._needs_reset = f"step() called after the episode ended ({reason})"
        return obs, reward, terminated, truncated, info

    def _episode_succeeded(self, info: dict, reason: str) -> bool:
        """Whether an episode that ends now, truncated for ``reason``, counts as a success
        (``info["is_success"]``, read by SB3 and rl-zoo3 at episode end; False on every other step)."""
        return False

    def _truncation_reason(self) -> str:
        """``"horizon"`` once ``ceil(horizon_s / control_dt)`` control steps have passed (a step count, so that
        rounding of the accumulated time never adds a step); subclasses may add reasons."""
        return "horizon" if self._steps >= self._horizon_steps else ""

    def _unstable_step(self, why: str = "", t_before: float | None = None):
        """The physics blew up or left its validity: end the episode (truncated) with the last valid observation
        and a flag (``sim_unstable``, ``termination_reason = "sim_unstable"``, ``unstable_reason = why``).

        The reward is that of a terminating step from the last valid state (``_reward_terms(last_info,
        terminated=True)``, with the clock at the end of this step even if MuJoCo reset the state), so an env
        that charges early termination charges a blow-up too: a blown-up episode never scores well."""
        info = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self._last_info.items()}
        if t_before is not None:
            self.data.time = t_before + self.control_dt
        try:
            terms = self._reward_terms(info, True)
            reward = self.rewards.combine(terms)
        except (ArithmeticError, ValueError, KeyError):
            terms, reward = self.rewards.zero_terms(), 0.0
        if not math.isfinite(reward):
            terms, reward = self.rewards.zero_terms(), 0.0
        info.update(sim_unstable=True, termination_reason="sim_unstable", unstable_reason=why or "unstable",
                    reward_terms=terms, reward_weights=dict(self.rewards.weights), n_clipped_actions=self._n_clipped,
                    is_success=False, **self._unstable_info())
        self._needs_reset = f"step() called after the episode ended (sim_unstable: {why or 'unstable'})"
        return self._last_obs.copy(), reward, False, True, info

    def _invalid_reason(self) -> str:
        """``""`` if the new physics state is physically valid, else why not (one line). Generic: non-finite
        state, activation or sensor values; a degree of freedom faster than ``MAX_SPEED``; an equality constraint
        (a closed chain such as the trocar weld) violated by more than ``MAX_EQUALITY_VIOLATION``; a constraint,
        passive or actuator force above ``MAX_FORCE``. Subclasses may add task-specific checks (call super).

        Every step first runs :func:`surely_valid` (one dot product per array); only a state it cannot clear gets
        the checks below, which find the reason."""
        d = self.data
        if surely_valid(d):
            return ""
        for name in ("qpos", "qvel", "act", "sensordata"):
            arr = getattr(d, name)
            if arr.size and not math.isfinite(float(arr.sum())):
                return f"non-finite {name}"
        if self.model.nv:
            v = float(np.abs(d.qvel).max())
            if v > MAX_SPEED:
                return f"runaway state: |qvel| = {v:.3g} > {MAX_SPEED:g} (m/s or rad/s)"
        if d.nefc:
            eq = d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
            if eq.any():
                e = float(np.abs(d.efc_pos[eq]).max())
                if e > MAX_EQUALITY_VIOLATION:
                    return f"equality constraint pulled apart by {e:.3g} > {MAX_EQUALITY_VIOLATION:g} (m or rad)"
            f = float(np.abs(d.efc_force).max())
            if f > MAX_FORCE:
                return f"absurd constraint force {f:.3g} > {MAX_FORCE:g} N"
        for name in ("qfrc_passive", "actuator_force"):
            arr = getattr(d, name)
            if arr.size:
                f = float(np.abs(arr).max())
                if f > MAX_FORCE:
                    return f"absurd {name} {f:.3g} > {MAX_FORCE:g} N"
        return ""

    def _warning_text(self) -> str:
        names = [name[7:] for name, w in mujoco.mjtWarning.__members__.items() if name != "mjNWARNING"
                 and self.data.warning[int(w)].number > 0]
        return ", ".join(names) or "non-finite activation"

    def _settle(self, nstep: int) -> bool:
        """Let the physics run ``nstep`` steps before an episode starts (warnings from earlier episodes are not
        counted); returns whether it stayed stable."""
        self._reset_warnings()
        return self._step_physics(nstep)

    @staticmethod
    def _check_reset_options(options: dict, allowed) -> None:
        unknown = set(options) - set(allowed)
        if unknown:
            names = " and ".join(f"'{a}'" for a in allowed) if len(allowed) <= 2 else \
                ", ".join(f"'{a}'" for a in allowed[:-1]) + f" and '{allowed[-1]}'"
            raise ValueError(f"reset options may only contain {names}, got {sorted(unknown)}")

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
        view = self.__dict__.get("_warning_numbers")
        if view is None or view[0] is not self.data:  # a live view into mjData.warning's counters, kept per data
            view = self._warning_numbers = (self.data, self.data.warning.number)
        return sum(view[1].tolist())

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
        if stable and self.model.na:
            act = self.data.act  # a finite sum of squares bounds the sum; only otherwise is the sum taken
            if not math.isfinite(act.dot(act)) and not math.isfinite(float(act.sum())):
                stable = False
        return stable

    # ----------------------------------------------------------------- actions
    def _clip_action(self, action) -> np.ndarray:
        """Reject NaN/inf and wrong shapes (``ValueError``), clip to [-1, 1] and count clipped actions in
        ``self._n_clipped`` (reported as ``info["n_clipped_actions"]``)."""
        if type(action) is np.ndarray and action.shape == self.action_space.shape and action.dtype.kind == "f":
            a = action.astype(np.float64)  # a copy, as np.clip's
            if -1.0 <= a.min() and a.max() <= 1.0:  # in range (so finite): nothing to clip or report
                return a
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
            self._renderer = headless_renderer(self.model, self.width, self.height)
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
        state.pop("_warning_numbers", None)  # a view into this process's MjData
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._bind()

    def _bind(self) -> None:
        """Re-create cached views into ``self.data`` (after construction and after unpickling)."""
