"""``surg-envs benchmark``: every reference controller and every configured agent, over seeds, on the same
metrics. Writes ``results.json``, ``results.md`` and one learning-curve plot per env (reference controllers as
horizontal lines)."""

from __future__ import annotations

import os
import sys
import time
from datetime import datetime, timezone

import numpy as np

from agents.run_files import RunError, read_run
from agents.stats import add_statistics, attach_curve_bands, draw_bands
from agents.train import evaluation_env_kwargs, learning_curve, train
from agents.zoo_config import ConfigError, load_budget, load_hyperparameters
from baselines import registry
from surg_envs.evaluation import aggregate, evaluate
from surg_envs.registration import entry
from surg_envs.results import machine_info, package_versions
from surg_envs.results import write_record

EVAL_SEED = 10_000  # evaluation episodes use seeds disjoint from training


def key_metrics(env_id: str) -> tuple[str, ...]:
    e = entry(env_id)
    return e.key_metrics if e is not None else ("episode_return", "episode_length")


def _evaluate_policy(env_id, name, episodes, progress):
    def factory(env):
        return registry.policy_for(env, name)

    return evaluate(env_id, factory, episodes=episodes, seed=EVAL_SEED, env_kwargs=registry.env_kwargs_for(name, env_id),
                    policy_name=name, progress=progress, keep_traces=0)


def _evaluate_run(env_id, run_dir, episodes, progress):
    from agents.sb3_policy import SB3Policy

    def factory(env):
        return SB3Policy(env.observation_space, env.action_space, env.unwrapped.policy_params(), run_dir=run_dir,
                         env_id=env_id)

    return evaluate(env_id, factory, episodes=episodes, seed=EVAL_SEED, policy_name=f"sb3:{run_dir}",
                    env_kwargs=evaluation_env_kwargs(read_run(run_dir)), progress=progress, keep_traces=0)


def _train_or_reuse(env_id, algo, seed, steps, run_dir, overwrite, progress, log) -> dict:
    """Train a benchmark run, or reuse/continue the one already in ``run_dir``: a finished run of the same env,
    algorithm, seed and budget is reused, an unfinished one resumed. Another run there is replaced only with
    ``overwrite`` (and then only its own files, see ``agents/run_files.py``)."""
    if os.path.isfile(os.path.join(run_dir, "run.json")) and not overwrite:
        prev = read_run(run_dir)
        same = (prev["env_id"], prev["algo"], prev.get("seed"), prev.get("target_timesteps")) == (
            env_id, algo, seed, steps)
        if not same:
            raise RunError(f"{run_dir} holds another run ({prev['algo']} on {prev['env_id']}, seed "
                           f"{prev.get('seed')}, {prev.get('target_timesteps')} steps); pass --overwrite to replace "
                           f"it or choose another --out")
        log(f"[benchmark] {run_dir}: " + ("reusing the finished run" if prev.get("status") == "done" else
                                          "resuming the unfinished run"))
        return train(env_id, algo, timesteps=steps, resume=run_dir, progress=progress, tensorboard=True, log=log)
    return train(env_id, algo, seed=seed, timesteps=steps, out=run_dir, overwrite=overwrite, progress=progress,
                 tensorboard=True, log=log)


def benchmark_run(env_id, algo, seed, steps, run_dir, episodes, progress, overwrite=False, log=None) -> dict:
    """Train and evaluate one (env, algo, seed) run: its record in ``results.json`` (run by the executor,
    ``agents/executors.py``, in this process or as a Ray task)."""
    log = log or ((lambda m: print(m, file=sys.stderr, flush=True)) if progress else (lambda m: None))
    log(f"[benchmark] {env_id}: training {algo} seed {seed} for {steps:,} steps -> {run_dir}")
    info = _train_or_reuse(env_id, algo, seed, steps, run_dir, overwrite, progress, log)
    res = _evaluate_run(env_id, run_dir, episodes, progress)
    curve = learning_curve(run_dir)
    return {"seed": seed, "run_dir": run_dir, "timesteps": info["timesteps_done"],
            "device": info.get("device"),
            "train_wall_time_s": info["wall_time_s"], "steps_per_s": info.get("steps_per_s"),
            "aggregate": res["aggregate"],
            "curve": {"steps": curve[0].tolist(), "episode_return": curve[1].tolist()}}


