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
    rows = []
    for cond, kw in CONDITIONS.items():
        for name in POLICIES:
            env_kwargs = {**kw, **registry.env_kwargs_for(name, ENV_ID)}

            def factory(env, name=name):
                return registry.policy_for(env, name)

            res = evaluate(ENV_ID, factory, episodes=episodes, seed=seed, env_kwargs=env_kwargs, policy_name=name,
                           progress=progress, keep_traces=episodes)
            steady = [float(np.sqrt(np.mean(tr["position_error_mm"][tr["t"] > STEADY_S] ** 2)))
                      for tr in res["traces"]]
            rows.append({"condition": cond, "policy": name, "env_kwargs": env_kwargs, "aggregate": res["aggregate"],
                         "steady_rms_position_error_mm": {"mean": float(np.mean(steady)),
                                                          "std": float(np.std(steady))}})
    return {"rows": rows, "episodes": episodes, "seed": seed, "versions": package_versions(),
            "machine": machine_info()}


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


def write(result, out_dir: str) -> dict[str, str]:
    return write_record(out_dir, "heart_comparison", result, markdown_table(result))
