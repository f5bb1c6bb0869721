"""Reproduction of Duindam & Sastry, Fig. 4: the synchronizing controller (Eq. 16) on the ideal robot (Eq. 20)
with all gains set to one, a heart moving like Fig. 3, E turned 90 deg about the viewing axis at t = 7 s and a
smaller Delta at t = 14 s. Output: V and J over time and snapshots seen from the tool along its axis.

Run in SurgEnvs/BeatingHeart-v0 (``reference_schedule="fig4"``) with the true heart motion (``heart_perfect``,
the paper's simulation knows H_h^0). The ideal robot is MuJoCo's free rigid body driven by the commanded
acceleration, held over each control period (1 ms here, to stay close to the continuous-time proof).
"""

from __future__ import annotations

import numpy as np

from baselines.registry import policy_for
from surg_envs.results import machine_info, package_versions
from surg_envs.results import write_record

ENV_KWARGS = dict(reference_schedule="fig4", horizon_s=21.0, privileged=True, control_freq=1000.0, physics_dt=0.001,
                  delta=0.02, delta_after_fig4=0.01, initial_offset_m=0.01, initial_offset_deg=30.0,
                  pose_noise_pos_m=0.0, pose_noise_rot_deg=0.0, max_linear_acceleration=50.0,
                  max_angular_acceleration=500.0, runaway_distance=0.2, rate_drift_std=0.0, beat_jitter_std=0.0,
                  beat_amplitude_std=0.0)
POLICY_KWARGS = dict(K1=1.0, K2=1.0, k_p=1.0, k_rot=1.0)
SNAPSHOT_TIMES = (0.0, 3.0, 6.9, 7.3, 9.0, 13.9, 14.3, 16.0, 20.9)


def run(seed: int = 0, snapshots: bool = True, horizon_s: float | None = None, control_freq: float | None = None,
        size: int = 160, progress: bool = False) -> dict:
    import gymnasium as gym

    from surg_envs.app.reproductions import Progress

    kwargs = dict(ENV_KWARGS)
    if horizon_s is not None:
        kwargs["horizon_s"] = horizon_s
    if control_freq is not None:
        kwargs["control_freq"] = control_freq
    render = dict(render_mode="rgb_array", camera="tool_view", width=size, height=size) if snapshots else {}
    env = gym.make("SurgEnvs/BeatingHeart-v0", **kwargs, **render)
    pol = policy_for(env, "heart_perfect", **POLICY_KWARGS)
    obs, info = env.reset(seed=seed)
    pol.reset(seed=seed)
    t, v, j, pos, rot, changes, shots = [], [], [], [], [], [], {}
    pending = list(SNAPSHOT_TIMES)
    bar = Progress("duindam-fig4", f"heart_perfect on BeatingHeart-v0 at {kwargs['control_freq']:g} Hz",
                   kwargs["horizon_s"], " s simulated", enabled=progress)
    while True:
        if snapshots and pending and info["time_s"] >= pending[0] - 1e-9:
            shots[pending.pop(0)] = env.render()
        action = pol.act(obs)
        t.append(info["time_s"])
        v.append(pol.estimates["V"])
        j.append(pol.estimates["J"])
        pos.append(info["position_error_mm"])
        rot.append(info["orientation_error_deg"])
        obs, _, term, trunc, info = env.step(action)
        if info.get("reference_changed"):
            changes.append(info["time_s"])
        bar.update(info["time_s"])
        if term or trunc:
            break
    bar.update(bar.total)
    env.close()
    return {"t": np.array(t), "V": np.array(v), "J": np.array(j), "position_error_mm": np.array(pos),
            "orientation_error_deg": np.array(rot), "changes": changes, "snapshots": shots,
            "termination_reason": info["termination_reason"], "env_kwargs": kwargs, "policy_kwargs": POLICY_KWARGS,
            "versions": package_versions(), "machine": machine_info(), "seed": seed}


