"""Reproduction of Krupa et al., Fig. 7: the four image features through identification and the three servo phases.

Conditions (Sec. 2.3-2.4): the staged controller (``visual_servo_staged``: ``J_i44`` identified by a 3 s open-loop
omega_z probe, phi servoed under saturation, then the ``(u, v)`` block identified and u_c, v_c servoed holding phi,
then ``J_i31`` and alpha), inside the Eq. 5 trocar force loop with the least-squares depth estimate, on
``SurgEnvs/VesselClamping-v0`` with its default 640x480 endoscope, then the clamp closes; ``env_id`` picks the version (``--env``; default the newest, ``SurgEnvs/VesselClamping-v1``,
on which a clamp must hold the vessel between its jaws; on v0 a clamp closed over the vessel counts). The paper's timeline
(phi linear under saturation to ~15 s, u_c, v_c exponential from ~20 s to ~40 s, then alpha) is run in full
(``horizon_s`` = 150 s: on the v1 arm the shaft starts tilted by up to 15 deg, so phi and (u, v) have further to
go than in the paper). Initial configurations differ per episode (seed): endoscope pose, port placement and shaft
tilt, insertion depth, wall stiffness, clamping point on the vessel. The comparator ``visual_servo_direct`` (all Eq. 8 entries identified up
front, all features at once) runs on the same seeds, and once more after the staged plan's phase 1 (``phi_first``:
the LED, hence alpha, is hidden behind the tool until phi turns it towards the endoscope).

Robustness rows (``robustness=True``) rerun the staged controller, unchanged, under: pixel noise 1 px (default 0.2),
5 % spot dropouts per frame, a +5 deg field-of-view calibration error (the controller uses no calibration: the row
shows it), and the depth unknown (no estimator: constant ``d_hat = 0.3`` m in Eq. 5).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from baselines.registry import policy_for
from surg_envs.app.reproductions.krupa_fig3 import cell
from surg_envs.evaluation import evaluate
from surg_envs.metrics.clamping import FEATURES
from surg_envs.results import machine_info, package_versions, write_record

ENV_IDS = ("SurgEnvs/VesselClamping-v1", "SurgEnvs/VesselClamping-v0")
ENV_ID = ENV_IDS[0]  # the newest clamping id (v1: the vessel lies on the organ, the clamp must hold it)
HORIZON_S = 150.0
TABLE_METRICS = ("time_to_converge_s", "clamp_time_s", "feature_error_px", "alpha_error_px", "phi_error_deg",
                 "max_lateral_force_N", "max_tissue_force_N", "clamp_success")
STAGES = ("identify_phi", "phi", "identify_uv", "uv", "identify_alpha", "alpha", "done")


PHI_FIRST = "nominal, phi servoed first"


def robustness_conditions() -> dict[str, tuple[dict, dict]]:
    """Condition label -> (env kwargs, policy kwargs) on top of the nominal ones."""
    return {
        "pixel noise 1 px": ({"pixel_noise_std": 1.0}, {}),
        "spot dropouts 5 %": ({"spot_dropout_prob": 0.05}, {}),
        "fovy calibration error +5 deg": ({"camera_fovy_error_deg": 5.0}, {}),
        "depth unknown (d_hat = 0.3 m, no estimator)": ({}, {"depth_estimator": "constant", "d0": 0.3}),
    }


def _evaluate(env_id, policy, env_kwargs, policy_kwargs, episodes, seed, progress):
    return evaluate(env_id, lambda env: policy_for(env, policy, **policy_kwargs), episodes=episodes, seed=seed,
                    env_kwargs=env_kwargs, policy_name=policy, policy_params=policy_kwargs, progress=progress)


def stage_times(trace: Mapping) -> dict[str, float]:
    """Time at which the staged controller entered each stage (from its logged stage index)."""
    out = {}
    stage, t = trace["stage"], trace["t"]
    for i, name in enumerate(STAGES):
        idx = np.flatnonzero(stage >= i)
        if idx.size:
            out[name] = float(t[idx[0]])
    return out


def run(episodes: int = 3, seed: int = 0, robustness: bool = False, progress: bool = True,
        horizon_s: float = HORIZON_S, policy_kwargs: Mapping | None = None, env_id: str = ENV_ID) -> dict:
    """Rows (aggregates over ``episodes`` initial configurations) and the first episode's traces per row."""
    if env_id not in ENV_IDS:
        raise ValueError(f"env_id must be one of {ENV_IDS}, got {env_id!r}")
    policy_kwargs = dict(policy_kwargs or {})
    env_kwargs = {"horizon_s": float(horizon_s)}
    rows, traces = [], {}
    cells = [("nominal", "visual_servo_staged", {}, {}), ("nominal", "visual_servo_direct", {}, {}),
             (PHI_FIRST, "visual_servo_direct", {}, {"phi_first": True})]
    if robustness:
        cells += [(c, "visual_servo_staged", e, p) for c, (e, p) in robustness_conditions().items()]
    for cond, policy, extra_env, extra_pol in cells:
        ekw, pkw = {**env_kwargs, **extra_env}, {**policy_kwargs, **extra_pol}
        res = _evaluate(env_id, policy, ekw, pkw, episodes, seed, progress)
        rows.append({"condition": cond, "policy": policy, "env_kwargs": ekw, "policy_kwargs": pkw,
                     "aggregate": res["aggregate"], "per_episode": res["per_episode"],
                     "stage_times_s": stage_times(res["traces"][0]) if policy == "visual_servo_staged" else {}})
        traces[(cond, policy)] = res["traces"][0]
    return {"env_id": env_id, "rows": rows, "traces": traces, "episodes": episodes, "seed": seed, "horizon_s": horizon_s,
            "versions": package_versions(), "machine": machine_info()}


