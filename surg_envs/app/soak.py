"""``surg-envs soak``: run an env for many steps and count what should never happen.

Reports steps, episodes, steps/s, non-finite observations or rewards, observations outside the space, MuJoCo
warnings (``mjData.warning`` counters, summed over every step), Python warnings, unstable steps
(``info["sim_unstable"]``) with their reasons, exceptions, termination reasons, and the growth of the process's
resident memory between the end of a warm-up (the first 10 % of the steps) and the end. Results as JSON and a
table (:func:`markdown`).
"""

from __future__ import annotations

import math
import os
import sys
import time
import warnings
from collections import Counter

import gymnasium as gym
import numpy as np

from surg_envs.results import stamp


def rss_mb() -> float:
    """Resident set size of this process (MB): ``/proc/self/statm`` on Linux, else the peak from ``getrusage``."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        import resource

        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return peak / 2**20 if sys.platform == "darwin" else peak / 1024


def _finite(obs) -> bool:
    if isinstance(obs, dict):
        return all(_finite(v) for v in obs.values())
    return bool(np.all(np.isfinite(obs)))


def soak(env_id: str, steps: int, *, policy: str = "random", seed: int = 0, env_kwargs: dict | None = None,
         progress: bool = True, every_s: float = 10.0) -> dict:
    """Run ``steps`` control steps of ``env_id`` under ``policy`` (reset with seed ``seed + episode``)."""
    from baselines import registry

    env = gym.make(env_id, **dict(env_kwargs or {}))
    pol = registry.policy_for(env, policy)
    u = env.unwrapped
    counts = Counter()
    reasons, unstable_reasons, exceptions = Counter(), Counter(), Counter()
    warmup = max(1, steps // 10)
    mem0 = mem_warm = rss_mb()
    episode = 0
    t0 = last = time.perf_counter()

    def mujoco_warnings() -> int:
        return int(u.data.warning.number.sum()) if hasattr(u, "data") else 0

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        obs, _ = env.reset(seed=seed)
        pol.reset(seed=seed)
        for i in range(steps):
            if i == warmup:
                mem_warm = rss_mb()
            before = mujoco_warnings()
            try:
                obs, reward, terminated, truncated, info = env.step(pol.act(obs))
            except Exception as e:  # counted, not hidden: a soak must report every failure
                exceptions[f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"[:200]] += 1
                terminated, truncated, info, reward = True, False, {"termination_reason": "exception"}, 0.0
            after = mujoco_warnings()
            counts["mujoco_warnings"] += max(0, after - before)
            if not _finite(obs):
                counts["nonfinite_observations"] += 1
            elif not env.observation_space.contains(obs):
                counts["observations_outside_space"] += 1
            if not math.isfinite(float(reward)):
                counts["nonfinite_rewards"] += 1
            if info.get("sim_unstable"):
                counts["unstable_steps"] += 1
                unstable_reasons[str(info.get("unstable_reason", "")) or "unstable"] += 1
            if terminated or truncated:
                reasons[str(info.get("termination_reason", "")) or "?"] += 1
                episode += 1
                obs, _ = env.reset(seed=seed + episode)
                pol.reset(seed=seed + episode)
            now = time.perf_counter()
            if progress and now - last >= every_s:
                last = now
                print(f"[soak] {env_id}: {i + 1:,}/{steps:,} steps, {episode} episodes, "
                      f"{(i + 1) / (now - t0):,.0f} steps/s", file=sys.stderr, flush=True)
        python_warnings = Counter(f"{w.category.__name__}: {str(w.message).splitlines()[0]}"[:200] for w in caught)
    wall = time.perf_counter() - t0
    mem_end = rss_mb()
    env.close()
    record = {
        "env_id": env_id, "policy": policy, "seed": seed, "env_kwargs": dict(env_kwargs or {}), "steps": steps,
        "episodes": episode, "wall_time_s": wall, "steps_per_s": steps / max(wall, 1e-9),
        "nonfinite_observations": counts["nonfinite_observations"],
        "observations_outside_space": counts["observations_outside_space"],
        "nonfinite_rewards": counts["nonfinite_rewards"], "mujoco_warnings": counts["mujoco_warnings"],
        "python_warnings": sum(python_warnings.values()), "python_warning_messages": dict(python_warnings),
        "unstable_steps": counts["unstable_steps"], "unstable_reasons": dict(unstable_reasons),
        "exceptions": sum(exceptions.values()), "exception_messages": dict(exceptions),
        "termination_reasons": dict(reasons),
        "memory_mb": {"start": mem0, "after_warmup": mem_warm, "end": mem_end},
        "memory_growth_mb": mem_end - mem_warm,
    }
    return stamp(record, seeds=[seed], config={"env_id": env_id, "steps": steps, "policy": policy,
                                               "env_kwargs": dict(env_kwargs or {})})


COLUMNS = (("steps", "steps", "{:,}"), ("episodes", "episodes", "{:,}"), ("steps/s", "steps_per_s", "{:,.0f}"),
           ("NaN obs", "nonfinite_observations", "{}"), ("obs outside space", "observations_outside_space", "{}"),
           ("NaN reward", "nonfinite_rewards", "{}"), ("MuJoCo warnings", "mujoco_warnings", "{}"),
           ("Python warnings", "python_warnings", "{}"), ("unstable steps", "unstable_steps", "{}"),
           ("exceptions", "exceptions", "{}"), ("memory growth (MB)", "memory_growth_mb", "{:.2f}"))


def markdown(records: list[dict]) -> str:
    """One row per soaked env."""
    lines = ["| env | policy | " + " | ".join(c[0] for c in COLUMNS) + " |", "|---|---|" + "---|" * len(COLUMNS)]
    for r in records:
        lines.append(f"| {r['env_id']} | {r['policy']} | " + " | ".join(fmt.format(r[key]) for _, key, fmt in COLUMNS)
                     + " |")
    for r in records:
        if r["unstable_reasons"] or r["exception_messages"] or r["python_warning_messages"]:
            lines.append(f"\n{r['env_id']}: unstable {r['unstable_reasons']}, exceptions {r['exception_messages']}, "
                         f"warnings {r['python_warning_messages']}")
    return "\n".join(lines)