def intervals(result) -> list[np.ndarray]:
    """Sample indices of each interval between reference changes (split at the recorded change times)."""
    t = result["t"]
    edges = [-np.inf] + list(result["changes"]) + [np.inf]
    return [np.flatnonzero((t >= a - 1e-9) & (t < b - 1e-9)) for a, b in zip(edges[:-1], edges[1:])]


def max_relative_increase(result) -> float:
    """Largest one-step increase of V between reference changes, relative to V at the start of that interval
    (<= 0 means V never increased)."""
    v = result["V"]
    worst = -np.inf
    for sel in intervals(result):
        if sel.size > 1:
            worst = max(worst, float(np.diff(v[sel]).max() / v[sel][0]))
    return worst


def summary(result) -> dict:
    out = {"max_relative_V_increase_between_changes": max_relative_increase(result),
           "changes_s": result["changes"], "termination_reason": result["termination_reason"]}
    for sel, name in zip(intervals(result), ("before_7s", "7_to_14s", "after_14s")):
        if sel.size:
            out[f"V_start_{name}"] = float(result["V"][sel][0])
            out[f"V_end_{name}"] = float(result["V"][sel][-1])
            out[f"position_error_end_{name}_mm"] = float(result["position_error_mm"][sel][-1])
            out[f"orientation_error_end_{name}_deg"] = float(result["orientation_error_deg"][sel][-1])
    return out


def markdown_table(result) -> str:
    s = summary(result)
    lines = ["| interval | V at start | V at end | position error at end (mm) | orientation error at end (deg) |",
             "|---|---|---|---|---|"]
    for name, label in (("before_7s", "0-7 s"), ("7_to_14s", "7-14 s"), ("after_14s", "14-21 s")):
        if f"V_start_{name}" in s:
            lines.append(f"| {label} | {s[f'V_start_{name}']:.4g} | {s[f'V_end_{name}']:.4g} | "
                         f"{s[f'position_error_end_{name}_mm']:.3f} | {s[f'orientation_error_end_{name}_deg']:.3f} |")
    lines.append(f"\nLargest one-step increase of V between reference changes, relative to V at the start of "
                 f"its interval: "
                 f"{s['max_relative_V_increase_between_changes']:.2e} (numerical: the commanded acceleration is held "
                 f"over each 1 ms step and the heart's acceleration comes from central differences).")
    return "\n".join(lines)


def plot(result, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shots = result["snapshots"]
    fig = plt.figure(figsize=(13, 7))
    ax = fig.add_subplot(2, 1, 1)
    ax.semilogy(result["t"], result["V"], label="V (Lyapunov)")
    ax.semilogy(result["t"], result["J"], label="J (Eq. 12)")
    for c in result["changes"]:
        ax.axvline(c, color="0.5", ls=":")
    ax.set_xlabel("time (s)")
    ax.legend()
    ax.set_title("(a) Lyapunov and error functions; E turned 90 deg at 7 s, Delta reduced at 14 s")
    for i, (ts, img) in enumerate(sorted(shots.items())):
        a = fig.add_subplot(2, max(1, len(shots)), len(shots) + i + 1)
        a.imshow(img)
        a.plot(img.shape[1] / 2, img.shape[0] / 2, "w+", ms=10)
        a.set_title(f"t = {ts:g} s", fontsize=9)
        a.axis("off")
    fig.suptitle("Duindam & Sastry Fig. 4 conditions, simulated (SurgEnvs/BeatingHeart-v0, unit gains)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write(result, out_dir: str) -> dict[str, str]:
    record = {**summary(result), **{k: result[k] for k in ("env_kwargs", "policy_kwargs", "versions", "machine",
                                                            "seed")}}
    return write_record(out_dir, "duindam_fig4", record, markdown_table(result), lambda path: plot(result, path))


def run_cli(episodes: int = 1, seed: int = 0, robustness: bool = False, progress: bool = True) -> dict:
    return run(seed=seed, progress=progress)
