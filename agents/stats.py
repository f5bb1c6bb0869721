"""Benchmark statistics with rliable (Agarwal et al., "Deep RL at the Edge of the Statistical Precipice", NeurIPS
2021): interquartile mean (IQM) over seeds with 95 % stratified bootstrap confidence intervals, optimality gap and
probability of improvement against each reference controller, and learning curves with confidence bands.

Conventions (they are what the numbers mean):

* A *run* is one training seed; its score on an env is the mean of a metric over the benchmark's evaluation
  episodes (the same episode seeds for every policy). IQM and CIs are over runs (``rliable.library.
  get_interval_estimates``: percentile stratified bootstrap, :data:`REPS` replications, ``random_state`` 0, so the
  numbers are reproducible).
* Against a reference controller ``ref`` on an env, the score is normalised with the ``zero`` policy (hold still)
  as the floor: ``s = (R - R_zero) / (R_ref - R_zero)`` on the episode return, so ``ref`` scores 1 and holding still
  0. Where the reference does not score above holding still (``R_ref <= R_zero``: an env whose reward ranks
  inaction first) there is no such scale: no normalised score or optimality gap is given (``not_normalised`` says
  why), only the probability of improvement. The optimality gap is ``mean(max(1 - s, 0))`` (0: every run at least as good as the reference), the
  probability of improvement ``P(R_agent > R_ref)`` (Mann-Whitney U; the reference is deterministic given the
  episode seeds, so it is one run: PI is the fraction of seeds that beat it, with a bootstrap CI over seeds).
* Across envs (the ``aggregate`` block) the tasks are the envs, each normalised against its paper controller
  (``reference_policy`` of its registration row); the bootstrap is stratified by env.
* Learning curves: each seed's training-episode returns, smoothed with a moving average, interpolated on a common
  grid of env steps; the band is the 95 % CI of the IQM over seeds at each grid point.

``rliable`` comes with the ``stats`` extra (``pip install 'surg-envs[stats]'``; arch, its bootstrap backend, needs
pandas < 3).
"""

from __future__ import annotations

import numpy as np

REPS = 2000
CONFIDENCE = 0.95
GRID = 50


class StatsUnavailable(ImportError):
    pass


def _rliable():
    try:
        from rliable import library, metrics
    except ImportError as e:
        raise StatsUnavailable(f"benchmark statistics need rliable: pip install 'surg-envs[stats]' ({e})") from None
    return library, metrics


def _estimates(score_dict: dict, func, reps: int):
    """``rliable.library.get_interval_estimates`` made reproducible: rliable 1.2 draws its resampling indices
    from NumPy's global generator (``np.random.choice``, whatever ``random_state`` says), so it is seeded with 0
    for the call and its previous state restored afterwards."""
    import warnings

    library, _ = _rliable()
    state = np.random.get_state()
    np.random.seed(0)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)  # arch: random_state is deprecated
            return library.get_interval_estimates(score_dict, func, reps=reps, confidence_interval_size=CONFIDENCE,
                                                  random_state=np.random.RandomState(0))
    finally:
        np.random.set_state(state)


def interval(scores: np.ndarray, statistic: str = "iqm", reps: int = REPS) -> dict:
    """Point estimate and 95 % stratified bootstrap CI of ``statistic`` (``iqm``, ``mean``, ``median`` or
    ``optimality_gap``) of a ``(n_runs, n_tasks)`` score matrix."""
    _, metrics = _rliable()
    fn = {"iqm": metrics.aggregate_iqm, "mean": metrics.aggregate_mean, "median": metrics.aggregate_median,
          "optimality_gap": metrics.aggregate_optimality_gap}[statistic]
    scores = np.asarray(scores, dtype=float)
    if scores.ndim == 1:
        scores = scores[:, None]
    point, ci = _estimates({"x": scores}, lambda s: np.array([fn(s)]), reps)
    return {"value": float(point["x"][0]), "ci": [float(ci["x"][0, 0]), float(ci["x"][1, 0])],
            "n_runs": int(scores.shape[0])}


def probability_of_improvement(x: np.ndarray, y: np.ndarray, reps: int = REPS) -> dict:
    """``P(X > Y)`` averaged over tasks, for ``(n_runs_x, n_tasks)`` and ``(n_runs_y, n_tasks)`` matrices, with its
    stratified bootstrap CI."""
    _, metrics = _rliable()
    x, y = (np.asarray(a, dtype=float).reshape(len(a), -1) for a in (x, y))
    point, ci = _estimates({"p": (x, y)}, lambda a, b: np.array([metrics.probability_of_improvement(a, b)]), reps)
    return {"value": float(point["p"][0]), "ci": [float(ci["p"][0, 0]), float(ci["p"][1, 0])]}


