"""`surg-envs benchmark` (the CLI unchanged) with two one-off restrictions for this machine's time budget:
the reference visual_servo_staged_pixels is left out (35 ms CPU per step, ~9 CPU-minutes per 15,000-step episode),
and PPO trains min(--seeds, 1) seed (SAC/TD3 get --seeds)."""
import builtins
import sys

import agents.benchmark as B
from baselines import registry

_orig = registry.policies_for_env
registry.policies_for_env = lambda env_id: [p for p in _orig(env_id) if p != "visual_servo_staged_pixels"]
SEEDS_CAP = {"ppo": 1}
_current = {}
_load_budget = B.load_budget


def _lb(budget, env_id, algo, hp):  # called once per (env, algo) just before that algo's seeds are listed
    _current["algo"] = algo
    return _load_budget(budget, env_id, algo, hp)


B.load_budget = _lb
B.range = lambda n: builtins.range(min(n, SEEDS_CAP.get(_current.get("algo"), n)))  # only `range(seeds)` uses it

from surg_envs.app.cli import main  # noqa: E402

sys.exit(main(["benchmark", *sys.argv[1:]]))
