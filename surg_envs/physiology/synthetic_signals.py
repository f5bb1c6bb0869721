"""Test-data generators with known ground truth: synthetic ECGs (true R-peak times) and synthetic tracks of a few
points on a beating heart surface (true rigid pose, phases and surface normal).

Every random draw comes from the ``np.random.Generator`` passed in, so a seed reproduces a signal exactly.
Units: ECG in millivolts (or microvolts with ``units="uV"``), motion in metres, time in seconds.

ECG model (a sum-of-Gaussians beat, as in McSharry et al.'s dynamical model but placed directly in time): each
beat is P, Q, R, S and T Gaussians around the R time; P and T offsets scale with ``sqrt(RR)`` (Bazett). Premature
ventricular contractions (PVCs) come early (coupling 0.55-0.70 of the RR interval), have no P wave, a wide
(~150 ms) and larger QRS with a discordant T wave, and are followed by a full compensatory pause (the two RR
intervals around the PVC add up to two normal ones). Disturbances: baseline wander (two sinusoids in
0.1-0.5 Hz), white noise, and muscle-artefact bursts (noise band-limited to 20-100 Hz under Hann envelopes).

Surface-track model: the rigid pose of a small patch is ``R(t) = R0 exp([r_d(phi_d) + r_h(phi_h)]_x)``,
``p(t) = p0 + R0 (s_d(phi_d) + s_h(phi_h))``, with respiratory and cardiac components periodic in smooth phases
(Fourier series with a few harmonics, zero at phase 0). The tracked points are
``x_i(t) = p(t) + R(t) (u_i + d_i(phi_h)) + noise``: rest offsets ``u_i`` on a slightly curved patch, plus a
non-rigid deformation ``d_i`` periodic with the heartbeat and zero-mean over a cycle (so the rigid pose is that of
the mean deformed shape), mostly tangential to the surface (its normal part is ``normal_fraction`` of the
tangential one), scaled to a chosen peak-to-peak amplitude per point.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from surg_envs.geometry.se3 import exp_so3

# ---------------------------------------------------------------------------------------------------------------
# ECG
# ---------------------------------------------------------------------------------------------------------------

# (offset from the R time in s, amplitude in units of the beat's R amplitude, Gaussian sigma s, offset scales
# with sqrt(RR))
NORMAL_WAVES = ((-0.20, 0.15, 0.025, True), (-0.030, -0.12, 0.008, False), (0.0, 1.0, 0.010, False),
                (0.030, -0.25, 0.008, False), (0.30, 0.30, 0.055, True))
PVC_WAVES = ((-0.035, -0.15, 0.015, False), (0.0, 1.0, 0.024, False), (0.065, -0.45, 0.022, False),
             (0.34, -0.55, 0.070, True))
PVC_R_GAIN = 1.7  # PVC R amplitude relative to a normal beat's


@dataclass
class SyntheticECG:
    """A synthetic ECG and its ground truth.

    ``samples`` (n,) in ``units``; ``fs`` Hz; ``r_times`` (beats,) s from sample 0; ``r_index`` the nearest sample
    indices; ``is_pvc`` (beats,) bool; ``rr`` the intervals preceding each beat (NaN for the first).
    """

    samples: np.ndarray
    fs: float
    r_times: np.ndarray
    is_pvc: np.ndarray
    units: str = "mV"

    @property
    def r_index(self) -> np.ndarray:
        return np.rint(self.r_times * self.fs).astype(int)

    @property
    def rr(self) -> np.ndarray:
        return np.concatenate([[np.nan], np.diff(self.r_times)])

    @property
    def duration(self) -> float:
        return self.samples.size / self.fs


def beat_times(rng: np.random.Generator, duration_s: float, heart_rate_bpm: float = 70.0, hrv_std: float = 0.03,
               pvc_prob: float = 0.0, coupling=(0.55, 0.70), t_first: float | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """R times on ``[0, duration_s - 0.15)`` (whole QRS complexes only) and PVC flags.

    Normal RR: ``RR0 (1 + 0.04 sin(2 pi 0.25 t + psi)) (1 + hrv_std N(0, 1))`` (respiratory sinus arrhythmia plus
    white variability), ``RR0 = 60 / heart_rate_bpm``. With probability ``pvc_prob`` a beat (never two in a row)
    is a PVC at ``c RR`` (``c ~ U(coupling)``), and the next beat follows after ``(2 - c) RR`` (full compensatory
    pause).
    """
    rr0 = 60.0 / heart_rate_bpm
    psi = rng.uniform(0, 2 * np.pi)
    t = rng.uniform(0.3, 0.3 + rr0) if t_first is None else float(t_first)
    times, pvc = [], []
    prev_pvc = False
    pause = None
    while t < duration_s - 0.15:  # only beats whose QRS lies inside the record
        times.append(t)
        pvc.append(prev_pvc)
        rr = rr0 * (1 + 0.04 * np.sin(2 * np.pi * 0.25 * t + psi)) * (1 + hrv_std * rng.standard_normal())
        if pause is not None:
            rr, pause, prev_pvc = pause, None, False
        elif pvc_prob > 0 and not prev_pvc and rng.random() < pvc_prob:
            c = rng.uniform(*coupling)
            rr, pause, prev_pvc = c * rr, (2.0 - c) * rr, True
        else:
            prev_pvc = False
        t += rr
    return np.array(times), np.array(pvc, dtype=bool)


def _beat_waveform(tt: np.ndarray, rr: float, r_amp: float, waves) -> np.ndarray:
    """Sum of the Gaussian waves of one beat at times ``tt`` relative to its R time."""
    out = np.zeros_like(tt)
    scale = np.sqrt(max(rr, 0.3))
    for off, a, w, scales in waves:
        c = off * scale if scales else off
        out += a * r_amp * np.exp(-0.5 * ((tt - c) / w) ** 2)
    return out


def band_limited_noise(rng: np.random.Generator, n: int, fs: float, f_lo: float, f_hi: float) -> np.ndarray:
    """Unit-RMS Gaussian noise whose spectrum is flat on ``[f_lo, min(f_hi, 0.45 fs)]`` and zero elsewhere (FFT
    masking of white noise)."""
    spec = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, 1.0 / fs)
    spec[(f < f_lo) | (f > min(f_hi, 0.45 * fs))] = 0.0
    x = np.fft.irfft(spec, n)
    return x / max(np.sqrt(np.mean(x**2)), 1e-300)


def baseline_wander(rng: np.random.Generator, t: np.ndarray, amplitude: float) -> np.ndarray:
    """Two sinusoids with frequencies ~U(0.1, 0.5) Hz whose amplitudes add up to ``amplitude``."""
    w = rng.uniform(0.3, 0.7)
    out = np.zeros_like(t)
    for frac in (w, 1 - w):
        out += frac * amplitude * np.sin(2 * np.pi * rng.uniform(0.1, 0.5) * t + rng.uniform(0, 2 * np.pi))
    return out


def muscle_artefact(rng: np.random.Generator, n: int, fs: float, rms: float, bursts_per_min: float = 6.0,
                    duration_s=(0.3, 1.5)) -> np.ndarray:
    """Bursts of 20-100 Hz noise (``rms`` inside a burst) under Hann envelopes; burst starts are a Poisson
    process of rate ``bursts_per_min``."""
    if rms <= 0 or bursts_per_min <= 0:
        return np.zeros(n)
    noise = band_limited_noise(rng, n, fs, 20.0, 100.0)
    env = np.zeros(n)
    t_end = n / fs
    t = rng.exponential(60.0 / bursts_per_min)
    while t < t_end:
        d = rng.uniform(*duration_s)
        i0, i1 = int(t * fs), min(n, int((t + d) * fs))
        if i1 > i0:
            env[i0:i1] = np.maximum(env[i0:i1], np.hanning(int(d * fs) + 2)[1:1 + i1 - i0])
        t += d + rng.exponential(60.0 / bursts_per_min)
    # a Hann window has an RMS of sqrt(3/8); rescale so a burst's RMS is ``rms``
    return rms / np.sqrt(3.0 / 8.0) * env * noise


def synthesize_realistic_ecg(rng: np.random.Generator, duration_s: float = 60.0, fs: float = 360.0,
                   heart_rate_bpm: float = 70.0, hrv_std: float = 0.03, pvc_prob: float = 0.0,
                   r_amplitude_mv: float = 1.0, amplitude_std: float = 0.08, wander_mv: float = 0.0,
                   noise_std_mv: float = 0.02, emg_rms_mv: float = 0.0, emg_bursts_per_min: float = 6.0,
                   inverted: bool = False, units: str = "mV") -> SyntheticECG:
    """A synthetic ECG with known R-peak times (see the module docstring for the model).

    Args:
        duration_s, fs: length and sampling rate (any rate; the detector is specified for 100-2000 Hz).
        heart_rate_bpm, hrv_std, pvc_prob: beat timing (``beat_times``).
        r_amplitude_mv, amplitude_std: R amplitude of normal beats, with per-beat ``N(1, amplitude_std)`` and a
            +-10 % respiratory modulation.
        wander_mv: peak baseline wander (two 0.1-0.5 Hz sinusoids). noise_std_mv: white noise.
        emg_rms_mv, emg_bursts_per_min: muscle-artefact bursts (20-100 Hz).
        inverted: multiply the lead by -1 (electrodes swapped). units: ``"mV"`` or ``"uV"`` (x1000).
    """
    if units not in ("mV", "uV"):
        raise ValueError(f"units must be 'mV' or 'uV', got {units!r}")
    n = int(round(duration_s * fs))
    t = np.arange(n) / fs
    r_times, is_pvc = beat_times(rng, duration_s, heart_rate_bpm, hrv_std, pvc_prob)
    rr_prev = np.concatenate([[60.0 / heart_rate_bpm], np.diff(r_times)])
    resp_psi = rng.uniform(0, 2 * np.pi)
    x = np.zeros(n)
    for tr, rr, pvc in zip(r_times, rr_prev, is_pvc):
        amp = r_amplitude_mv * (1 + amplitude_std * rng.standard_normal()) * (1 + 0.1 * np.sin(
            2 * np.pi * 0.25 * tr + resp_psi))
        lo, hi = np.searchsorted(t, [tr - 0.45, tr + 0.85])
        if hi <= lo:
            continue
        # a normal beat's T wave scales with the RR that follows the previous beat; use the preceding RR
        rr_eff = rr if not pvc else 60.0 / heart_rate_bpm
        waves = PVC_WAVES if pvc else NORMAL_WAVES
        x[lo:hi] += _beat_waveform(t[lo:hi] - tr, rr_eff, amp * (PVC_R_GAIN if pvc else 1.0), waves)
    if wander_mv > 0:
        x += baseline_wander(rng, t, wander_mv)
    if noise_std_mv > 0:
        x += noise_std_mv * rng.standard_normal(n)
    x += muscle_artefact(rng, n, fs, emg_rms_mv, emg_bursts_per_min)
    if inverted:
        x = -x
    if units == "uV":
        x = 1000.0 * x
    return SyntheticECG(x, float(fs), r_times, is_pvc, units)


# ---------------------------------------------------------------------------------------------------------------
# Tracked points on a heart surface
# ---------------------------------------------------------------------------------------------------------------

def _fourier(phi: np.ndarray, cos_c: np.ndarray, sin_c: np.ndarray) -> np.ndarray:
    """``x(phi) = sum_k a_k (cos(2 pi k phi) - 1) + b_k sin(2 pi k phi)``; coefficients (harmonics, dims)."""
    k = np.arange(1, cos_c.shape[0] + 1)
    ang = 2 * np.pi * np.asarray(phi, dtype=float)[..., None] * k
    return (np.cos(ang) - 1.0) @ cos_c + np.sin(ang) @ sin_c


def _peak_to_peak(cos_c: np.ndarray, sin_c: np.ndarray, n: int = 96) -> float:
    """Largest distance between two points of the closed curve ``x(phi)`` (sampled on ``n`` phases)."""
    x = _fourier(np.arange(n) / n, cos_c, sin_c)
    return float(np.linalg.norm(x[:, None] - x[None], axis=-1).max())


def _random_periodic(rng: np.random.Generator, harmonics: int, weights: np.ndarray, target_pp: float):
    """Random Fourier coefficients (decaying as 1/k) with per-axis ``weights``, scaled to ``target_pp``."""
    k = np.arange(1, harmonics + 1)[:, None]
    cos_c = rng.standard_normal((harmonics, 3)) * weights / k
    sin_c = rng.standard_normal((harmonics, 3)) * weights / k
    pp = _peak_to_peak(cos_c, sin_c)
    return cos_c * target_pp / pp, sin_c * target_pp / pp


@dataclass
class SurfaceMotion:
    """The rigid motion of the patch: smooth phases and Fourier components (see the module docstring).

    ``phase_rate`` functions give the instantaneous frequency; phases are ``f t + m sin(2 pi f_m t + psi)``, smooth
    (C-infinity), so the generating motion has well-defined accelerations at every time.
    """

    R0: np.ndarray
    p0: np.ndarray
    f_h: float
    f_d: float
    hrv: tuple  # (modulation depth of the cardiac phase, modulation frequency, phase offset)
    card: tuple  # (rot_cos, rot_sin, pos_cos, pos_sin)
    resp: tuple
    respiration: bool

    def phases(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Unwrapped respiratory and cardiac phases (cycles) at ``t``."""
        t = np.asarray(t, dtype=float)
        m, fm, psi = self.hrv
        phi_h = self.f_h * t + m * (np.sin(2 * np.pi * fm * t + psi) - np.sin(psi))
        phi_d = self.f_d * t if self.respiration else np.zeros_like(t)
        return phi_d, phi_h

    def pose(self, t) -> tuple[np.ndarray, np.ndarray]:
        """``(R, p)`` at ``t`` (any shape): (..., 3, 3) and (..., 3)."""
        phi_d, phi_h = self.phases(t)
        r = _fourier(phi_h, *self.card[:2])
        s = _fourier(phi_h, *self.card[2:])
        if self.respiration:
            r = r + _fourier(phi_d, *self.resp[:2])
            s = s + _fourier(phi_d, *self.resp[2:])
        return self.R0 @ exp_so3(r), self.p0 + s @ self.R0.T