def normalized(returns, reference: float, floor: float) -> np.ndarray | None:
    """``(R - floor) / (reference - floor)``; None when the reference does not score above the floor (equal: nothing
    to normalise by; below: the scale would flip, an agent worse than holding still would come out above 1)."""
    span = reference - floor
    if not np.isfinite(span) or span < 1e-12 * max(1.0, abs(reference)):
        return None
    return (np.asarray(returns, dtype=float) - floor) / span


def _run_means(runs, key):
    return np.array([r["aggregate"][key]["mean"] for r in runs if "mean" in r["aggregate"].get(key, {})])


def _vs_reference(agent_returns, ref_return, zero_return, reps):
    s = normalized(agent_returns, ref_return, zero_return)
    out = {"reference_return": ref_return, "zero_return": zero_return}
    if s is None:
        out["not_normalised"] = ("R_ref = R_zero" if ref_return == zero_return else
                                 "R_ref < R_zero: the reference scores below holding still")
    else:
        out["normalized_iqm"] = interval(s, "iqm", reps)
        out["optimality_gap"] = interval(s, "optimality_gap", reps)
    out["probability_of_improvement"] = probability_of_improvement(agent_returns, np.array([ref_return]), reps)
    return out


def benchmark_statistics(results: dict, reference_policies: dict, paper_reference: dict,
                         key_metrics: dict, reps: int = REPS) -> dict:
    """The ``statistics`` block of a benchmark's ``results.json`` (see the module docstring).

    ``reference_policies[env]``: the env's reference controllers; ``paper_reference[env]``: its paper controller;
    ``key_metrics[env]``: the metrics to give IQM and CIs for."""
    stats = {"method": "rliable: IQM over seeds, percentile stratified bootstrap", "reps": reps,
             "confidence": CONFIDENCE, "envs": {}, "aggregate": {}}
    per_task: dict[str, list] = {}
    for env_id, entry in results["envs"].items():
        zero = entry["reference"].get("zero", {}).get("aggregate", {}).get("episode_return", {}).get("mean")
        env_stats = {}
        for algo, a in entry["agents"].items():
            runs = a["runs"]
            row = {"n_seeds": len(runs), "metrics": {}, "vs_reference": {}}
            for key in key_metrics[env_id]:
                values = _run_means(runs, key)
                if values.size == len(runs) and values.size:
                    row["metrics"][key] = interval(values, "iqm", reps)
            returns = _run_means(runs, "episode_return")
            if returns.size and zero is not None:
                for ref in reference_policies[env_id]:
                    ref_ret = entry["reference"].get(ref, {}).get("aggregate", {}).get("episode_return", {})
                    if "mean" in ref_ret:
                        row["vs_reference"][ref] = _vs_reference(returns, ref_ret["mean"], zero, reps)
                paper = paper_reference.get(env_id)
                ref_ret = entry["reference"].get(paper, {}).get("aggregate", {}).get("episode_return", {})
                s = normalized(returns, ref_ret["mean"], zero) if "mean" in ref_ret else None
                if s is not None:
                    per_task.setdefault(algo, []).append((env_id, s, returns, ref_ret["mean"]))
            env_stats[algo] = row
        stats["envs"][env_id] = env_stats
    for algo, tasks in per_task.items():
        n = min(len(t[1]) for t in tasks)
        s = np.stack([t[1][:n] for t in tasks], axis=1)
        x = np.stack([t[2][:n] for t in tasks], axis=1)
        y = np.array([[t[3] for t in tasks]])
        stats["aggregate"][algo] = {"envs": [t[0] for t in tasks], "against": "each env's paper controller",
                                    "normalized_iqm": interval(s, "iqm", reps),
                                    "optimality_gap": interval(s, "optimality_gap", reps),
                                    "probability_of_improvement": probability_of_improvement(x, y, reps)}
    return stats


