"""Beating-heart tracking: Duindam & Sastry against the comparators, like with like (same env, seeds, metrics).

Conditions: the default physiology (drifting rates, beat-to-beat variation, noisy pose measurements, ECG-derived
cardiac phase) and a rotation stress test (respiratory rotation x6, cardiac motion x2, regular rhythm) where the
coupling that the linear-sum separation ignores is large. Metrics are taken over the whole 20 s episode and, in
the ``steady`` columns, after 6 s (the estimators use feedback during their 4.5 s warm-up).
"""

from __future__ import annotations

import numpy as np

from baselines import registry
from surg_envs.evaluation import evaluate
from surg_envs.results import machine_info, package_versions
from surg_envs.results import write_record

ENV_ID = "SurgEnvs/BeatingHeart-v0"
POLICIES = ("duindam_sastry", "heart_linear_sum", "heart_feedback", "heart_perfect")
CONDITIONS = {
    "default physiology": {},
    "respiration rotation x6, cardiac x2, regular rhythm": {
        "respiration_rotation_scale": 6.0, "cardiac_scale": 2.0, "beat_jitter_std": 0.0, "rate_drift_std": 0.0,
        "beat_amplitude_std": 0.0},
}
STEADY_S = 6.0


def run_cli(episodes: int = 3, seed: int = 0, robustness: bool = False, progress: bool = True) -> dict:
    rows, traces = [], {}
    for cond, kw in CONDITIONS.items():
        for name in POLICIES:
            env_kwargs = {**kw, **registry.env_kwargs_for(name, ENV_ID)}

            def factory(env, name=name):
                return registry.policy_for(env, name)

            res = evaluate(ENV_ID, factory, episodes=episodes, seed=seed, env_kwargs=env_kwargs, policy_name=name,
                           progress=progress, keep_traces=episodes)
            steady = [float(np.sqrt(np.mean(tr["position_error_mm"][tr["t"] > STEADY_S] ** 2)))
                      for tr in res["traces"]]
            traces[(cond, name)] = {k: res["traces"][0][k] for k in ("t", "position_error_mm")}
            rows.append({"condition": cond, "policy": name, "env_kwargs": env_kwargs, "aggregate": res["aggregate"],
                         "steady_rms_position_error_mm": {"mean": float(np.mean(steady)),
                                                          "std": float(np.std(steady))}})
    return {"rows": rows, "episodes": episodes, "seed": seed, "versions": package_versions(),
            "machine": machine_info(), "traces": traces}


def _cell(agg, key):
    a = agg.get(key)
    if not a or "mean" not in a:
        return "-"
    return f"{a['mean']:.3g}" + (f" ± {a['std']:.2g}" if a.get("n", 1) > 1 else "")


def markdown_table(result) -> str:
    head = ("| condition | policy | rms position (mm) | steady rms position (mm) | max position (mm) | "
            "rms orientation (deg) | prediction rms 0 / 20 / 100 ms (mm) |")
    lines = [head, "|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        a = r["aggregate"]
        pred = " / ".join(_cell(a, f"prediction_rms_mm.{h}ms") for h in (0, 20, 100))
        st = r["steady_rms_position_error_mm"]
        lines.append(f"| {r['condition']} | {r['policy']} | {_cell(a, 'rms_position_error_mm')} | "
                     f"{st['mean']:.3g} ± {st['std']:.2g} | {_cell(a, 'max_position_error_mm')} | "
                     f"{_cell(a, 'rms_orientation_error_deg')} | {pred} |")
    return "\n".join(lines)


def plot(result, path: str) -> None:
    """Top: the position error of each policy over the first episode, per condition; bottom: RMS position error
    (whole episode and after ``STEADY_S``), mean ± std over the episodes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from surg_envs.app.reproductions.policy_bars import bar_panel

    conds = list(CONDITIONS)
    fig, axes = plt.subplots(2, len(conds), figsize=(6.5 * len(conds), 8))
    for col, cond in enumerate(conds):
        ax = axes[0, col]
        for name in POLICIES:
            tr = result["traces"].get((cond, name))
            if tr is not None:
                ax.semilogy(tr["t"], tr["position_error_mm"], lw=0.8, label=name)
        ax.axvline(STEADY_S, color="0.5", ls=":")
        ax.set_title(cond, fontsize=10)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("position error (mm), episode 1")
        ax.legend(fontsize=8)
    steady = [dict(r, aggregate={"steady": r["steady_rms_position_error_mm"]}) for r in result["rows"]]
    bar_panel(axes[1, 0], result["rows"], "condition", "rms_position_error_mm", "rms position error (mm)")
    bar_panel(axes[1, 1], steady, "condition", "steady", f"rms position error after {STEADY_S:g} s (mm)")
    fig.suptitle(f"Beating-heart tracking on {ENV_ID}, {result['episodes']} episode(s) per policy")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write(result, out_dir: str) -> dict[str, str]:
    record = {k: v for k, v in result.items() if k != "traces"}
    return write_record(out_dir, "heart_comparison", record, markdown_table(result), lambda path: plot(result, path))
