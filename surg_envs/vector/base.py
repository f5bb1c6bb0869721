"""What every native vector env shares: argument checks, per-env generators and seeding, Gymnasium 1.x autoreset
(next-step by default, same-step with ``final_obs``/``final_info``) and the batched ``info`` export.

A subclass builds its template single env and batch state in ``_setup``, resets env ``i`` with the single env's
code in ``_reset_one(i, options)`` (writing ``self._obs[i]`` and the ``info`` row) and steps the rows ``idx`` in
``_step_rows(idx, actions, reward, terminated, truncated, info)``, writing the outputs in place.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from surg_envs.validation import check_action, check_choice, check_number
from surg_envs.vector.batch_info import BatchInfo

AUTORESET_MODES = {"next_step": AutoresetMode.NEXT_STEP, "same_step": AutoresetMode.SAME_STEP}


def parse_vector_args(num_envs, autoreset_mode, nthread, render_mode) -> tuple[int, AutoresetMode, int | None]:
    """Validate the vector env's own arguments (one-line errors naming the parameter)."""
    n = int(check_number("num_envs", num_envs, 1, 1e5))
    if render_mode is not None:
        raise ValueError(f"render_mode must be None for the native vector env (got {render_mode!r}); use "
                         "vectorization_mode='sync' to render")
    mode = {v: k for k, v in AUTORESET_MODES.items()}.get(autoreset_mode, autoreset_mode)
    mode = AUTORESET_MODES[check_choice("autoreset_mode", mode, tuple(AUTORESET_MODES))]
    if nthread is not None:
        nthread = int(check_number("nthread", nthread, 0, 1024))
    return n, mode, nthread


class NativeVectorEnv(VectorEnv):
    """Base of the native vector envs (module docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}
    native = True

    def _init_base(self, num_envs: int, autoreset_mode: AutoresetMode, template) -> None:
        """The batch's bookkeeping and its spaces: the template single env's spaces, batched ``num_envs`` times."""
        obs_size = template.layout.size
        self.single_observation_space = template.observation_space
        self.single_action_space = template.action_space
        self.observation_space = batch_space(template.observation_space, num_envs)
        self.action_space = batch_space(template.action_space, num_envs)
        self.num_envs = num_envs
        self.autoreset_mode = autoreset_mode
        self.metadata = {**self.metadata, "autoreset_mode": autoreset_mode}
        self.render_mode = None
        self.spec = None
        self._rngs: list[np.random.Generator | None] = [None] * num_envs
        self._needs_reset = np.zeros(num_envs, dtype=bool)
        self._obs = np.zeros((num_envs, obs_size), dtype=np.float32)
        self._info: BatchInfo | None = None
        self._noise: NoiseBlocks | None = None

    def policy_params(self) -> dict:
        """The single env's ``policy_params()`` (the same for every env of the batch)."""
        return self.template.policy_params()

    def _rng(self, i: int) -> np.random.Generator:
        """Env ``i``'s generator, as the single env's would be at this point (any noise block settled)."""
        if self._noise is not None:
            self._noise.settle(i)
        if self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random(None)
        return self._rngs[i]

    def _init_noise(self, k: int) -> None:
        """Per-step observation noise of ``k`` standard normals per env (:class:`NoiseBlocks`)."""
        self._noise = NoiseBlocks(self._rngs, k) if k else None

    def _step_noise(self, idx: np.ndarray) -> np.ndarray:
        """``(len(idx), k)``: each env's next ``k`` standard normals from its own generator."""
        return self._noise.take(idx)

    def _template_reset(self, i: int, options: dict, model_fields: tuple[str, ...]) -> tuple:
        """Reset env ``i`` with the single env's own code: the template env draws the episode with env ``i``'s
        generator; the model fields an episode draws (``model_fields``) and the physics state after the reset are
        copied into row ``i``. Returns the template's ``(obs, info)``."""
        t = self.template
        t._np_random = self._rng(i)
        obs, info = t.reset(options=options)
        mi = self.physics.models[i]
        for f in model_fields:
            getattr(mi, f)[:] = getattr(t.model, f)
        self.physics.load(i, t.data)
        return obs, info

    def _clip_actions(self, idx: np.ndarray, a: np.ndarray) -> np.ndarray:
        """The actions of envs ``idx`` clipped to [-1, 1], counting each env's clipped steps (``n_clipped``)."""
        clipped = np.clip(a, -1.0, 1.0)
        self.n_clipped[idx] += (clipped != a).any(axis=1)
        return clipped

    @staticmethod
    def _write_step_end(info: dict, good: np.ndarray, time: np.ndarray, terms: dict, reasons: np.ndarray,
                        n_clipped: np.ndarray) -> None:
        """The ``info`` entries every task writes after a stable step of envs ``good``: not unstable, the time,
        the reward terms, the end reason, the clipped-action count."""
        info["sim_unstable"][good] = False
        if "unstable_reason" in info:
            info["unstable_reason"][good] = ""
        info["time_s"][good] = time
        for k, v in terms.items():
            info["reward_terms"][k][good] = v
        info["termination_reason"][good] = reasons
        info["n_clipped_actions"][good] = n_clipped

    def _store_info(self, i: int, info: dict) -> None:
        if self._info is None:
            self._info = BatchInfo(self.num_envs, info)
        self._info.set_row(i, info)

    def reset(self, *, seed=None, options: dict | None = None):
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        n = self.num_envs
        if seed is not None:
            seeds = [seed + i for i in range(n)] if isinstance(seed, (int, np.integer)) else list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed must be an int or a list of {n} ints, got {seed!r}")
            for i, s in enumerate(seeds):
                if s is not None and (mask is None or mask[i]):
                    if self._noise is not None:
                        self._noise.discard(i)
                    self._rngs[i], _ = seeding.np_random(int(s))
        rows = range(n) if mask is None else np.flatnonzero(np.asarray(mask, dtype=bool))
        for i in rows:
            self._reset_one(int(i), options)
            self._needs_reset[i] = False
        return self._obs.copy(), self._info.as_dict()

    def step(self, actions):
        if self._info is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        n = self.num_envs
        a = check_action(actions, self.action_space.shape)
        reward = np.zeros(n)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        pending = np.flatnonzero(self._needs_reset)
        for i in pending:
            self._reset_one(int(i), {})
        self._needs_reset[:] = False
        act = np.flatnonzero(~np.isin(np.arange(n), pending)) if len(pending) else np.arange(n)
        if len(act):
            self._step_rows(act, a[act], reward, terminated, truncated, self._info.arrays)
        obs_out = self._obs.copy()
        out_info = self._info.as_dict()
        ended = terminated | truncated
        if ended.any():
            if self.autoreset_mode == AutoresetMode.SAME_STEP:
                final_obs = np.full(n, None, dtype=object)
                for i in np.flatnonzero(ended):
                    final_obs[i] = obs_out[i]
                final_info = self._info.as_dict(ended)
                for i in np.flatnonzero(ended):
                    self._reset_one(int(i), {})
                obs_out = self._obs.copy()
                out_info = self._info.as_dict()
                out_info.update(final_obs=final_obs, _final_obs=ended.copy(), final_info=final_info,
                                _final_info=ended.copy())
            else:
                self._needs_reset = ended
        return obs_out, reward, terminated, truncated, out_info

    def close(self, **kwargs):
        """Close the batch physics (its thread pool) and the template env."""
        self.physics.close()
        self.template.close()
        super().close(**kwargs)

    def _reset_one(self, i: int, options: dict) -> None:
        raise NotImplementedError

    def _step_rows(self, idx, actions, reward, terminated, truncated, info) -> None:
        raise NotImplementedError