def curve_band(runs, grid: int = GRID, reps: int = 500) -> dict | None:
    """IQM learning curve over seeds with its 95 % CI band: ``{"steps", "iqm", "low", "high"}`` on ``grid``
    points up to the shortest run's last step; None with fewer than 2 seeds with episodes."""
    from scipy.stats import trim_mean

    curves = []
    for r in runs:
        steps, ret = np.asarray(r["curve"]["steps"], float), np.asarray(r["curve"]["episode_return"], float)
        if ret.size >= 2:
            k = max(1, min(10, ret.size // 5))
            curves.append((steps[k - 1:], np.convolve(ret, np.ones(k) / k, mode="valid")))
    if len(curves) < 2:
        return None
    end = min(c[0][-1] for c in curves)
    start = max(c[0][0] for c in curves)
    if end <= start:
        return None
    xs = np.linspace(start, end, grid)
    ys = np.stack([np.interp(xs, s, v) for s, v in curves])[:, None, :]  # (runs, 1 task, grid)
    # rliable's aggregate_iqm at every grid point at once (trim_mean over runs x tasks, 25 % cut each side)
    point, ci = _estimates({"c": ys}, lambda a: trim_mean(a.reshape(-1, a.shape[-1]), 0.25, axis=0), reps)
    return {"steps": xs.tolist(), "iqm": point["c"].tolist(), "low": ci["c"][0].tolist(),
            "high": ci["c"][1].tolist(), "n_seeds": len(curves)}


def _ci(d) -> str:
    return f"{d['value']:.4g} [{d['ci'][0]:.4g}, {d['ci'][1]:.4g}]"


def markdown(stats: dict) -> str:
    """The statistics tables of ``results.md``."""
    pct = int(100 * stats["confidence"])
    lines = [f"## Statistics ({stats['method']}, {stats['reps']} replications, {pct} % CIs)", "",
             "IQM over seeds of each seed's mean over the evaluation episodes, [95 % CI]. Normalised return: "
             "(R - R_zero) / (R_ref - R_zero) (the reference = 1, holding still = 0); optimality gap: "
             "mean(max(1 - normalised, 0)); P(improvement): P(R_agent > R_ref) over seeds.", ""]
    for env_id, algos in stats["envs"].items():
        if not algos:
            continue
        keys = list(dict.fromkeys(k for row in algos.values() for k in row["metrics"]))
        lines += [f"### {env_id}", "", "| agent | seeds | " + " | ".join(f"{k} IQM" for k in keys) + " |",
                  "|" + "---|" * (2 + len(keys))]
        for algo, row in algos.items():
            lines.append(f"| {algo} | {row['n_seeds']} | "
                         + " | ".join(_ci(row["metrics"][k]) if k in row["metrics"] else "-" for k in keys) + " |")
        lines += ["", "| agent | against | normalised return IQM | optimality gap | P(improvement) |",
                  "|---|---|---|---|---|"]
        for algo, row in algos.items():
            for ref, v in row["vs_reference"].items():
                nq = _ci(v["normalized_iqm"]) if "normalized_iqm" in v else f"- ({v.get('not_normalised', '')})"
                og = _ci(v["optimality_gap"]) if "optimality_gap" in v else "-"
                lines.append(f"| {algo} | {ref} | {nq} | {og} | {_ci(v['probability_of_improvement'])} |")
        lines.append("")
    if stats["aggregate"]:
        lines += ["### Across envs (each normalised against its paper controller)", "",
                  "| agent | envs | normalised return IQM | optimality gap | P(improvement) |", "|---|---|---|---|---|"]
        for algo, a in stats["aggregate"].items():
            lines.append(f"| {algo} | {', '.join(a['envs'])} | {_ci(a['normalized_iqm'])} | "
                         f"{_ci(a['optimality_gap'])} | {_ci(a['probability_of_improvement'])} |")
        lines.append("")
    return "\n".join(lines)


def draw_bands(ax, entry: dict) -> None:
    """Add each agent's IQM learning curve and its 95 % CI band (from ``curve_band``) to a matplotlib axis."""
    for i, (algo, a) in enumerate(entry["agents"].items()):
        band = a.get("curve_band")
        if band:
            ax.plot(band["steps"], band["iqm"], color=f"C{i}", lw=2, label=f"{algo} IQM ({band['n_seeds']} seeds)")
            ax.fill_between(band["steps"], band["low"], band["high"], color=f"C{i}", alpha=0.2,
                            label=f"{algo} 95 % CI")


def attach_curve_bands(entry: dict, log=lambda m: None) -> None:
    """Store each agent's ``curve_band`` in a benchmark env entry (skipped, with one log line, without rliable)."""
    try:
        for a in entry["agents"].values():
            a["curve_band"] = curve_band(a["runs"])
    except StatsUnavailable as e:
        log(f"[benchmark] no learning-curve bands: {e}")


def add_statistics(results: dict, log=lambda m: None) -> str:
    """Compute ``results["statistics"]`` (:func:`benchmark_statistics`) for a benchmark record and return its
    markdown; without rliable, one log line and a note in the markdown instead."""
    from baselines import registry
    from surg_envs.registration import entry

    envs = list(results["envs"])
    try:
        results["statistics"] = benchmark_statistics(
            results, {e: registry.reference_policies(e) for e in envs},
            {e: getattr(entry(e), "reference_policy", None) for e in envs},
            {e: (entry(e).key_metrics if entry(e) else ("episode_return",)) for e in envs})
    except StatsUnavailable as e:
        log(f"[benchmark] no statistics: {e}")
        return f"\nNo statistics (IQM, CIs): {e}\n"
    return "\n" + markdown(results["statistics"])
