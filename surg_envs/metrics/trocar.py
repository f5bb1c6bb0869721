"""Metrics and plots for the trocar envs (issue names are public: keep them)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from surg_envs.metrics.base import EpisodeRecorder

COMMAND_NAMES = ("d_dot", "omega_x", "omega_y", "omega_z")
DEPTH_TOLERANCE = 0.10  # |d_hat - d| within 10 % of d counts as converged


def convergence_time(t: np.ndarray, estimate: np.ndarray, truth: np.ndarray, rel_tol: float) -> float | None:
    """First time after which ``|estimate - truth| <= rel_tol * |truth|`` holds until the end; None if the last
    sample is outside the band."""
    outside = np.abs(estimate - truth) > rel_tol * np.abs(truth)
    if outside.size == 0 or outside[-1]:
        return None
    idx = np.flatnonzero(outside)
    return float(t[0]) if idx.size == 0 else float(t[idx[-1] + 1])


class TrocarRecorder(EpisodeRecorder):
    """Records lateral forces, command vs achieved, the true depth and the policy's ``d_hat`` if it has one.

    Metrics: ``max_lateral_force_N``, ``rms_lateral_force_N``, ``command_tracking_rms`` (per component of W:
    ``d_dot`` in m/s, ``omega_*`` in rad/s), ``success`` (the force never went above the env's ``force_limit``),
    and for policies exposing ``d_hat``: ``final_depth_error_m`` (|d_hat - d| at the end) and
    ``depth_convergence_time_s`` (first time |d_hat - d| stays within 10 % of d; None if it is not within at the
    end); for policies exposing ``g_hat``: ``final_stiffness_error_rel`` (|g_hat - g| / g at the end).
    """

    def __init__(self, env, policy):
        super().__init__(env, policy)
        self.force_limit = float(env.unwrapped.policy_params()["force_limit"])
        self.t, self.f, self.depth, self.d_hat, self.cmd, self.achieved = [], [], [], [], [], []
        self.g_hat, self.g = np.nan, np.nan
        self.success = True

    def _record(self, info: Mapping, estimates: Mapping[str, float]) -> None:
        self.f.append(info["lateral_force_vec_N"])
        self.depth.append(info["true_depth_m"])
        self.d_hat.append(estimates.get("d_hat", np.nan))
        self.g_hat, self.g = estimates.get("g_hat", np.nan), info["wall_stiffness_N_m"]
        self.cmd.append(info["executed_command"])
        self.achieved.append(info["achieved_command"])
        self.success = self.success and bool(info["success"])

    def metrics(self) -> dict:
        m = super().metrics()
        f = np.asarray(self.f).reshape(-1, 2)
        mag = np.hypot(f[:, 0], f[:, 1])
        err = np.asarray(self.achieved).reshape(-1, 4) - np.asarray(self.cmd).reshape(-1, 4)
        m.update(
            max_lateral_force_N=self.unless_unstable(float(mag.max()) if mag.size else 0.0),
            rms_lateral_force_N=self.unless_unstable(float(np.sqrt(np.mean(mag**2))) if mag.size else 0.0),
            command_tracking_rms={n: self.unless_unstable(float(np.sqrt(np.mean(err[:, i] ** 2))) if err.size
                                                          else 0.0) for i, n in enumerate(COMMAND_NAMES)},
            success=bool(self.success and mag.size and mag.max() <= self.force_limit and not self.unstable),
        )
        d_hat = np.asarray(self.d_hat, dtype=float)
        if d_hat.size and np.all(np.isfinite(d_hat)):
            depth = np.asarray(self.depth)
            m["final_depth_error_m"] = float(abs(d_hat[-1] - depth[-1]))
            m["depth_convergence_time_s"] = convergence_time(np.asarray(self.t), d_hat, depth, DEPTH_TOLERANCE)
        if np.isfinite(self.g_hat):
            m["final_stiffness_error_rel"] = float(abs(self.g_hat - self.g) / self.g)
        return m

    def traces(self) -> dict[str, np.ndarray]:
        return {
            "t": np.asarray(self.t),
            "f_xy": np.asarray(self.f).reshape(-1, 2),
            "depth": np.asarray(self.depth),
            "d_hat": np.asarray(self.d_hat, dtype=float),
            "command": np.asarray(self.cmd).reshape(-1, 4),
            "achieved": np.asarray(self.achieved).reshape(-1, 4),
            "force_limit": np.array(self.force_limit),
        }

    @staticmethod
    def plot(traces: Mapping[str, np.ndarray], path: str, title: str) -> None:
        """Lateral forces; d_hat against d; command against achieved (omega_x, omega_y, d_dot)."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        t = traces["t"]
        fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
        ax = axes[0]
        ax.plot(t, traces["f_xy"][:, 0], label="$f_x$")
        ax.plot(t, traces["f_xy"][:, 1], label="$f_y$")
        lim = float(traces["force_limit"])
        ax.axhline(lim, color="0.6", ls=":", lw=1, label="force limit")
        ax.axhline(-lim, color="0.6", ls=":", lw=1)
        ax.set_ylabel("lateral force (N)")
        ax.legend(loc="upper right", ncol=3)
        ax = axes[1]
        ax.plot(t, traces["depth"], "k--", label="true $d$")
        if np.all(np.isfinite(traces["d_hat"])):
            ax.plot(t, traces["d_hat"], "C3", label=r"$\hat d$")
        ax.set_ylabel("depth (m)")
        ax.legend(loc="upper right")
        ax = axes[2]
        deg = 180.0 / np.pi
        for i, name in ((1, r"\omega_x"), (2, r"\omega_y")):
            ax.plot(t, traces["command"][:, i] * deg, f"C{i - 1}--", lw=1, label=f"${name}^*$")
            ax.plot(t, traces["achieved"][:, i] * deg, f"C{i - 1}", lw=1, label=f"${name}$")
        ax.set_ylabel("rate (deg/s)")
        ax.set_xlabel("time (s)")
        ax.legend(loc="upper right", ncol=4)
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
