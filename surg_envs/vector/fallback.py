"""Vector entry points that are not native yet: N single envs stepped one after another in this process
(Gymnasium's ``SyncVectorEnv``), so ``make_vec(..., vectorization_mode="vector_entry_point")`` works for every id
with the same autoreset, ``info`` and seeding conventions as the native ones, without their speed.

Used by: SurgEnvs/VesselClamping-v* with ``obs_mode="pixels"`` (the endoscope image) or ``spot_dropout_prob > 0``
(the features mode is native, ``surg_envs/vector/clamping.py``), SurgEnvs/CleaningSuction-v* with
``obs_mode="pixels"`` (the features observation is native, ``surg_envs/vector/suction.py``), and
SurgEnvs/BeatingHeart-v* with recorded inputs (``heart_recording`` or ``ecg``; the synthetic inputs are native,
``surg_envs/vector/heart.py``). See the README's "Native vector envs" section.
"""

from __future__ import annotations

from functools import partial

from gymnasium.vector import AutoresetMode, SyncVectorEnv

from surg_envs.registration import load_object
from surg_envs.validation import check_action, check_choice, check_number

_MODES = {"next_step": AutoresetMode.NEXT_STEP, "same_step": AutoresetMode.SAME_STEP}


class SyncFallbackVectorEnv(SyncVectorEnv):
    """``num_envs`` copies of :attr:`env_entry_point` built with the same kwargs, stepped sequentially."""

    env_entry_point: str
    native = False

    def __init__(self, num_envs: int = 1, *, autoreset_mode="next_step", nthread: int | None = None, **kwargs):
        # ``nthread`` (the native envs' rollout threads) means nothing here: the envs step one after another
        n = int(check_number("num_envs", num_envs, 1, 1e5))
        mode = {v: k for k, v in _MODES.items()}.get(autoreset_mode, autoreset_mode)
        cls = load_object(self.env_entry_point)
        super().__init__([partial(cls, **kwargs)] * n, autoreset_mode=_MODES[check_choice("autoreset_mode", mode,
                                                                                              tuple(_MODES))])

    def step(self, actions):
        check_action(actions, self.action_space.shape)  # the native envs' errors, before any env steps
        return super().step(actions)

    def policy_params(self) -> dict:
        return self.envs[0].unwrapped.policy_params()


class BeatingHeartSyncVectorEnv(SyncFallbackVectorEnv):
    """SurgEnvs/BeatingHeart-v*'s vector env for recorded inputs (fallback, not native)."""

    env_entry_point = "surg_envs.envs.beating_heart:BeatingHeartEnv"


class VesselClampingSyncVectorEnv(SyncFallbackVectorEnv):
    """SurgEnvs/VesselClamping-v*'s vector env for the endoscope pixels and for spot dropout (fallback, not native;
    ``surg_envs/vector/clamping.py: make_vessel_clamping_vector_env`` picks it)."""

    env_entry_point = "surg_envs.envs.vessel_clamping:VesselClampingEnv"


class CleaningSuctionSyncVectorEnv(SyncFallbackVectorEnv):
    """SurgEnvs/CleaningSuction-v0/v1/v2 with ``obs_mode="pixels"`` (fallback, not native; chosen by
    ``surg_envs.vector.suction.make_cleaning_suction_vector_env``)."""

    env_entry_point = "surg_envs.envs.cleaning_suction:CleaningSuctionEnv"
