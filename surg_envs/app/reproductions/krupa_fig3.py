"""Reproduction of Krupa et al., Fig. 3: lateral trocar forces and depth estimates for three strategies.

Conditions (Sec. 1.3): square-wave omega_x*, omega_y* of +-1.5 deg/s; scenario 1: d = 0.1 m, d0 = 0.3 m;
scenario 2: d = 0.2 m, d0 = 0.02 m (``configs/trocar/krupa_fig3_scenario{1,2}.yaml``). The same wall and the
same controller gains are used for every strategy (README, "Trocar: physical parameters and gains"). The adaptive
strategy of the figure is Eq. 17 with the wall stiffness known, as the paper assumes: the simulator's exact ``g``
is handed to the controller, an oracle input, labelled so in the table; the rows with ``g`` off by +-30 % show what
a realistic prior gives. The table adds Eq. 19 (stiffness unknown).

``env_id`` chooses the env version: ``SurgEnvs/TrocarTeleop-v0`` (the configs' default; the incision fixed in the
world) or ``-v1`` (the port placed at random relative to the robot base, the shaft tilted at the start, a rigid
closure); the outputs of a non-default version carry its suffix (``krupa_fig3_v1.*``).

Robustness rows (``robustness=True``) rerun scenario 1 under harder conditions with the controllers unchanged
(d0 = 0.3 m; Eq. 17 still assumes g = 500 N/m): F/T noise and bias, axial trocar friction with an insertion
command, stiffness and depth drawn from their ranges.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from surg_envs.configs import load_config
from surg_envs.evaluation import evaluate
from baselines.registry import policy_for
from surg_envs.results import machine_info, package_versions
from surg_envs.results import write_record

SCENARIOS = ("trocar/krupa_fig3_scenario1", "trocar/krupa_fig3_scenario2")
ENV_IDS = ("SurgEnvs/TrocarTeleop-v0", "SurgEnvs/TrocarTeleop-v1")
FIGURE_STRATEGIES = ("constant", "least squares", "adaptive (oracle g)")
TABLE_METRICS = ("max_lateral_force_N", "rms_lateral_force_N", "final_depth_error_m", "depth_convergence_time_s",
                 "final_stiffness_error_rel", "success")


def strategies(stiffness_known: float, oracle: bool = True) -> dict[str, tuple[str, dict]]:
    """Strategy label -> (policy name, extra policy kwargs). ``oracle``: ``stiffness_known`` is the simulator's
    true ``g`` (else the controller's nominal assumption while the true ``g`` is drawn)."""
    exact = "adaptive (oracle g)" if oracle else f"adaptive (g = {stiffness_known:g} N/m assumed)"
    return {
        "constant": ("hybrid_constant", {}),
        "least squares": ("hybrid_ls", {}),
        exact: ("hybrid_adaptive", {"g": stiffness_known}),
        "adaptive, g +30 %": ("hybrid_adaptive", {"g": 1.3 * stiffness_known}),
        "adaptive, g -30 %": ("hybrid_adaptive", {"g": 0.7 * stiffness_known}),
        "adaptive, g unknown (Eq. 19)": ("hybrid_adaptive", {"g": None}),
        "adaptive, g unknown (Eq. 17 + Eq. 18 RLS)": ("hybrid_adaptive", {"g": None, "joint_law": "eq17_rls"}),
        "g unknown, Eq. 18 RLS + lateral probe": ("hybrid_adaptive", {"g": None, "joint_law": "rls",
                                                                       "probe_velocity": 5e-4}),
    }


def robustness_conditions() -> dict[str, dict]:
    """Condition label -> env kwargs overriding scenario 1."""
    return {
        "nominal": {},
        "F/T noise 0.2 N / 0.02 N m + random bias 0.2 N": {"ft_force_noise_std": 0.2, "ft_torque_noise_std": 0.02,
                                                           "ft_bias_random_std": 0.2},
        "trocar friction 1.5 N, insertion +-5 mm/s": {"trocar_friction": 1.5, "command_amplitude": (
            0.005, 1.5 * np.pi / 180, 1.5 * np.pi / 180, 0.0)},
        "g ~ U(300, 800) N/m, d ~ U(0.05, 0.25) m": {"stiffness": None, "stiffness_range": (300.0, 800.0),
                                                      "depth": None, "depth_range": (0.05, 0.25)},
    }


def _run(env_id, env_kwargs, policy, policy_kwargs, episodes, seed, progress):
    def factory(env):
        return policy_for(env, policy, **policy_kwargs)

    return evaluate(env_id, factory, episodes=episodes, seed=seed, env_kwargs=env_kwargs, policy_name=policy,
                    policy_params=policy_kwargs, progress=progress)


def _config(scn: str, env_id: str | None) -> dict:
    cfg = load_config(scn)
    if env_id is not None:
        cfg["env_id"] = env_id
    return cfg


def run(episodes: int = 3, seed: int = 0, robustness: bool = False, progress: bool = True,
        scenarios=SCENARIOS, which=None, env_id: str | None = None) -> dict:
    """Run the reproduction; returns rows (metrics aggregates) and the first episode's traces per cell."""
    rows, traces = [], {}
    for scn in scenarios:
        cfg = _config(scn, env_id)
        for label, (policy, extra) in strategies(cfg["env_kwargs"]["stiffness"]).items():
            if which is not None and label not in which:
                continue
            kw = {**cfg["policy_kwargs"], **extra}
            res = _run(cfg["env_id"], cfg["env_kwargs"], policy, kw, episodes, seed, progress)
            rows.append({"scenario": scn, "condition": "nominal", "strategy": label, "policy": policy,
                         "policy_kwargs": kw, "env_kwargs": cfg["env_kwargs"], "aggregate": res["aggregate"],
                         "per_episode": res["per_episode"]})
            traces[(scn, label)] = res["traces"][0]
    if robustness:
        cfg = _config(SCENARIOS[0], env_id)
        for cond, override in robustness_conditions().items():
            if cond == "nominal":
                continue
            env_kwargs = {**cfg["env_kwargs"], **override}
            env_kwargs = {k: v for k, v in env_kwargs.items() if v is not None}
            # the controllers keep the nominal assumptions: d0 = 0.3 m and, for Eq. 17, g = 500 N/m
            oracle = "stiffness" not in override
            for label, (policy, extra) in strategies(cfg["env_kwargs"]["stiffness"], oracle).items():
                if which is not None and label not in which:
                    continue
                kw = {**cfg["policy_kwargs"], **extra}
                res = _run(cfg["env_id"], env_kwargs, policy, kw, episodes, seed, progress)
                rows.append({"scenario": SCENARIOS[0], "condition": cond, "strategy": label, "policy": policy,
                             "policy_kwargs": kw, "env_kwargs": env_kwargs, "aggregate": res["aggregate"],
                             "per_episode": res["per_episode"]})
    return {"env_id": cfg["env_id"], "rows": rows, "traces": traces, "episodes": episodes, "seed": seed,
            "versions": package_versions(), "machine": machine_info()}


def cell(aggregate: Mapping, metric: str) -> str:
    a = aggregate.get(metric)
    if a is None or "mean" not in a:
        return "-"
    if metric == "success":
        return f"{a['mean']:.0%}"
    text = f"{a['mean']:.3g}"
    if a["n"] > 1:
        text += f" ± {a['std']:.2g}"
    if a.get("n_missing"):
        text += f" ({a['n_missing']} never)"
    return text


def markdown_table(result: Mapping) -> str:
    head = "| scenario | condition | strategy | " + " | ".join(TABLE_METRICS) + " |"
    lines = [head, "|" + "---|" * (3 + len(TABLE_METRICS))]
    for r in result["rows"]:
        scn = r["scenario"].rsplit("_", 1)[-1]
        cells = [cell(r["aggregate"], m) for m in TABLE_METRICS]
        lines.append(f"| {scn} | {r['condition']} | {r['strategy']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(result: Mapping, path: str) -> None:
    """The paper's 3 x 2 layout: one column per scenario, one row per strategy; f_x, f_y (N) and d_hat, d (m)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = sorted({scn for scn, _ in result["traces"]})
    fig, axes = plt.subplots(len(FIGURE_STRATEGIES), len(scenarios), figsize=(12, 9), sharex=True, squeeze=False)
    for c, scn in enumerate(scenarios):
        cfg = load_config(scn)["env_kwargs"]
        for r, label in enumerate(FIGURE_STRATEGIES):
            tr = result["traces"].get((scn, label))
            ax = axes[r, c]
            if tr is None:
                ax.set_visible(False)
                continue
            ax.plot(tr["t"], tr["f_xy"][:, 0], "C0", lw=1, label="$f_x$")
            ax.plot(tr["t"], tr["f_xy"][:, 1], "C1", lw=1, label="$f_y$")
            ax.set_ylim(-7, 7)
            ax.set_ylabel("force (N)")
            ax.grid(alpha=0.3)
            ax2 = ax.twinx()
            ax2.plot(tr["t"], tr["d_hat"], "k", lw=1.2, label=r"$\hat d$")
            ax2.plot(tr["t"], tr["depth"], "k:", lw=1, label="$d$")
            ax2.set_ylim(0, 0.35)
            ax2.set_ylabel("depth (m)")
            ax.set_title(f"{label}: d = {cfg['depth']} m, d0 = {load_config(scn)['policy_kwargs']['d0']} m",
                         fontsize=10)
            if r == 0 and c == 0:
                h1, l1 = ax.get_legend_handles_labels()
                h2, l2 = ax2.get_legend_handles_labels()
                ax.legend(h1 + h2, l1 + l2, loc="upper right", ncol=4, fontsize=8)
        axes[-1, c].set_xlabel("time (s)")
    fig.suptitle(f"Krupa et al. Fig. 3 conditions, simulated ({result.get('env_id', ENV_IDS[0])})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(result: Mapping, out_dir: str) -> dict[str, str]:
    record = {k: v for k, v in result.items() if k != "traces"}
    env_id = result.get("env_id", ENV_IDS[0])
    stem = "krupa_fig3" if env_id == ENV_IDS[0] else "krupa_fig3_" + env_id.rsplit("-", 1)[-1]
    return write_record(out_dir, stem, record, markdown_table(result), lambda path: plot(result, path))


def final_depth_errors(tr: Mapping) -> float:
    return float(abs(tr["d_hat"][-1] - tr["depth"][-1]))


def max_force(tr: Mapping) -> float:
    return float(np.hypot(tr["f_xy"][:, 0], tr["f_xy"][:, 1]).max())


def run_cli(episodes: int = 3, seed: int = 0, robustness: bool = False, progress: bool = True,
            env_id: str | None = None) -> dict:
    return run(episodes=episodes, seed=seed, robustness=robustness, progress=progress, env_id=env_id)
