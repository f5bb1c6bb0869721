"""Every heart policy on realistic inputs nobody tuned them on: synthetic 4-point surface tracks, a phantom, and an
arrhythmic ECG with artefacts (``SurgEnvs/BeatingHeart-v3``: v1's inputs with the harmonic phases from motion;
issue 14).

Inputs (``surg_envs/physiology/synthetic_signals.py``, seeded):

* ``in vivo tracks``: 4 points ~4 mm apart tracked at 25 Hz for 30 s, heartbeat 0.8 Hz (3 mm p-p rigid) and
  respiration 0.17 Hz (4 mm), 2-3 mm non-rigid deformation, 0.1 mm tracker noise, surface tilted 20 deg off the
  camera axis; no ECG, no ventilator: phases from motion.
* ``phantom tracks``: the same at 1.5 Hz without respiration.
* ``arrhythmic ECG``: 360 Hz, 70 bpm, 15 % premature ventricular contractions, 0.5 mV baseline wander, muscle
  artefact bursts, white noise; the heart motion from the model, timed by the ECG's detected beats.

Each policy runs ``episodes`` episodes (seeds ``seed + i``: initial tool offset and measurement noise differ) over
the horizon; the table reports collisions, survived fraction and errors over the whole episode.
"""

from __future__ import annotations

import numpy as np

from baselines import registry
from surg_envs.app.reproductions.heart_comparison import _cell
from surg_envs.evaluation import evaluate
from surg_envs.physiology.synthetic_signals import synthesize_realistic_ecg, synthesize_surface_tracks
from surg_envs.results import machine_info, package_versions, write_record

ENV_ID = "SurgEnvs/BeatingHeart-v3"
POLICIES = ("duindam_sastry", "heart_linear_sum", "heart_feedback", "heart_perfect")


def synthetic_inputs(seed: int = 0, duration_s: float = 30.0) -> dict[str, dict]:
    """Input name -> env kwargs (recordings as mappings, the ECG as ``(samples, fs)``)."""
    rng = np.random.default_rng(seed)
    vivo = synthesize_surface_tracks(rng, duration_s=duration_s, fs=25.0, heart_rate_hz=0.8, resp_rate_hz=0.17)
    phantom = synthesize_surface_tracks(rng, duration_s=duration_s, fs=25.0, heart_rate_hz=1.5, respiration=False)
    ecg = synthesize_realistic_ecg(rng, duration_s=duration_s, fs=360.0, heart_rate_bpm=70.0, pvc_prob=0.15,
                                   wander_mv=0.5, noise_std_mv=0.03, emg_rms_mv=0.1)
    return {
        "in vivo tracks (25 Hz, 4 points)": {"heart_recording": {"t": vivo.t, "points": vivo.points},
                                             "horizon_s": float(vivo.t[-1])},
        "phantom tracks (1.5 Hz)": {"heart_recording": {"t": phantom.t, "points": phantom.points},
                                    "horizon_s": float(phantom.t[-1])},
        "arrhythmic ECG (360 Hz)": {"ecg": (ecg.samples, ecg.fs), "horizon_s": duration_s - 4.5},
    }


def run_cli(episodes: int = 3, seed: int = 0, robustness: bool = False, progress: bool = True,
            duration_s: float = 30.0) -> dict:
    rows = []
    for cond, kw in synthetic_inputs(seed, duration_s).items():
        for name in POLICIES:
            env_kwargs = {**kw, **registry.env_kwargs_for(name, ENV_ID)}

            def factory(env, name=name):
                return registry.policy_for(env, name)

            res = evaluate(ENV_ID, factory, episodes=episodes, seed=seed, env_kwargs=env_kwargs, policy_name=name,
                           progress=progress, keep_traces=0)
            rows.append({"input": cond, "policy": name, "aggregate": res["aggregate"]})
    return {"env_id": ENV_ID, "rows": rows, "episodes": episodes, "seed": seed, "versions": package_versions(),
            "machine": machine_info()}


def markdown_table(result) -> str:
    lines = ["| input | policy | collided | survived fraction | rms position (mm) | max position (mm) | "
             "rms orientation (deg) |", "|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        a = r["aggregate"]
        c = a.get("collided", {})
        lines.append(f"| {r['input']} | {r['policy']} | {round(c.get('mean', 0) * c.get('n', 0))}/{c.get('n', 0)} | "
                     f"{_cell(a, 'survived_fraction')} | {_cell(a, 'rms_position_error_mm')} | "
                     f"{_cell(a, 'max_position_error_mm')} | {_cell(a, 'rms_orientation_error_deg')} |")
    return "\n".join(lines)


def plot(result, path: str) -> None:
    """RMS position error and survived fraction of each policy per input, mean ± std over the episodes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from surg_envs.app.reproductions.policy_bars import bar_panel

    fig, axes = plt.subplots(1, 2, figsize=(14, 4.5))
    bar_panel(axes[0], result["rows"], "input", "rms_position_error_mm", "rms position error (mm)")
    bar_panel(axes[1], result["rows"], "input", "survived_fraction", "survived fraction")
    fig.suptitle(f"Heart policies on recorded-style inputs ({result['env_id']}, {result['episodes']} episode(s))")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write(result, out_dir: str) -> dict[str, str]:
    return write_record(out_dir, "heart_recordings", result, markdown_table(result), lambda path: plot(result, path))
