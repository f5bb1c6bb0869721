"""``surg-envs reproduce cleaning-suction``: the cleaning-suction process of Krupa et al. (Introduction, Fig. 1),
simulated on the newest SurgEnvs/CleaningSuction id (v1: the liquid flows like a saline film; ``env_id`` picks
another).

The paper motivates the task and gives no numbers, so this is a characterisation, not a comparison with published
values: the reference ``sweep_and_suction`` controller (raster sweep tracked by the identified-Jacobian visual servo
with the Eq. 5 trocar force loop, then suction of the pools by volume) and the ``sweep_no_force`` comparator, over
several surgeon outlines (:data:`OUTLINES`, image pixels at 640 x 480) and organ poses (:data:`POSES`). Table: coverage,
residual liquid, spill, time to finish, peak lateral (trocar) and tissue forces, cost. Figure: endoscope frames of
the first condition with the coverage map of the observation over time.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping

import gymnasium as gym
import numpy as np

from baselines import registry
from surg_envs.metrics.suction import SuctionRecorder
from surg_envs.models.suction import OrganPose
from surg_envs.results import machine_info, package_versions, write_record

ENV_IDS = ("SurgEnvs/CleaningSuction-v0", "SurgEnvs/CleaningSuction-v1")  # ``surg-envs reproduce ... --env``
ENV_ID = ENV_IDS[-1]
POLICIES = ("sweep_and_suction", "sweep_no_force")
OUTLINES = {
    "square": [(260, 200), (380, 200), (380, 300), (260, 300)],
    "L-shape": [(240, 190), (400, 190), (400, 250), (310, 250), (310, 320), (240, 320)],
    "pentagon": [(320, 180), (395, 230), (370, 315), (270, 315), (245, 230)],
}
POSES = {
    "level": OrganPose(),
    "tilted 5 deg, dome left": OrganPose(math.radians(5.0), math.radians(-3.0), (-0.015, 0.01), (0.02, -0.02)),
    "tilted 6 deg, dome right": OrganPose(math.radians(-6.0), math.radians(4.0), (0.015, -0.01), (-0.025, 0.02)),
}
METRICS = ("coverage", "residual_liquid", "spill_outside_region", "time_to_finish_s", "max_lateral_force_N",
           "max_tissue_force_N", "cost")
FRAME_TIMES = (0.0, 20.0, 40.0, 60.0, 80.0, 100.0)  # s: sweep, end of the sweep, suction


def _episode(policy: str, outline, pose, seed: int, horizon_s: float | None, frames: bool,
             env_id: str = ENV_ID) -> tuple[dict, list]:
    kw = {"region": outline, "organ_pose": pose, **registry.env_kwargs_for(policy, env_id)}
    if horizon_s is not None:
        kw["horizon_s"] = horizon_s
    if frames:
        kw.update(render_mode="rgb_array", width=640, height=480)
    env = gym.make(env_id, **kw)
    pol = registry.policy_for(env, policy)
    rec = SuctionRecorder(env, pol)
    obs, info = env.reset(seed=seed)
    pol.reset(seed=seed)
    rec.on_reset(obs, info)
    u = env.unwrapped
    shots, pending = [], [t for t in FRAME_TIMES if frames]
    while True:
        if pending and u.data.time >= pending[0] - 1e-9:
            cov = obs[slice(*u.layout.ranges()["coverage_map"])].reshape(u.map_shape)
            shots.append({"t": float(u.data.time), "image": env.render(), "coverage_map": cov.copy(),
                          "coverage": float(info["coverage"])})
            pending.pop(0)
        obs, reward, term, trunc, info = env.step(pol.act(obs))
        rec.on_step(obs, reward, info, pol.estimates)
        if term or trunc:
            break
    env.close()
    return rec.metrics(), shots


def _aggregate(values: list) -> dict:
    vals = [v for v in values if v is not None]
    out = {"n": len(values), "n_missing": len(values) - len(vals)}
    if vals:
        out.update(mean=float(np.mean(vals)), std=float(np.std(vals)))
    return out


def run(episodes: int = 1, seed: int = 0, horizon_s: float | None = None, outlines: Mapping | None = None,
        poses: Mapping | None = None, progress: bool = True, env_id: str = ENV_ID) -> dict:
    outlines, poses = outlines or OUTLINES, poses or POSES
    rows, frames = [], []
    for o_name, outline in outlines.items():
        for p_name, pose in poses.items():
            for policy in POLICIES:
                per = []
                for ep in range(episodes):
                    want = not frames and policy == POLICIES[0] and ep == 0
                    m, shots = _episode(policy, outline, pose, seed + ep, horizon_s, want, env_id)
                    frames = frames or shots
                    per.append(m)
                    if progress:
                        print(f"[cleaning-suction] {o_name} / {p_name} / {policy} episode {ep + 1}/{episodes}: "
                              f"coverage {m['coverage']:.2f}, residual {m['residual_liquid']:.3f}, finished at "
                              f"{m['time_to_finish_s'] if m['time_to_finish_s'] is not None else 'never'} s",
                              file=sys.stderr, flush=True)
                rows.append({"outline": o_name, "pose": p_name, "policy": policy, "episodes": per,
                             "aggregate": {k: _aggregate([m[k] for m in per]) for k in METRICS}})
    return {"env_id": env_id, "rows": rows, "frames": frames, "episodes": episodes, "seed": seed, "horizon_s": horizon_s,
            "outlines": {k: list(map(list, v)) for k, v in outlines.items()},
            "poses": {k: vars(v) for k, v in poses.items()}, "versions": package_versions(),
            "machine": machine_info()}


def _cell(a: Mapping) -> str:
    if "mean" not in a:
        return "never" if a.get("n_missing") else "-"
    text = f"{a['mean']:.3g}" + (f" ± {a['std']:.2g}" if a["n"] > 1 else "")
    return text + (f" ({a['n_missing']} never)" if a.get("n_missing") else "")


def markdown_table(result: Mapping) -> str:
    lines = ["| outline | organ pose | policy | " + " | ".join(METRICS) + " |", "|" + "---|" * (3 + len(METRICS))]
    for r in result["rows"]:
        lines.append(f"| {r['outline']} | {r['pose']} | {r['policy']} | "
                     + " | ".join(_cell(r["aggregate"][m]) for m in METRICS) + " |")
    return "\n".join(lines)


def plot(result: Mapping, path: str) -> None:
    """Endoscope frames (top) and the observation's image-space coverage map (bottom; grey: no region there)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shots = result["frames"]
    n = max(len(shots), 1)
    fig, axes = plt.subplots(2, n, figsize=(3.2 * n, 5.2), squeeze=False)
    for k, s in enumerate(shots):
        axes[0, k].imshow(s["image"])
        axes[0, k].set_title(f"t = {s['t']:.0f} s, coverage {s['coverage']:.2f}", fontsize=9)
        cov = np.ma.masked_less(s["coverage_map"], 0.0)
        cmap = plt.get_cmap("RdYlGn").copy()
        cmap.set_bad("0.8")
        axes[1, k].imshow(cov, cmap=cmap, vmin=0, vmax=1)
        for ax in axes[:, k]:
            ax.set_xticks([])
            ax.set_yticks([])
    axes[1, 0].set_ylabel("coverage map")
    fig.suptitle(f"{result.get('env_id', ENV_ID).split('/')[-1]}, sweep_and_suction (first condition)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write(result: Mapping, out_dir: str) -> dict[str, str]:
    record = {k: v for k, v in result.items() if k != "frames"}
    record["frame_times_s"] = [s["t"] for s in result["frames"]]
    return write_record(out_dir, "cleaning_suction", record, markdown_table(result), lambda p: plot(result, p))


def run_cli(episodes: int = 3, seed: int = 0, robustness: bool = False, progress: bool = True,
            env_id: str | None = None) -> dict:
    """All outlines x organ poses x both policies, ``episodes`` seeds each (``robustness`` adds nothing here), on
    ``env_id`` (default the newest, :data:`ENV_ID`)."""
    return run(episodes=episodes, seed=seed, progress=progress, env_id=env_id or ENV_ID)