@dataclass
class SyntheticTracks:
    """Tracked points and their ground truth.

    ``t`` (T,) s; ``points`` (T, N, 3) m, noisy and deformed; ``R``, ``p``: the true rigid pose of the patch
    (T, 3, 3), (T, 3) (origin at the patch centre, z the outward normal); ``normal`` = ``R[:, :, 2]``;
    ``phase_d``, ``phase_h`` in [0, 1) (respiratory phase 0 throughout without respiration); ``cycles_h``,
    ``cycles_d``: whole cycles completed in the recording; ``rest_offsets`` (N, 3) body-frame ``u_i``;
    ``deformation`` (T, N, 3) the world-frame non-rigid displacement ``R d_i``; ``motion`` evaluates the rigid
    pose at any time.
    """

    t: np.ndarray
    points: np.ndarray
    R: np.ndarray
    p: np.ndarray
    phase_d: np.ndarray
    phase_h: np.ndarray
    cycles_d: int
    cycles_h: int
    rest_offsets: np.ndarray
    deformation: np.ndarray
    motion: SurfaceMotion = field(repr=False)

    @property
    def normal(self) -> np.ndarray:
        return self.R[:, :, 2]


def _tilted_rest_rotation(rng: np.random.Generator, tilt_deg: float) -> np.ndarray:
    """A rest orientation whose normal is ``tilt_deg`` off world z (about a random horizontal axis), with a
    random twist about the normal."""
    a = rng.uniform(0, 2 * np.pi)
    axis = np.array([np.cos(a), np.sin(a), 0.0])
    twist = rng.uniform(-np.pi, np.pi)
    return exp_so3(axis * np.deg2rad(tilt_deg)) @ exp_so3(np.array([0.0, 0.0, twist]))


