"""Registers the suite's environments with Gymnasium under the ``SurgEnvs/`` namespace, one row per env id.

Each id carries a version suffix. When an env's behaviour changes, add a new version with the new defaults and
keep the old entry (and its kwargs) as it is, so results obtained with an old id stay reproducible; the golden
rollouts in ``tests/data/`` guard that.

A row (:class:`EnvEntry`) holds everything the rest of the suite needs to know about an env: what to build, how to
score an episode (the metrics recorder), which metrics the benchmark tables show, and which reference policies
drive it (with the env kwargs a policy needs, e.g. ``heart_perfect``'s ``privileged=True``). Nothing else in the
suite is keyed by env id strings. Strings, not imports, keep this module import-light.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import gymnasium as gym

NAMESPACE = "SurgEnvs"
_NONE: Mapping = MappingProxyType({})


@dataclass(frozen=True)
class EnvEntry:
    """One registered env.

    Attributes:
        id: ``SurgEnvs/Name-vN``.
        entry_point: ``module:Class`` of the env.
        description: one line, shown by ``surg-envs list``.
        kwargs: default constructor kwargs of this version.
        recorder: ``module:Class`` of the per-episode metrics recorder (``surg_envs/metrics/``).
        key_metrics: metric names the benchmark and reproduction tables show, in order.
        policies: reference policy name -> env kwargs it needs (empty mapping: none). The env-agnostic
            ``zero`` and ``random`` policies support every env and are not listed.
        reference_policy: the paper's controller, the row RL agents are compared with.
        vector_entry_point: ``module:Class`` of the env's vector env for ``gymnasium.make_vec(id, num_envs=N,
            vectorization_mode="vector_entry_point")`` (``surg_envs/vector/``), or None.
    """

    id: str
    entry_point: str
    description: str
    kwargs: Mapping = field(default_factory=lambda: _NONE)
    recorder: str = "surg_envs.metrics.base:EpisodeRecorder"
    key_metrics: tuple[str, ...] = ("episode_return", "episode_length")
    policies: Mapping[str, Mapping] = field(default_factory=lambda: _NONE)
    reference_policy: str | None = None
    vector_entry_point: str | None = None


_TROCAR_POLICIES = MappingProxyType({"hybrid_constant": _NONE, "hybrid_ls": _NONE, "hybrid_adaptive": _NONE})
_TROCAR_METRICS = ("episode_return", "max_lateral_force_N", "rms_lateral_force_N", "success",
                   "command_tracking_rms.omega_x", "command_tracking_rms.omega_y")
_HEART_POLICIES = MappingProxyType({"duindam_sastry": _NONE, "heart_feedback": _NONE, "heart_linear_sum": _NONE,
                                    "heart_perfect": MappingProxyType({"privileged": True})})
_HEART_METRICS = ("episode_return", "rms_position_error_mm", "max_position_error_mm", "rms_orientation_error_deg",
                  "episode_length", "survived_fraction", "collided")
_SUCTION_POLICIES = MappingProxyType({"sweep_and_suction": _NONE, "sweep_no_force": _NONE})
#: CleaningSuction-v1 and v2 (v1 with the early-termination charge, as VesselClamping-v2, and the dirt penalty, so
#: that holding still no longer out-scores the paper's controller)
_SUCTION_V1 = MappingProxyType({"liquid_model": "thin_film"})
_SUCTION_V2 = MappingProxyType({**_SUCTION_V1, "termination_charge": True, "dirt_penalty": True})
_SUCTION_METRICS = ("episode_return", "coverage", "residual_liquid", "spill_outside_region", "time_to_finish_s",
                    "max_lateral_force_N", "max_tissue_force_N", "cost")
#: BeatingHeart-v1: the constructor arguments whose v0 values (the class defaults) v1 replaces
_HEART_V1 = MappingProxyType({"replay": "spline", "target_frame": "plane", "ecg_detector": "pan_tompkins",
                              "premature_beat_amplitude": 0.6, "motion_phases": "cycles",
                              "recording_true_phases": "unknown"})
#: BeatingHeart-v2: v1 with the learnable reward (-log(1 + J) per term, order one at heart_feedback's error)
_HEART_V2 = MappingProxyType({**_HEART_V1, "reward_form": "log"})
#: BeatingHeart-v3: v2 with the phases from motion of harmonic_phases.py (fundamental of each band, causal)
_HEART_V3 = MappingProxyType({**_HEART_V2, "motion_phases": "harmonic"})
_CLAMPING_POLICIES = MappingProxyType({
    "visual_servo_staged": _NONE, "visual_servo_direct": _NONE,
    "visual_servo_staged_pixels": MappingProxyType({"obs_mode": "pixels", "markers_off_image": True,
                                                    "image_size": (320, 240)}),
})
#: VesselClamping-v1: the constructor arguments whose v0 values (the class defaults) v1 replaces. The vessel collides
#: with the organ and lies on it under its weight; jaw-vessel contacts are stiff (the jaws do not sink into it); the
#: vessel is 4 mm thick; the target puts the lowest corner of the open jaws 0.3 mm above the organ (so the jaws'
#: inner faces reach below the vessel's axis); "clamped" needs the vessel held between the jaws (opening 0.5-1.5
#: diameters, squeeze >= 0.5 N on each jaw)
_CLAMPING_V1 = MappingProxyType({"vessel_on_organ": True, "stiff_clamp_contacts": True, "vessel_radius": 0.002,
                                 "clamp_clearance": 0.0003, "clearance_at": "jaw_corners",
                                 "clamp_opening_range": (0.5, 1.5), "clamp_min_squeeze_N": 0.5})
#: VesselClamping-v2: v1 with the early-termination charge (a failure costs the worst step's reward for every step
#: left to the horizon, so that crashing early never pays)
_CLAMPING_V2 = MappingProxyType({**_CLAMPING_V1, "termination_charge": True})
_CLAMPING_METRICS = ("episode_return", "clamp_success", "feature_error_px", "phi_error_deg", "alpha_error_px",
                     "time_to_converge_s", "max_lateral_force_N", "max_tissue_force_N", "cost")

#: BeatingHeart's vector entry point: native for the synthetic inputs, the SyncVectorEnv fallback with recordings
HEART_VECTOR = "surg_envs.vector.heart:make_beating_heart_vector_env"
#: what every version of a task family shares (each row adds its id, description and kwargs)
_TROCAR_FAMILY = MappingProxyType(dict(
    entry_point="surg_envs.envs.trocar_teleop:TrocarTeleopEnv",
    recorder="surg_envs.metrics.trocar:TrocarRecorder",
    key_metrics=_TROCAR_METRICS,
    policies=_TROCAR_POLICIES,
    reference_policy="hybrid_ls",
    vector_entry_point="surg_envs.vector.trocar:TrocarTeleopVectorEnv",
))
_HEART_FAMILY = MappingProxyType(dict(
    entry_point="surg_envs.envs.beating_heart:BeatingHeartEnv",
    recorder="surg_envs.metrics.heart:HeartRecorder",
    key_metrics=_HEART_METRICS,
    policies=_HEART_POLICIES,
    reference_policy="duindam_sastry",
    vector_entry_point=HEART_VECTOR,
))
_SUCTION_FAMILY = MappingProxyType(dict(
    entry_point="surg_envs.envs.cleaning_suction:CleaningSuctionEnv",
    recorder="surg_envs.metrics.suction:SuctionRecorder",
    key_metrics=_SUCTION_METRICS,
    policies=_SUCTION_POLICIES,
    reference_policy="sweep_and_suction",
    vector_entry_point="surg_envs.vector.suction:make_cleaning_suction_vector_env",
))
_CLAMPING_FAMILY = MappingProxyType(dict(
    entry_point="surg_envs.envs.vessel_clamping:VesselClampingEnv",
    recorder="surg_envs.metrics.clamping:ClampingRecorder",
    key_metrics=_CLAMPING_METRICS,
    policies=_CLAMPING_POLICIES,
    reference_policy="visual_servo_staged",
    vector_entry_point="surg_envs.vector.clamping:make_vessel_clamping_vector_env",
))
ENVS: tuple[EnvEntry, ...] = (
    EnvEntry(
        id=f"{NAMESPACE}/TrocarTeleop-v0",
        description="Follow a surgeon's 4-DOF command through a compliant trocar while keeping the lateral "
                    "trocar force near zero; penetration depth unknown (Krupa et al.).",
        kwargs=MappingProxyType({"port_placement": "legacy", "rigid_closure": False, "closure_limit_m": None,
                                 "payload_compensation": False, "joint_position_noise_std": 0.0,
                                 "joint_velocity_noise_std": 0.0}),
        **_TROCAR_FAMILY,
    ),
    EnvEntry(
        id=f"{NAMESPACE}/TrocarTeleop-v1",
        description="TrocarTeleop with the port placed at random relative to the robot base (the depth is truly "
                    "unknown), base-frame tool poses, a rigid trocar closure and a closure-error end.",
        **_TROCAR_FAMILY,
    ),
    EnvEntry(
        id=f"{NAMESPACE}/BeatingHeart-v0",
        description="Hold a tool at a fixed pose relative to a heart surface moving with respiration composed "
                    "with heartbeat in SE(3), with ventilator and ECG phase (Duindam & Sastry).",
        **_HEART_FAMILY,
    ),
    EnvEntry(
        id=f"{NAMESPACE}/CleaningSuction-v0",
        description="Irrigate an organ region the surgeon outlines on the endoscope image through a trocar, then "
                    "suck the liquid up (height-field liquid and contamination; Krupa et al., Fig. 1).",
        **_SUCTION_FAMILY,
    ),
    EnvEntry(
        id=f"{NAMESPACE}/CleaningSuction-v1",
        description="CleaningSuction with the liquid flowing like a saline film (lubrication-law flow constants, "
                    "a 50 um film held by the tissue), so suction is not starved by slow inflow.",
        kwargs=_SUCTION_V1,
        **_SUCTION_FAMILY,
    ),
    EnvEntry(
        id=f"{NAMESPACE}/BeatingHeart-v1",
        description="BeatingHeart on real inputs: C2 replay of recordings, plane target frame from tracked points, "
                    "Pan-Tompkins ECG beats, cycle-counting motion phases (Duindam & Sastry).",
        kwargs=_HEART_V1,
        **_HEART_FAMILY,
    ),
    EnvEntry(
        id=f"{NAMESPACE}/VesselClamping-v0",
        description="Servo laser-spot image features through a compliant trocar to a vessel's clamping point, "
                    "then close a clip applier on it; features or endoscope pixels (Krupa et al.).",
        **_CLAMPING_FAMILY,
    ),
    EnvEntry(
        id=f"{NAMESPACE}/VesselClamping-v1",
        description="VesselClamping-v0 with the vessel lying on (colliding with) the organ, the jaws reaching below "
                    "its axis and a clamp that must hold the vessel between the jaws (Krupa et al.).",
        kwargs=_CLAMPING_V1,
        **_CLAMPING_FAMILY,
    ),
    EnvEntry(
        id=f"{NAMESPACE}/BeatingHeart-v2",
        description="BeatingHeart-v1 with a learnable reward: -log(1 + J) per Eq. 12 term, of order one at the "
                    "reference controllers' operating point (Duindam & Sastry).",
        kwargs=_HEART_V2,
        **_HEART_FAMILY,
    ),
    EnvEntry(
        id=f"{NAMESPACE}/BeatingHeart-v3",
        description="BeatingHeart-v2 with phases from motion by causal harmonic regression (the fundamental of the "
                    "cardiac and respiratory bands): cycles counted right, breathing found within ~1.5 breaths.",
        kwargs=_HEART_V3,
        **_HEART_FAMILY,
    ),
    EnvEntry(
        id=f"{NAMESPACE}/VesselClamping-v2",
        description="VesselClamping-v1 with an early-termination charge: a safety-limit end costs the worst step's "
                    "reward for every step left to the horizon, so crashing early never pays (Krupa et al.).",
        kwargs=_CLAMPING_V2,
        **_CLAMPING_FAMILY,
    ),
    EnvEntry(
        id=f"{NAMESPACE}/CleaningSuction-v2",
        description="CleaningSuction-v1 with an early-termination charge (a safety-limit end costs the worst "
                    "step's reward for every step left) and a per-step penalty for the region left dirty.",
        kwargs=_SUCTION_V2,
        **_SUCTION_FAMILY,
    ),
)
_BY_ID = {e.id: e for e in ENVS}


def register_all() -> None:
    """Register every env in :data:`ENVS` (idempotent)."""
    for entry in ENVS:
        if entry.id not in gym.registry:
            gym.register(id=entry.id, entry_point=entry.entry_point, kwargs=dict(entry.kwargs),
                         vector_entry_point=entry.vector_entry_point)


def env_ids() -> list[str]:
    """All registered ``SurgEnvs/`` ids, sorted."""
    return sorted(k for k in gym.registry if k.startswith(NAMESPACE + "/"))


def entry(env_id: str) -> EnvEntry | None:
    """The row of a suite env id, or None for an id that is not ours."""
    return _BY_ID.get(env_id)


def describe(env_id: str) -> str:
    e = entry(env_id)
    return e.description if e is not None else ""


def load_object(spec: str):
    """Import ``module:attr`` (the form of the row's string references)."""
    import importlib

    module, _, attr = spec.partition(":")
    return getattr(importlib.import_module(module), attr)


def env_kwarg_names(env_id: str) -> list[str]:
    """The keyword arguments ``gymnasium.make(env_id, ...)`` accepts for a suite env: its constructor's
    parameters and the ``EXTRA_KWARGS`` it passes through (``[]`` for an id that is not ours)."""
    import inspect

    e = entry(env_id)
    if e is None:
        return []
    cls = load_object(e.entry_point)
    params = inspect.signature(cls.__init__).parameters
    names = {k for k, p in params.items() if k != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}
    # an env that passes ``**kwargs`` through to a component (the trocar arm) names them in ``EXTRA_KWARGS``
    return sorted(names | set(getattr(cls, "EXTRA_KWARGS", ())))