class NoiseBlocks:
    """Each env's per-step observation noise drawn in blocks: the single env draws ``k`` standard normals from its
    generator every step and nothing else until its next reset, so those draws are one stream, which a block
    draw (``standard_normal(block * k)``) reproduces exactly. The generator's state before the block is kept, and
    :meth:`settle` (before any other use of the generator: a reset) sets it back and advances it by the normals
    actually used, so every other draw sees the generator exactly where the single env's would be. One array
    gather per step instead of one generator call per env."""

    def __init__(self, rngs: list, k: int, block: int = 64):
        self.rngs, self.k, self.block = rngs, int(k), int(block)
        n = len(rngs)
        self.buf = np.zeros((n, self.block, self.k))
        self.pos = np.full(n, self.block, dtype=np.int64)  # next row of each env's block (block: none left)
        self.states: list[dict | None] = [None] * n

    def take(self, idx: np.ndarray) -> np.ndarray:
        pos = self.pos[idx]
        empty = pos >= self.block
        if empty.any():
            for i in idx[empty]:
                self._refill(int(i))
            pos = self.pos[idx]
        self.pos[idx] = pos + 1
        return self.buf[idx, pos]

    def _refill(self, i: int) -> None:
        self.settle(i)
        rng = self.rngs[i]
        self.states[i] = rng.bit_generator.state
        rng.standard_normal(self.block * self.k, out=self.buf[i].reshape(-1))
        self.pos[i] = 0

    def settle(self, i: int) -> None:
        """Env ``i``'s generator as if it had drawn only the normals taken so far."""
        state = self.states[i]
        if state is not None:
            rng = self.rngs[i]
            rng.bit_generator.state = state
            used = int(self.pos[i]) * self.k
            if used:
                rng.standard_normal(used)
            self.discard(i)

    def discard(self, i: int) -> None:
        """Forget env ``i``'s block (its generator is being replaced)."""
        self.states[i] = None
        self.pos[i] = self.block