def synthesize_surface_tracks(rng: np.random.Generator, duration_s: float = 30.0, fs: float = 25.0,
                              n_points: int = 4, spacing_m: float = 4e-3, heart_rate_hz: float = 1.2,
                              resp_rate_hz: float = 0.2, respiration: bool = True,
                              cardiac_pp_m: float = 3e-3, resp_pp_m: float = 4e-3,
                              cardiac_rot_deg: float = 3.0, resp_rot_deg: float = 1.5,
                              deformation_pp_m=(2e-3, 3e-3), normal_fraction: float = 0.15,
                              noise_std_m: float = 1e-4, tilt_deg: float = 20.0,
                              rest_position=(0.0, 0.0, 0.1), surface_radius_m: float = 0.03) -> SyntheticTracks:
    """Synthetic stereo tracks of ``n_points`` points a few mm apart on a beating heart surface.

    Args:
        duration_s, fs: recording length and frame rate (25 Hz video by default).
        n_points, spacing_m: points on a ring of diameter ~``spacing_m`` (angles jittered), on a sphere of radius
            ``surface_radius_m`` (a slightly curved surface whose normal at the patch centre is body z).
        heart_rate_hz, resp_rate_hz, respiration: rates; ``respiration=False`` is the phantom (cardiac only).
            The cardiac phase carries a +-4 % rate modulation (smooth).
        cardiac_pp_m, resp_pp_m: peak-to-peak displacement of each rigid component (mostly along the normal for
            the heartbeat, mostly tangential for breathing). cardiac_rot_deg, resp_rot_deg: their peak-to-peak
            rotation.
        deformation_pp_m: per-point non-rigid deformation, peak-to-peak drawn uniformly in this range (m);
            ``normal_fraction`` scales its normal component relative to the tangential ones.
        noise_std_m: white tracker noise per coordinate. tilt_deg: angle between the surface normal and world z
            (the camera axis) at rest.
    """
    R0 = _tilted_rest_rotation(rng, tilt_deg)
    p0 = np.asarray(rest_position, dtype=float)
    # rigid components: cardiac mostly normal (z) with lateral parts, breathing mostly along x (caudal)
    card = (*_random_periodic(rng, 3, np.array([0.4, 0.4, 1.0]), np.deg2rad(cardiac_rot_deg)),
            *_random_periodic(rng, 3, np.array([0.35, 0.35, 1.0]), cardiac_pp_m))
    resp = (*_random_periodic(rng, 2, np.array([0.3, 1.0, 0.3]), np.deg2rad(resp_rot_deg)),
            *_random_periodic(rng, 2, np.array([1.0, 0.2, 0.35]), resp_pp_m))
    motion = SurfaceMotion(R0, p0, heart_rate_hz, resp_rate_hz if respiration else 0.0,
                           (0.04 * heart_rate_hz / 0.25 / (2 * np.pi), 0.25, rng.uniform(0, 2 * np.pi)),
                           card, resp, respiration)
    t = np.arange(int(round(duration_s * fs))) / fs
    R, p = motion.pose(t)
    phi_d, phi_h = motion.phases(t)
    # rest offsets on a ring, on a sphere of radius surface_radius_m (centre of the ring on the patch origin)
    ang = 2 * np.pi * np.arange(n_points) / n_points + rng.uniform(-0.3, 0.3, n_points)
    rad = 0.5 * spacing_m * rng.uniform(0.85, 1.15, n_points)
    u = np.stack([rad * np.cos(ang), rad * np.sin(ang), np.zeros(n_points)], -1)
    u[:, 2] = -(u[:, 0] ** 2 + u[:, 1] ** 2) / (2 * surface_radius_m)
    u[:, 2] -= u[:, 2].mean()  # the patch origin lies in the points' mean plane
    # non-rigid deformation, periodic in the cardiac phase, scaled per point
    d_body = np.zeros((t.size, n_points, 3))
    for i in range(n_points):
        c, s = _random_periodic(rng, 3, np.array([1.0, 1.0, normal_fraction]), rng.uniform(*deformation_pp_m))
        d_body[:, i] = _fourier(phi_h, c, s) + c.sum(axis=0)  # zero mean over a cycle: the rigid pose is the
        # pose of the mean deformed shape
    deformation = np.einsum("tij,tnj->tni", R, d_body)
    clean = p[:, None, :] + np.einsum("tij,nj->tni", R, u) + deformation
    points = clean + noise_std_m * rng.standard_normal(clean.shape)
    return SyntheticTracks(t, points, R, p, np.mod(phi_d, 1.0), np.mod(phi_h, 1.0),
                           int(np.floor(phi_d[-1] - phi_d[0])), int(np.floor(phi_h[-1] - phi_h[0])),
                           u, deformation, motion)
