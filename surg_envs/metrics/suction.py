"""Metrics of CleaningSuction-v0 (issue 13; the names are public: keep them)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from surg_envs.metrics.base import EpisodeRecorder


class SuctionRecorder(EpisodeRecorder):
    """Per episode: ``coverage`` (fraction of the region's cells clean at the end), ``residual_liquid`` (liquid still in
    the patient at the end, i.e. jetted and not sucked back, / liquid jetted), ``spill_outside_region`` (at the end: liquid outside the region on the
    surface, drained off the organ or jetted past it, / liquid jetted), ``time_to_finish_s`` (simulated time at which
    the env reported the task finished; None if it never did), ``max_lateral_force_N`` (trocar),
    ``max_tissue_force_N`` (cannula-organ contact), ``cost`` (number of steps with a safety cost), ``success``.

    Traces: time, coverage, residual liquid, lateral and tissue force, pump command.
    """

    def __init__(self, env, policy):
        super().__init__(env, policy)
        self.t, self.cov, self.res, self.lat, self.tis, self.pump = [], [], [], [], [], []
        self.finish = None

    def _record(self, info: Mapping, estimates: Mapping[str, float]) -> None:
        self.cov.append(info["coverage"])
        self.res.append(info["residual_liquid"])
        self.lat.append(info["lateral_force_N"])
        self.tis.append(info["tissue_force_N"])
        self.pump.append(info["pump"])
        if info.get("termination_reason") == "finished" and self.finish is None:
            self.finish = float(info["time_s"])

    def metrics(self) -> dict:
        m = super().metrics()
        last = self.last
        m.update(
            coverage=float(last.get("coverage", 0.0)),
            residual_liquid=float(last.get("residual_liquid", 0.0)),
            spill_outside_region=float(last.get("spill_outside_region", 0.0)),
            time_to_finish_s=self.finish,
            max_lateral_force_N=float(max(self.lat)) if self.lat else 0.0,
            max_tissue_force_N=float(max(self.tis)) if self.tis else 0.0,
            cost=self.cost,
            success=bool(last.get("success", False)),
        )
        return m

    def traces(self) -> dict[str, np.ndarray]:
        return {"t": np.asarray(self.t), "coverage": np.asarray(self.cov), "residual_liquid": np.asarray(self.res),
                "lateral_force_N": np.asarray(self.lat), "tissue_force_N": np.asarray(self.tis),
                "pump": np.asarray(self.pump)}

    @staticmethod
    def plot(traces: Mapping[str, np.ndarray], path: str, title: str) -> None:
        """Coverage and residual liquid; lateral and tissue forces; pump command, against time."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        t = traces["t"]
        fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
        axes[0].plot(t, traces["coverage"], label="coverage")
        axes[0].plot(t, traces["residual_liquid"], label="residual liquid")
        axes[0].set_ylabel("fraction")
        axes[0].legend(loc="center right")
        axes[1].plot(t, traces["lateral_force_N"], label="lateral (trocar)")
        axes[1].plot(t, traces["tissue_force_N"], label="tissue contact")
        axes[1].set_ylabel("force (N)")
        axes[1].legend(loc="upper right")
        axes[2].plot(t, traces["pump"], "k", lw=1)
        axes[2].set_ylabel("pump (+ irrigate, - suck)")
        axes[2].set_xlabel("time (s)")
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
