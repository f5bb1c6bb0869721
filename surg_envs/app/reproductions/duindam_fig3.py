"""Reproduction of Duindam & Sastry, Fig. 3: separating respiratory and cardiac SE(3) components from noisy
measurements of their composition, then predicting.

Conditions (Sec. III-B): respiratory period 4 s, cardiac 1.1 s, zero-mean Gaussian noise of standard deviation
0.1, 20 equally spaced triangular basis functions per component, fit on 0-6 s, predict afterwards. The paper's
figure is in unstated units with signals of order one; here translation is dimensionless with component
amplitudes of order one and rotation in radians of order one (exponential coordinates), and the noise of std 0.1
is added to every translation coordinate and, as a rotation vector, to the orientation. Samples at 500 Hz.
The cubic B-spline basis is reported alongside (not in the paper).
"""

from __future__ import annotations

import numpy as np

from surg_envs.geometry import se3
from baselines.heart.motion_estimation import fit_batch
from surg_envs.results import machine_info, package_versions
from surg_envs.physiology.heart_motion import PeriodicComponent
from surg_envs.results import write_record

T_D, T_H = 4.0, 1.1
FS = 500.0
FIT_END, PRED_END = 6.0, 12.0
NOISE = 0.1


def components() -> tuple[PeriodicComponent, PeriodicComponent]:
    """Order-one respiratory (2 harmonics) and cardiac (5 harmonics, sharp) components."""
    z2, z5 = np.zeros((2, 3)), np.zeros((5, 3))
    resp = PeriodicComponent(rot_cos=z2 + [[0.0, -0.35, 0.1], [-0.05, 0.0, 0.0]],
                             rot_sin=z2 + [[0.1, 0.0, 0.0], [0.0, 0.06, 0.03]],
                             pos_cos=z2 + [[-0.6, 0.1, -0.2], [-0.1, 0.0, 0.0]],
                             pos_sin=z2 + [[0.0, 0.2, 0.1], [0.1, 0.05, 0.0]])
    k = np.arange(1, 6)[:, None]
    card = PeriodicComponent(rot_cos=z5 + np.array([0.02, -0.03, 0.05]) / k,
                             rot_sin=z5 + np.array([0.08, 0.06, 0.2]) / k,
                             pos_cos=z5 + np.array([0.05, 0.04, -0.1]) / k,
                             pos_sin=z5 + np.array([0.2, -0.15, 0.45]) / k)
    return resp, card


def truth(t: np.ndarray):
    resp, card = components()
    phi_d, phi_h = (t / T_D) % 1.0, (t / T_H) % 1.0
    q_d, p_d = resp.pose(phi_d)
    q_h, p_h = card.pose(phi_h)
    q, p = se3.compose_pose(q_d, p_d, q_h, p_h)
    return phi_d, phi_h, (q_d, p_d), (q_h, p_h), (q, p)


def run(seed: int = 0, bases=("triangular", "cubic_bspline"), progress: bool = False) -> dict:
    from surg_envs.app.reproductions import Progress

    rng = np.random.default_rng(seed)
    t = np.arange(0.0, PRED_END, 1.0 / FS)
    phi_d, phi_h, (q_d, p_d), (q_h, p_h), (q, p) = truth(t)
    q_meas = se3.quat_mul(se3.quat_from_rotvec(rng.normal(0.0, NOISE, (t.size, 3))), q)
    p_meas = p + rng.normal(0.0, NOISE, p.shape)
    fit_sel = t < FIT_END
    out = {"t": t, "truth": {"r": se3.rotvec_from_quat(q), "p": p, "r_d": se3.rotvec_from_quat(q_d), "p_d": p_d,
                             "r_h": se3.rotvec_from_quat(q_h), "p_h": p_h},
           "measured": {"r": se3.rotvec_from_quat(q_meas), "p": p_meas}, "fits": {}, "errors": {}}
    bar = Progress("duindam-fig3", f"batch SE(3) fits on {int(fit_sel.sum())} samples, bases "
                   f"{', '.join(bases)}", len(bases), " fits", enabled=progress, every_s=0.0)
    for k, basis in enumerate(bases):
        fit = fit_batch(phi_d[fit_sel], phi_h[fit_sel], q_meas[fit_sel], p_meas[fit_sel], basis=basis)
        (eq_d, ep_d), (eq_h, ep_h) = fit.components(phi_d, phi_h)
        eq, ep = fit.pose(phi_d, phi_h)
        out["fits"][basis] = {"r": se3.rotvec_from_quat(eq), "p": ep, "r_d": se3.rotvec_from_quat(eq_d),
                              "p_d": ep_d, "r_h": se3.rotvec_from_quat(eq_h), "p_h": ep_h}
        errs = {}
        for name, sel in (("reconstruction_0_6s", fit_sel), ("prediction_6_12s", ~fit_sel)):
            errs[name] = {
                "rotation_rms_rad": float(np.sqrt(np.mean(se3.rotation_angle(eq[sel], q[sel]) ** 2))),
                "translation_rms": float(np.sqrt(np.mean(np.sum((ep[sel] - p[sel]) ** 2, axis=1)))),
                "respiratory_rotation_rms_rad": float(np.sqrt(np.mean(se3.rotation_angle(eq_d[sel], q_d[sel]) ** 2))),
                "respiratory_translation_rms": float(np.sqrt(np.mean(np.sum((ep_d[sel] - p_d[sel]) ** 2, axis=1)))),
                "cardiac_rotation_rms_rad": float(np.sqrt(np.mean(se3.rotation_angle(eq_h[sel], q_h[sel]) ** 2))),
                "cardiac_translation_rms": float(np.sqrt(np.mean(np.sum((ep_h[sel] - p_h[sel]) ** 2, axis=1)))),
            }
        errs["measurement_noise_rms"] = {
            "rotation_rad": float(np.sqrt(np.mean(se3.rotation_angle(q_meas, q) ** 2))),
            "translation": float(np.sqrt(np.mean(np.sum((p_meas - p) ** 2, axis=1))))}
        out["errors"][basis] = errs
        bar.update(k + 1)
    out["versions"], out["machine"], out["seed"] = package_versions(), machine_info(), seed
    return out


