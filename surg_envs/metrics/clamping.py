"""Metrics and plots for SurgEnvs/VesselClamping (issue 12 names are public: keep them)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from surg_envs.metrics.base import EpisodeRecorder

FEATURES = ("u_c", "v_c", "alpha", "phi")


class ClampingRecorder(EpisodeRecorder):
    """Feature errors, forces and the clamp over an episode.

    Metrics: ``feature_error_px`` (|(u_c, v_c) - (u*, v*)| at the end, px), ``alpha_error_px``, ``phi_error_deg``
    (at the end), ``time_to_converge_s`` (first time after which every feature stays within the env's tolerance until
    the end; None if not converged at the end), ``clamp_success`` (``info["success"]`` on the last step: clamped
    with contact on both jaws, no force limit exceeded), ``max_lateral_force_N``, ``max_tissue_force_N``, ``cost``
    (steps above a force limit, summed), ``clamp_time_s`` (first clamped step, None if never).
    """

    def __init__(self, env, policy):
        super().__init__(env, policy)
        self.t, self.s, self.target, self.f_lat, self.f_tis, self.conv, self.clamped = [], [], [], [], [], [], []
        self.d_hat, self.depth, self.stage = [], [], []

    def _record(self, info: Mapping, estimates: Mapping[str, float]) -> None:
        self.s.append(info["features_true"])
        self.target.append(info["target"])
        self.f_lat.append(info["lateral_force_N"])
        self.f_tis.append(info["tissue_force_N"])
        self.conv.append(bool(info["features_converged"]))
        self.clamped.append(bool(info["clamped"]))
        self.d_hat.append(estimates.get("d_hat", np.nan))
        self.depth.append(info["true_depth_m"])
        self.stage.append(estimates.get("stage", np.nan))

    def metrics(self) -> dict:
        m = super().metrics()
        last = self.last
        conv = np.asarray(self.conv, dtype=bool)
        t = np.asarray(self.t)
        ttc = None
        if conv.size and conv[-1]:
            bad = np.flatnonzero(~conv)
            ttc = float(t[0]) if bad.size == 0 else float(t[bad[-1] + 1])
        clamped = np.flatnonzero(np.asarray(self.clamped, dtype=bool))
        m.update(
            feature_error_px=float(last.get("feature_error_px", np.nan)) if last else None,
            alpha_error_px=float(last.get("alpha_error_px", np.nan)) if last else None,
            phi_error_deg=float(last.get("phi_error_deg", np.nan)) if last else None,
            time_to_converge_s=ttc,
            clamp_success=bool(last.get("success", False)) if last else False,
            clamp_time_s=float(t[clamped[0]]) if clamped.size else None,
            max_lateral_force_N=float(max(self.f_lat)) if self.f_lat else 0.0,
            max_tissue_force_N=float(max(self.f_tis)) if self.f_tis else 0.0,
            cost=self.cost,
        )
        return m

    def traces(self) -> dict[str, np.ndarray]:
        return {"t": np.asarray(self.t), "s": np.asarray(self.s).reshape(-1, 4),
                "target": np.asarray(self.target).reshape(-1, 4), "lateral_force": np.asarray(self.f_lat),
                "tissue_force": np.asarray(self.f_tis), "clamped": np.asarray(self.clamped),
                "d_hat": np.asarray(self.d_hat, dtype=float), "depth": np.asarray(self.depth),
                "stage": np.asarray(self.stage, dtype=float)}

    @staticmethod
    def plot(traces: Mapping[str, np.ndarray], path: str, title: str) -> None:
        """The four features against their targets (Krupa et al., Fig. 7 layout), then the forces."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        t = traces["t"]
        fig, axes = plt.subplots(5, 1, figsize=(9, 11), sharex=True)
        units = ("px", "px", "px", "deg")
        for i, name in enumerate(FEATURES):
            scale = 180.0 / np.pi if i == 3 else 1.0
            axes[i].plot(t, traces["s"][:, i] * scale, "C0", label=name)
            axes[i].plot(t, traces["target"][:, i] * scale, "k--", lw=1, label=f"{name}*")
            axes[i].set_ylabel(f"{name} ({units[i]})")
            axes[i].legend(loc="upper right")
            axes[i].grid(alpha=0.3)
        ax = axes[4]
        ax.plot(t, traces["lateral_force"], label="lateral trocar force")
        ax.plot(t, traces["tissue_force"], label="tissue contact force")
        ax.set_ylabel("force (N)")
        ax.set_xlabel("time (s)")
        ax.legend(loc="upper right")
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
