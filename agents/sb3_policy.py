"""A trained SB3 agent as a policy of the common interface (``surg-envs evaluate --policy sb3:DIR``)."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np

from agents.run_files import RunError, read_run
from agents.zoo_config import algo_class
from surg_envs.policy import Policy


def read_policy_run(run_dir: str | Path) -> dict:
    """The run record of a ``surg-envs train`` run (``run.json``) or of an rl-zoo3 run directory
    (``logs/<algo>/<EnvName>_<n>/``, see :mod:`agents.zoo`); ``ValueError`` (one line) for anything else."""
    from agents.zoo import is_zoo_run, read_zoo_run

    if not (Path(run_dir) / "run.json").is_file() and is_zoo_run(run_dir):
        return read_zoo_run(run_dir)
    return read_run(run_dir)


class SB3Policy(Policy):
    """Loads ``final_model.zip`` (and ``vecnormalize.pkl`` if present) from a run directory (or the model and
    statistics of an rl-zoo3 run directory); acts
    deterministically on observations normalised with the training statistics.

    Raises ``ValueError`` if the run was trained on another env than the one evaluated, or its observation or
    action space differs.

    A residual run (``run.json`` key ``residual``, :mod:`agents.residual`) rebuilds its base controller from the
    recorded name and parameters (it needs the env's ``env_params``) and acts with ``base + scale * agent``, as in
    training.
    """

    name = "sb3"

    def __init__(self, observation_space, action_space, env_params=None, *, run_dir: str, env_id: str,
                 device: str = "cpu"):
        super().__init__(observation_space, action_space, env_params)
        run = read_policy_run(run_dir)
        if run["env_id"] != env_id:
            raise RunError(f"{run_dir} was trained on {run['env_id']} ({run['algo']}), not on {env_id}")
        model_path = Path(run.get("model_path") or Path(run_dir) / "final_model.zip")
        if not model_path.is_file():
            raise RunError(f"{run_dir} has no final_model.zip (training not finished? resume it first)")
        self.run = run
        self.params = {"run_dir": str(run_dir), "algo": run["algo"], "timesteps": run["timesteps_done"],
                       "device": device}
        # a behaviour-cloning run (algo "bc") saves an ordinary SB3 model of class run["sb3_class"]
        self.model = algo_class(run.get("sb3_class", run["algo"])).load(str(model_path), device=device)
        self.residual = None
        if run.get("residual"):
            from agents.residual import ResidualController

            self.residual = ResidualController(run["residual"], env_id, observation_space, action_space,
                                               env_params)
            self.params["residual"] = run["residual"]
            observation_space = self.residual.observation_space(observation_space, action_space)
        if self.model.observation_space.shape != observation_space.shape:
            raise RunError(f"{run_dir}: the model expects observations of shape {self.model.observation_space.shape}, "
                           f"the env gives {observation_space.shape} (different env kwargs?)")
        vn = Path(run.get("vecnormalize_path") or Path(run_dir) / "vecnormalize.pkl")
        self.normalizer = None
        if vn.is_file():
            with open(vn, "rb") as fh:
                self.normalizer = pickle.load(fh)

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        if self.residual is not None:
            self.residual.reset(seed)

    def act(self, observation):
        if self.residual is not None:
            a_base = self.residual.base_action(observation)
            return self.residual.combine(a_base, self._agent_act(self.residual.agent_observation(observation,
                                                                                                 a_base)))
        return self._agent_act(observation)

    def _agent_act(self, observation):
        obs = np.asarray(observation, dtype=np.float32)[None]
        if self.normalizer is not None:
            obs = self.normalizer.normalize_obs(obs)
        action, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(action[0], dtype=np.float32)
