"""Run a policy for N episodes and summarise it: per-episode metrics, aggregates, JSON, a readable table.

Episode ``i`` resets the env with seed ``seed + i`` and the policy with the same seed, so a result is
reproducible from its JSON record (env id, env kwargs, policy name and parameters, seed).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Mapping
from datetime import datetime, timezone

import gymnasium as gym
import numpy as np

from surg_envs.metrics import recorder_for
from surg_envs.results import machine_info, package_versions, provenance, to_jsonable

SCHEMA_VERSION = 1


def flatten(metrics: Mapping, prefix: str = "") -> dict:
    out = {}
    for k, v in metrics.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def aggregate(per_episode: list[Mapping]) -> dict[str, dict]:
    """Mean, std, min, max of every numeric metric (bools as rates; None values skipped and counted)."""
    flat = [flatten(ep) for ep in per_episode]
    keys = list(dict.fromkeys(k for ep in flat for k in ep))
    agg = {}
    for k in keys:
        values = [ep.get(k) for ep in flat]
        nums = [float(v) for v in values if isinstance(v, (int, float, bool, np.floating)) and v is not None]
        if not nums:
            if all(isinstance(v, str) for v in values if v is not None):
                counts: dict[str, int] = {}
                for v in values:
                    counts[str(v)] = counts.get(str(v), 0) + 1
                agg[k] = {"counts": counts}
            continue
        arr = np.array(nums)
        agg[k] = {"mean": float(arr.mean()), "std": float(arr.std()), "min": float(arr.min()),
                  "max": float(arr.max()), "n": len(nums), "n_missing": len(values) - len(nums)}
    return agg


def run_episode(env, policy, seed: int, recorder_cls) -> tuple[dict, dict]:
    obs, info = env.reset(seed=seed)
    policy.reset(seed=seed)
    rec = recorder_cls(env, policy)
    rec.on_reset(obs, info)
    while True:
        action = policy.act(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        rec.on_step(obs, reward, info, policy.estimates)
        if terminated or truncated:
            break
    return rec.metrics(), rec.traces()


def evaluate(env_id: str, make_policy: Callable, *, episodes: int = 5, seed: int = 0,
             env_kwargs: Mapping | None = None, policy_name: str = "", policy_params: Mapping | None = None,
             progress: bool = True, keep_traces: int = 1) -> dict:
    """Evaluate; ``make_policy(env)`` builds the policy for the made env. Returns the JSON-ready result with
    ``traces`` (the first ``keep_traces`` episodes' time series, not JSON-serialised) attached."""
    env_kwargs = dict(env_kwargs or {})
    env = gym.make(env_id, **env_kwargs)
    policy = make_policy(env)
    recorder_cls = recorder_for(env_id)
    per_episode, traces = [], []
    t_start = time.perf_counter()
    for i in range(episodes):
        t0 = time.perf_counter()
        metrics, tr = run_episode(env, policy, seed + i, recorder_cls)
        per_episode.append({"episode": i, "seed": seed + i, "wall_time_s": time.perf_counter() - t0,
                            "metrics": metrics})
        if i < keep_traces:
            traces.append(tr)
        if progress:
            head = ", ".join(f"{k}={_fmt(v)}" for k, v in list(flatten(metrics).items())[:4])
            print(f"[{i + 1}/{episodes}] {env_id} {policy_name}: {head}", file=sys.stderr, flush=True)
    env.close()
    result = {
        "schema_version": SCHEMA_VERSION,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "env_id": env_id,
        "env_kwargs": env_kwargs,
        "policy": {"name": policy_name, "params": to_jsonable(dict(policy_params if policy_params is not None
                                                                 else getattr(policy, "params", {})))},
        "seed": seed,
        "episodes": episodes,
        "wall_time_s": time.perf_counter() - t_start,
        "versions": package_versions(),
        "machine": machine_info(),
        "provenance": provenance(seeds=[seed + i for i in range(episodes)],
                                 config={"env_id": env_id, "env_kwargs": env_kwargs, "policy": policy_name}),
        "per_episode": [to_jsonable(ep) for ep in per_episode],
        "aggregate": aggregate([ep["metrics"] for ep in per_episode]),
    }
    result["traces"] = traces
    return result


def format_table(result: Mapping) -> str:
    """A plain-text table: metric, mean, std, min, max (n)."""
    rows = [("metric", "mean", "std", "min", "max", "n")]
    for k, a in result["aggregate"].items():
        if "counts" in a:
            rows.append((k, ", ".join(f"{n}: {c}" for n, c in a["counts"].items()), "", "", "", ""))
        else:
            rows.append((k, _fmt(a["mean"]), _fmt(a["std"]), _fmt(a["min"]), _fmt(a["max"]), str(a["n"])))
    widths = [max(len(r[i]) for r in rows) for i in range(6)]
    lines = ["  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))
             for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    title = f"{result['env_id']}  policy={result['policy']['name']}  episodes={result['episodes']}  seed={result['seed']}"
    c = result["aggregate"].get("collided")
    if c and c.get("mean"):  # a collided episode is a failure, whatever its error over the steps it lasted
        title += (f"\nFAILED: collided in {round(c['mean'] * c['n'])} of {c['n']} episodes (error metrics cover "
                  f"only the steps before the collision)")
    return title + "\n" + "\n".join(lines)


def _fmt(v) -> str:
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, (int, np.integer)):
        return str(v)
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.4g}"
    return str(v)