def markdown_table(result) -> str:
    lines = ["| basis | interval | combined rotation (rad) | combined translation | respiratory rot. | "
             "respiratory transl. | cardiac rot. | cardiac transl. |", "|---|---|---|---|---|---|---|---|"]
    for basis, errs in result["errors"].items():
        for name in ("reconstruction_0_6s", "prediction_6_12s"):
            e = errs[name]
            lines.append(f"| {basis} | {name} | {e['rotation_rms_rad']:.4f} | {e['translation_rms']:.4f} | "
                         f"{e['respiratory_rotation_rms_rad']:.4f} | {e['respiratory_translation_rms']:.4f} | "
                         f"{e['cardiac_rotation_rms_rad']:.4f} | {e['cardiac_translation_rms']:.4f} |")
    noise = next(iter(result["errors"].values()))["measurement_noise_rms"]
    lines.append(f"\nRMS errors against the true (noise-free) signals; the measurement noise itself has RMS "
                 f"{noise['rotation_rad']:.3f} rad (rotation) and {noise['translation']:.3f} (translation).")
    return "\n".join(lines)


def plot(result, path: str, basis: str = "triangular") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, tr, fit, meas = result["t"], result["truth"], result["fits"][basis], result["measured"]
    fig, axes = plt.subplots(2, 2, figsize=(13, 8), sharex=True)
    styles = ("-", "--", ":")
    for col, (key, label) in enumerate((("r", "rotation (exp. coordinates, rad)"), ("p", "translation"))):
        ax = axes[0, col]
        for i in range(3):
            ax.plot(t, meas[key][:, i], color=f"C{i}", alpha=0.25, lw=0.6)
            ax.plot(t, fit[key][:, i], color=f"C{i}", ls=styles[i], lw=1.4, label="xyz"[i])
        ax.axvline(FIT_END, color="k", lw=0.8)
        ax.set_title(f"({'ab'[col]}) combined {label}: measured (faint), fit (t < 6 s), prediction", fontsize=10)
        ax.legend(loc="upper right", ncol=3, fontsize=8)
        ax = axes[1, col]
        for comp, shade in (("_d", 0.35), ("_h", 1.0)):
            for i in range(3):
                ax.plot(t, tr[key + comp][:, i], color=f"C{i}", alpha=0.3, lw=3)
                ax.plot(t, fit[key + comp][:, i], color=f"C{i}", ls=styles[i], lw=1.0, alpha=shade)
        ax.axvline(FIT_END, color="k", lw=0.8)
        ax.set_title("respiratory (faint lines) and cardiac components: true (thick) and estimated", fontsize=10)
        ax.set_xlabel("time (s)")
    fig.suptitle(f"Duindam & Sastry Fig. 3 conditions ({basis} basis, 20 per component, noise std {NOISE})")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write(result, out_dir: str) -> dict[str, str]:
    record = {k: result[k] for k in ("errors", "versions", "machine", "seed")}
    return write_record(out_dir, "duindam_fig3", record, markdown_table(result), lambda path: plot(result, path))


def run_cli(episodes: int = 1, seed: int = 0, robustness: bool = False, progress: bool = True) -> dict:
    return run(seed=seed, progress=progress)