def _cell(aggregate: Mapping, metric: str) -> str:
    a = aggregate.get(metric)
    if a is not None and "mean" not in a:  # None in every episode: the event never happened
        return "never"
    if metric == "clamp_success" and a is not None:
        return f"{a['mean']:.0%}"
    return cell(aggregate, metric)


def _value(v) -> str:
    if v is None:
        return "never"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return f"{v:.3g}" if isinstance(v, (int, float)) else str(v)


def markdown_table(result: Mapping) -> str:
    lines = [f"{result.get('env_id', ENV_ID)}, {result['episodes']} initial configurations (seeds {result['seed']}.."
             f"{result['seed'] + result['episodes'] - 1}), horizon {result['horizon_s']:g} s; mean ± std:", "",
             "| condition | policy | " + " | ".join(TABLE_METRICS) + " |", "|" + "---|" * (2 + len(TABLE_METRICS))]
    for r in result["rows"]:
        lines.append(f"| {r['condition']} | {r['policy']} | "
                     + " | ".join(_cell(r["aggregate"], m) for m in TABLE_METRICS) + " |")
    lines += ["", "Per initial configuration (nominal; seed = episode's reset seed):", "",
              "| condition | policy | seed | " + " | ".join(TABLE_METRICS) + " | termination |",
              "|" + "---|" * (4 + len(TABLE_METRICS))]
    for r in result["rows"]:
        if not r["condition"].startswith("nominal"):
            continue
        for ep in r["per_episode"]:
            m = ep["metrics"]
            lines.append(f"| {r['condition']} | {r['policy']} | {ep['seed']} | " + " | ".join(_value(m.get(k)) for k in TABLE_METRICS)
                         + f" | {m.get('termination_reason', '-')} |")
    staged = [r for r in result["rows"] if r["stage_times_s"] and r["condition"] == "nominal"]
    if staged:
        st = staged[0]["stage_times_s"]
        lines += ["", "Stage entry times of the first nominal staged episode (s): "
                  + ", ".join(f"{k} {v:.1f}" for k, v in st.items())]
    return "\n".join(lines)


def plot(result: Mapping, path: str) -> None:
    """Fig. 7's layout: u_c, v_c, alpha (px) and phi (deg) against time with s*, stage boundaries shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = result["traces"][("nominal", "visual_servo_staged")]
    st = next(r["stage_times_s"] for r in result["rows"]
              if r["condition"] == "nominal" and r["policy"] == "visual_servo_staged")
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    t = tr["t"]
    for i, name in enumerate(FEATURES):
        s, target = tr["s"][:, i], tr["target"][:, i]
        if i == 3:  # phi unwrapped, its target moved by the same turns at the end (no jumps at +-180 deg)
            s = np.unwrap(s)
            target = target + 2.0 * np.pi * np.round((s[-1] - target[-1]) / (2.0 * np.pi))
            s, target = np.degrees(s), np.degrees(target)
        ax = axes[i]
        ax.plot(t, s, "C0", label=name)
        ax.plot(t, target, "k--", lw=1, label=f"{name}*")
        ax.set_ylabel(f"{name} ({'deg' if i == 3 else 'px'})")
        for k, stage in enumerate(STAGES):
            if stage.startswith("identify") and stage in st:
                end = st.get(STAGES[k + 1], t[-1])
                ax.axvspan(st[stage], end, color="0.85", lw=0)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right")
    axes[-1].set_xlabel("time (s)  (grey: on-line Jacobian identification)")
    fig.suptitle(f"Krupa et al. Fig. 7 conditions, simulated ({result.get('env_id', ENV_ID)}, visual_servo_staged)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(result: Mapping, out_dir: str) -> dict[str, str]:
    record = {k: v for k, v in result.items() if k != "traces"}
    return write_record(out_dir, "krupa_fig7", record, markdown_table(result), lambda path: plot(result, path))


def run_cli(episodes: int = 3, seed: int = 0, robustness: bool = False, progress: bool = True,
            env_id: str = ENV_ID) -> dict:
    return run(episodes=episodes, seed=seed, robustness=robustness, progress=progress, env_id=env_id)