def run_benchmark(envs, algos, *, seeds: int = 5, budget: str = "small", out_dir: str = "benchmark",
                  episodes: int = 5, progress: bool = True, timesteps: int | None = None, executor: str = "local",
                  address: str | None = None, overwrite: bool = False) -> dict[str, str]:
    """``executor``: ``local`` or ``ray`` (``address``: an existing Ray cluster), see ``agents/executors.py``.
    A finished run in a run directory is reused, an unfinished one resumed; another run there is replaced only
    with ``overwrite``."""
    if timesteps is not None and (isinstance(timesteps, bool) or not isinstance(timesteps, int) or timesteps < 1):
        raise RunError(f"timesteps must be a positive integer, got {timesteps!r}")
    from agents.executors import RunJob, gather_all, make_executor

    log = (lambda m: print(m, file=sys.stderr, flush=True)) if progress else (lambda m: None)
    runner = make_executor(executor, log, address)  # a bad executor or unreachable address fails before any work
    os.makedirs(out_dir, exist_ok=True)
    # --timesteps replaces the budget: the record says so rather than naming a budget that was not used
    results = {"created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
               "budget": budget if timesteps is None else f"{timesteps:,} steps (--timesteps)",
               "seeds": seeds, "episodes": episodes, "versions": package_versions(), "machine": machine_info(),
               "envs": {}}
    for env_id in envs:
        entry = {"reference": {}, "agents": {}}
        for name in registry.policies_for_env(env_id):
            log(f"[benchmark] {env_id}: evaluating reference policy {name}")
            t0 = time.perf_counter()
            res = _evaluate_policy(env_id, name, episodes, progress)  # per-episode progress lines
            entry["reference"][name] = {"aggregate": res["aggregate"], "wall_time_s": time.perf_counter() - t0}
        for algo in algos:
            try:
                hp, _ = load_hyperparameters(algo, env_id)
            except ConfigError as e:
                log(f"[benchmark] {env_id}: skipping {algo}: {e}")
                continue
            steps = int(timesteps or load_budget(budget, env_id, algo, hp))
            runs = [runner.submit(RunJob(env_id, algo, seed, steps, os.path.join(
                out_dir, "runs", f"{env_id.split('/')[-1]}_{algo}_s{seed}"), episodes, progress, overwrite))
                for seed in range(seeds)]  # local: trained now; ray: running as tasks, gathered below
            entry["agents"][algo] = {"timesteps": steps, "runs": runs}
        results["envs"][env_id] = entry
    try:
        agents = [a for e in results["envs"].values() for a in e["agents"].values()]
        for a, runs in zip(agents, gather_all(runner, [a["runs"] for a in agents])):
            a["runs"] = runs
    finally:
        runner.close()
    for env_id, entry in results["envs"].items():
        for a in entry["agents"].values():
            a["aggregate"] = _across_seeds(a["runs"], env_id)
        attach_curve_bands(entry, log)
        _plot_curves(env_id, entry, os.path.join(out_dir, f"curve_{env_id.split('/')[-1]}.png"))
    stats_md = add_statistics(results, log)  # rliable IQM, CIs, optimality gap, P(improvement)
    paths = write_record(out_dir, "results", results, markdown(results) + stats_md)
    for env_id in envs:
        paths[f"curve {env_id}"] = os.path.join(out_dir, f"curve_{env_id.split('/')[-1]}.png")
    return paths


def _across_seeds(runs, env_id) -> dict:
    """Mean and spread over seeds of each seed's mean metric."""
    per_seed = [{key: r["aggregate"][key]["mean"] for key in key_metrics(env_id)
                 if "mean" in r["aggregate"].get(key, {})} for r in runs]
    return aggregate(per_seed)


def _collision_rate(agg) -> float:
    return float(agg.get("collided", {}).get("mean", 0.0))


def _failure_note(agg) -> str:
    c = agg.get("collided")
    if not c or not c.get("mean"):
        return ""
    return f" FAILED: collided in {round(c['mean'] * c['n'])}/{c['n']} episodes"


def _fmt(a) -> str:
    if not a or "mean" not in a:
        return "-"
    return f"{a['mean']:.4g} ± {a['std']:.2g}" if a.get("n", 1) > 1 else f"{a['mean']:.4g}"


def markdown(results) -> str:
    v, m = results["versions"], results["machine"]
    lines = [f"Benchmark {results['created']}, budget `{results['budget']}`, {results['seeds']} seed(s), "
             f"{results['episodes']} evaluation episodes per policy (seeds {EVAL_SEED}+). Machine: {m['platform']}, "
             f"{m['cpu_count']} CPUs, no GPU. Versions: python {v.get('python')}, surg-envs {v.get('surg-envs')}, "
             f"mujoco {v.get('mujoco')}, gymnasium {v.get('gymnasium')}, stable-baselines3 "
             f"{v.get('stable-baselines3')}, torch {v.get('torch')}.", ""]
    for env_id, entry in results["envs"].items():
        keys = key_metrics(env_id)
        lines += [f"### {env_id}", "", "| policy | steps | train wall time (s) | " + " | ".join(keys) + " |",
                  "|" + "---|" * (3 + len(keys))]
        # a collided episode is a failure: rank policies by their collision rate first (their RMS covers only
        # the steps before the crash)
        for name, r in sorted(entry["reference"].items(), key=lambda kv: _collision_rate(kv[1]["aggregate"])):
            lines.append(f"| {name} (reference){_failure_note(r['aggregate'])} | - | - | "
                         + " | ".join(_fmt(r["aggregate"].get(k)) for k in keys) + " |")
        for algo, a in entry["agents"].items():
            wall = [r["train_wall_time_s"] for r in a["runs"]]
            lines.append(f"| {algo} ({len(a['runs'])} seeds) | {a['timesteps']:,} | {np.mean(wall):.0f} | "
                         + " | ".join(_fmt(a["aggregate"].get(k)) for k in keys) + " |")
        lines.append("")
    return "\n".join(lines)


def _plot_curves(env_id, entry, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 5))
    for i, (algo, a) in enumerate(entry["agents"].items()):
        for j, r in enumerate(a["runs"]):
            steps, ret = np.asarray(r["curve"]["steps"]), np.asarray(r["curve"]["episode_return"])
            if ret.size:
                k = max(1, min(10, ret.size // 5))
                smooth = np.convolve(ret, np.ones(k) / k, mode="valid")
                ax.plot(steps[k - 1:], smooth, color=f"C{i}", alpha=0.3, lw=0.7, label=algo if j == 0 else None)
    draw_bands(ax, entry)
    for j, (name, r) in enumerate(entry["reference"].items()):
        agg = r["aggregate"].get("episode_return")
        if agg:
            ax.axhline(agg["mean"], color=f"C{j + 3}", ls="--", lw=1, label=f"{name} (reference)")
    ax.set_xlabel("env steps")
    ax.set_ylabel("episode return (training episodes; references: evaluation mean)")
    ax.set_yscale("symlog")
    ax.set_title(f"{env_id}: learning curves")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
