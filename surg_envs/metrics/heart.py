"""Metrics and plots for the beating-heart envs (names are public: keep them)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from surg_envs.metrics.base import EpisodeRecorder

HORIZONS_MS = (0, 20, 100)
CONVERGED_MM = 1.0
CONVERGED_DEG = 1.0
CONVERGED_WINDOW_S = 0.5


def convergence_times(t, pos_err, rot_err, changes, end, window_s: float = CONVERGED_WINDOW_S):
    """For each reference change (the episode start counts as one), the time from the change to the first
    instant after which the RMS position error over the next ``window_s`` is below 1 mm and the RMS orientation
    error below 1 deg (a window rather than "stays below until the next change", so that isolated spikes from
    beat-to-beat variability do not count as not converged). None if that never happens before the next change."""
    out = []
    bounds = list(changes) + [end + 1e-9]
    for c, nxt in zip(bounds[:-1], bounds[1:]):
        sel = np.flatnonzero((t >= c - 1e-9) & (t < nxt - 1e-9))
        found = None
        if sel.size:
            dt = (t[sel[-1]] - t[sel[0]]) / max(1, sel.size - 1) if sel.size > 1 else 1.0
            w = max(1, int(round(window_s / dt)))
            p2 = np.concatenate([[0.0], np.cumsum(pos_err[sel] ** 2)])
            r2 = np.concatenate([[0.0], np.cumsum(rot_err[sel] ** 2)])
            for i in range(0, sel.size - w + 1):
                if (np.sqrt((p2[i + w] - p2[i]) / w) < CONVERGED_MM
                        and np.sqrt((r2[i + w] - r2[i]) / w) < CONVERGED_DEG):
                    found = float(t[sel[i]] - c)
                    break
        out.append(found)
    return out


class HeartRecorder(EpisodeRecorder):
    """Position and orientation errors every step, the policy's heart-position predictions at 0, 20 and 100 ms
    (if it exposes ``pred_pos_<h>ms``) against the true heart position at those times, and convergence after
    reference changes.

    Metrics: ``rms_position_error_mm``, ``max_position_error_mm``, ``rms_orientation_error_deg``,
    ``max_orientation_error_deg``, ``prediction_rms_mm`` (``{"0ms", "20ms", "100ms"}``; estimating policies
    only, over the steps where they had a prediction), ``convergence_time_s`` (list, one per reference change
    including the start; see :func:`convergence_times`) and ``mean_convergence_time_s``; ``collided`` (the
    episode ended by touching the heart or running away: a failure, whatever its RMS over the steps it lasted)
    and ``survived_fraction`` (time reached over the time available: the horizon, or the end of a recording).
    """

    def __init__(self, env, policy):
        super().__init__(env, policy)
        u = env.unwrapped
        end = getattr(getattr(u, "signals", None), "end_time", None)
        horizon = float(getattr(u, "horizon_s", 0.0))
        self.available_s = min(horizon, end) if end is not None else horizon
        self.t, self.pos, self.rot, self.heart = [], [], [], []
        self.changes = [0.0]
        self.preds = {h: [] for h in HORIZONS_MS}

    def _record(self, info: Mapping, estimates: Mapping[str, float]) -> None:
        self.pos.append(info["position_error_mm"])
        self.rot.append(info["orientation_error_deg"])
        self.heart.append(np.asarray(info["true_heart_pos"], dtype=float))
        if info.get("reference_changed"):
            self.changes.append(info["time_s"])
        for h in HORIZONS_MS:
            # the policy's estimate was made from the previous observation, for time t_prev + h
            p = estimates.get(f"pred_pos_{h}ms")
            self.preds[h].append(None if p is None else np.asarray(p, dtype=float))

    def metrics(self) -> dict:
        m = super().metrics()
        pos, rot = np.asarray(self.pos), np.asarray(self.rot)
        t = np.asarray(self.t)
        m.update(
            rms_position_error_mm=self.unless_unstable(float(np.sqrt(np.mean(pos**2))) if pos.size else 0.0),
            max_position_error_mm=self.unless_unstable(float(pos.max()) if pos.size else 0.0),
            rms_orientation_error_deg=self.unless_unstable(float(np.sqrt(np.mean(rot**2))) if rot.size else 0.0),
            max_orientation_error_deg=self.unless_unstable(float(rot.max()) if rot.size else 0.0),
            collided=self.reason in ("collision", "runaway"),
            survived_fraction=float(min(1.0, t[-1] / self.available_s)) if t.size and self.available_s > 0 else 0.0,
        )
        conv = convergence_times(t, pos, rot, self.changes, t[-1] if t.size else 0.0)
        m["convergence_time_s"] = conv
        vals = [c for c in conv if c is not None] if not self.unstable else []
        m["mean_convergence_time_s"] = float(np.mean(vals)) if vals else None
        pred = self._prediction_rms()
        if pred is not None:
            m["prediction_rms_mm"] = pred
        return m

    def _prediction_rms(self):
        if not self.heart or all(p is None for p in self.preds[0]):
            return None
        heart = np.asarray(self.heart)
        t = np.asarray(self.t)
        out = {}
        for h in HORIZONS_MS:
            errs = []
            for i, p in enumerate(self.preds[h]):
                if p is None or not np.all(np.isfinite(p)):
                    continue
                # estimate made at step i (after observing t[i-1]) for time t[i-1] + h, i.e. compare with the
                # true position at that time (time stamps are on the control grid)
                t_target = (t[i - 1] if i > 0 else 0.0) + h * 1e-3
                j = int(np.searchsorted(t, t_target - 1e-9))
                if j < t.size and abs(t[j] - t_target) < 1e-6:
                    errs.append(np.linalg.norm(p - heart[j]) * 1e3)
            out[f"{h}ms"] = float(np.sqrt(np.mean(np.square(errs)))) if errs else None
        return out

    def traces(self) -> dict:
        return {"t": np.asarray(self.t), "position_error_mm": np.asarray(self.pos),
                "orientation_error_deg": np.asarray(self.rot), "changes": np.asarray(self.changes)}

    @staticmethod
    def plot(traces: Mapping, path: str, title: str) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        axes[0].plot(traces["t"], traces["position_error_mm"], "C0")
        axes[0].set_ylabel("position error (mm)")
        axes[1].plot(traces["t"], traces["orientation_error_deg"], "C1")
        axes[1].set_ylabel("orientation error (deg)")
        axes[1].set_xlabel("time (s)")
        for ax in axes:
            for c in traces["changes"][1:]:
                ax.axvline(c, color="0.6", ls=":")
            ax.grid(alpha=0.3)
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
