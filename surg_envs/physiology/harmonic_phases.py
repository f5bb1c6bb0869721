"""Respiratory and cardiac phases from motion by causal sliding-window harmonic regression (``motion_phases=
"harmonic"``, SurgEnvs/BeatingHeart-v3).

Every value at time ``t_n`` uses samples up to ``t_n`` only. The positions ``x(s)`` (3-D) are split into a
cardiac band (the heartbeat's fundamental and its harmonics) and a respiratory band (everything slower) by
least squares over the trailing cardiac cycle, and each band's phase is the angle of its fundamental: a causal
analytic-signal (complex demodulation) estimate, with the cycle as the integration window (the Fourier linear
combiner of Vaz & Thakor / Riviere's WFLC, solved in batch over the window instead of by LMS).

1. **Cardiac period** ``T_h``: the autocorrelation of the differenced positions over the trailing
   ``cardiac_window_s`` (``motion_phases.autocorrelation_period``), updated every ``update_s``.
2. **Cardiac band**, every ``sample_s`` (0.04 s, the frame spacing of 25 Hz video; the phase advances at the
   estimated rate in between): over ``s in [t - window_cycles T_h, t]``, fit (per axis)
   ``x(s) = sum_{j<=poly} a_j (s - t)^j + sum_{k<=K_h} Re(Z_k e^{2 pi i k f (s - t)})``: the polynomial is the
   respiratory band (breathing is slow over one heartbeat), the harmonics the cardiac one. The frequency ``f``
   is refined per window about ``1/T_h`` (parabolic minimum of the residual over ``f (1 + {-e, 0, e})``), so a
   heart rate that drifts within the autocorrelation window does not bias the phase at the window's end. Once
   breathing is found, its fit so far (step 5) is subtracted from the window first: over a heartbeat its
   curvature would otherwise leak into the fundamental (measured on in vivo-like tracks: 0.013-0.024 -> 0.011-0.013
   cycle rms).
3. **Cardiac phase**: ``Z_1(t) = Z^0 e^{2 pi i phi_h(t)}`` for a fixed complex 3-vector ``Z^0`` (the aligned
   mean of the fundamentals seen so far): ``phi_h(t) = arg <Z^0, Z_1(t)> / 2 pi``. The phase is that of the
   motion's fundamental, so the same phase means the same point of the waveform in every cycle (no fiducial
   that can hop between similar maxima, no extrapolation between fiducials), and cycles are counted by wraps.
4. **Respiratory band**: ``r(t) = a_0(t)`` (the polynomial at the window's end), causal. Every ``update_s``,
   over the trailing ``respiration_window_s`` of ``r`` (at least ``min_respiration_s``): the respiratory
   frequency maximising the variance explained by a ``K_d``-harmonic fit plus a linear trend, among
   frequencies in ``RR_RANGE_HZ`` with at least ``min_breath_cycles`` cycles in the data (a best frequency at
   an end of that range is no breath yet). Breathing is
   *present* when the explained harmonic part has a standard deviation above ``max(min_respiration_m,
   respiration_ratio * std(cardiac band))`` and explains at least ``min_explained`` of ``r``'s detrended
   variance (a slow drift or noise does not qualify); it switches off below half that amplitude (hysteresis).
   Absent (a phantom, an apnoea), the respiratory phase is 0 throughout.
5. **Respiratory phase**: as 3, from the fundamental of the harmonic fit of ``r`` over the trailing breath.
6. **Tracking**: each phase goes through an alpha-beta tracker (:class:`_PhaseTracker`) that smooths the
   window estimates' noise; ``period_*`` is the tracker's.

Before an estimate exists (~3.4 s for the heartbeat, ~1.6 breaths for breathing at 0.17 Hz) the phase is 0 and
``period_h``/``period_d`` are NaN.
"""

from __future__ import annotations

import numpy as np

from surg_envs.physiology.motion_phases import HR_RANGE_HZ, RR_RANGE_HZ, MotionPhases, autocorrelation_period


def harmonic_design(s: np.ndarray, f, n_harmonics: int, poly: int) -> np.ndarray:
    """Columns ``1, s, .., s^poly, cos(2 pi k f s), sin(2 pi k f s)`` (k = 1..n_harmonics) at times ``s`` (n,):
    (n, p) for a scalar ``f``, (F, n, p) for an array of frequencies."""
    f_arr = np.atleast_1d(np.asarray(f, dtype=float))
    ang = 2 * np.pi * f_arr[:, None, None] * s[None, :, None] * np.arange(1, n_harmonics + 1)
    powers = np.broadcast_to(s[:, None] ** np.arange(poly + 1), (f_arr.size, s.size, poly + 1))
    a = np.concatenate([powers, np.cos(ang), np.sin(ang)], axis=-1)
    return a if np.ndim(f) else a[0]


def harmonic_fit(s: np.ndarray, x: np.ndarray, f, n_harmonics: int, poly: int):
    """Least-squares fit of :func:`harmonic_design` to ``x`` (n, d): ``(coefficients, residual sum of squares)``;
    with an array of frequencies, one fit per frequency ((F, p, d), (F,))."""
    a = harmonic_design(s, np.atleast_1d(np.asarray(f, dtype=float)), n_harmonics, poly)
    at = np.swapaxes(a, 1, 2)
    coef = np.linalg.solve(at @ a + 1e-12 * np.eye(a.shape[2]), at @ x)
    rss = np.sum((x - a @ coef) ** 2, axis=(1, 2))
    return (coef, rss) if np.ndim(f) else (coef[0], float(rss[0]))


def refined_fit(s, x, f, n_harmonics, poly, rel_step):
    """Step 2's frequency refinement: the fit at the parabolic minimum of the residual over ``f (1 + {-e, 0, e})``
    (kept within those bounds). Returns ``(coefficients, frequency)``."""
    fs = f * (1.0 + rel_step * np.array([-1.0, 0.0, 1.0]))
    coefs, rss = harmonic_fit(s, x, fs, n_harmonics, poly)
    den = rss[0] - 2 * rss[1] + rss[2]
    if rel_step == 0 or den <= 0:
        return coefs[1], f
    off = float(np.clip(0.5 * (rss[0] - rss[2]) / den, -1.0, 1.0))
    f_best = f * (1.0 + rel_step * off)
    return harmonic_fit(s, x, f_best, n_harmonics, poly)[0], f_best


def fundamental(coef: np.ndarray, poly: int, n_harmonics: int) -> np.ndarray:
    """The complex amplitude ``Z_1 = C_1 - i S_1`` (d,) of the fundamental at ``s = 0``."""
    return coef[poly + 1] - 1j * coef[poly + 1 + n_harmonics]


class _PhaseReference:
    """Step 3: ``phi = arg <Z^0, Z> / 2 pi`` with ``Z^0`` the running mean of the phase-aligned fundamentals
    (time constant ``tau`` samples), fixed in phase by the first one."""

    def __init__(self, tau: float):
        self.z0 = None
        self.n = 0
        self.tau = tau

    def phase(self, z: np.ndarray) -> float:
        if self.z0 is None:
            self.z0 = z.copy()
        phi = float(np.angle(np.vdot(self.z0, z)) / (2 * np.pi))
        self.n += 1
        beta = 1.0 / min(self.n + 1, self.tau)
        self.z0 = self.z0 + beta * (z * np.exp(-2j * np.pi * phi) - self.z0)
        return phi % 1.0

    def reset(self):
        self.z0 = None
        self.n = 0


def _estimate(pos: np.ndarray, dt: float, *, update_s: float = 0.5, cardiac_window_s: float = 8.0,
                             window_cycles: float = 1.0, cardiac_harmonics: int = 3, poly: int = 1,
                             rel_step: float = 0.03, respiration_window_s: float = 20.0,
                             min_respiration_s: float = 5.0, min_breath_cycles: float = 1.0,
                             respiration_harmonics: int = 2, min_respiration_m: float = 2e-4,
                             respiration_ratio: float = 0.15, min_explained: float = 0.5,
                             reference_tau_s: float = 10.0, track_gain: float = 0.2,
              subtract_respiration: bool = True) -> MotionPhases:
    """Steps 1-6 on samples ``pos`` (n, 3) every ``dt`` s."""
    pos = np.asarray(pos, dtype=float)
    n = pos.shape[0]
    out = MotionPhases(np.zeros(n), np.zeros(n), np.full(n, np.nan), np.full(n, np.nan), np.zeros(n, dtype=bool))
    every = max(1, int(round(update_s / dt)))
    tau = reference_tau_s / dt
    ref_h, ref_d = _PhaseReference(tau), _PhaseReference(tau)
    track_h, track_d = _PhaseTracker(track_gain, dt), _PhaseTracker(track_gain, dt)
    t_h = f_h = t_d = None
    resp_on = False
    r = np.full((n, 3), np.nan)  # respiratory band (step 4)
    c_var = np.full(n, np.nan)  # variance of the cardiac band over its window
    r_start = None
    resp_model = None  # (coefficients, frequency) of the respiratory fit at the previous sample
    for i in range(n):
        if i % every == 0:
            w0 = max(0, i + 1 - int(cardiac_window_s / dt))
            if i + 1 - w0 >= int(3.0 / dt):
                est = autocorrelation_period(np.diff(pos[w0:i + 1], axis=0), dt, HR_RANGE_HZ)
                if est is not None:
                    t_h = est
                    if f_h is None or abs(f_h * est - 1.0) > 0.15:
                        f_h = 1.0 / est
        if t_h is None:
            continue
        m = int(round(window_cycles * t_h / dt))
        if i + 1 < m:
            continue
        s = (np.arange(i + 1 - m, i + 1) - i) * dt
        x = pos[i + 1 - m:i + 1]
        if resp_model is not None:  # the breathing fitted so far, subtracted (its curvature would leak)
            x = x - harmonic_design(s + dt, resp_model[1], respiration_harmonics, 0) @ resp_model[0]
        coef, f_new = refined_fit(s, x, f_h, cardiac_harmonics, poly, rel_step)
        # the window's own frequency, kept within 15 % of the autocorrelation's
        f_h = f_new if abs(f_new * t_h - 1.0) < 0.15 else 1.0 / t_h
        r[i] = coef[0] + (0.0 if resp_model is None else
                          harmonic_design(np.array([dt]), resp_model[1], respiration_harmonics, 0)[0] @ resp_model[0])
        harm = harmonic_design(s, f_h, cardiac_harmonics, poly)[:, poly + 1:] @ coef[poly + 1:]
        c_var[i] = float(np.sum(np.var(harm, axis=0)))
        if r_start is None:
            r_start = i
        if i % every == 0 and (i - r_start) * dt >= min_respiration_s:
            lo = max(r_start, i + 1 - int(respiration_window_s / dt))
            resp_on, t_d = _respiration(r[lo:i + 1], dt, float(np.mean(c_var[lo:i + 1])), resp_on, t_d,
                                        respiration_harmonics, min_breath_cycles, min_respiration_m,
                                        respiration_ratio, min_explained)
            if not resp_on:
                ref_d.reset()
                track_d.reset()
                resp_model = None
        out.phi_h[i] = track_h.update(ref_h.phase(fundamental(coef, poly, cardiac_harmonics)), f_h)
        out.period_h[i] = 1.0 / track_h.f
        out.respiration[i] = resp_on
        if resp_on and t_d is not None:
            lo = max(r_start, i + 1 - int(round(t_d / dt)))
            sd = (np.arange(lo, i + 1) - i) * dt
            cd, _ = harmonic_fit(sd, r[lo:i + 1], 1.0 / t_d, respiration_harmonics, 0)
            resp_model = (cd, 1.0 / t_d) if subtract_respiration else None
            out.phi_d[i] = track_d.update(ref_d.phase(fundamental(cd, 0, respiration_harmonics)), 1.0 / t_d)
            out.period_d[i] = 1.0 / track_d.f
    return out


def estimate_harmonic_phases(pos: np.ndarray, dt: float, *, sample_s: float = 0.04, **kw) -> MotionPhases:
    """Causal phases from positions ``pos`` (n, 3) sampled every ``dt`` s (steps 1-6 of the module docstring),
    computed on every ``k``-th sample (``k dt ~ sample_s``, the frame spacing of 25 Hz video) and advanced at
    the estimated rate in between (the value at sample ``i`` uses samples up to ``i`` only)."""
    pos = np.asarray(pos, dtype=float)
    k = max(1, int(round(sample_s / dt)))
    dec = _estimate(pos[::k], dt * k, **kw)
    n = pos.shape[0]
    j = np.arange(n) // k
    lag = (np.arange(n) - j * k) * dt
    out = MotionPhases(*(np.array(a)[j] for a in (dec.phi_d, dec.phi_h, dec.period_d, dec.period_h,
                                                   dec.respiration)))
    for phi, period in ((out.phi_d, out.period_d), (out.phi_h, out.period_h)):
        ok = np.isfinite(period)
        phi[ok] = np.mod(phi[ok] + lag[ok] / period[ok], 1.0)
    return out


class _PhaseTracker:
    """Step 6: an alpha-beta tracker of the unwrapped phase and its rate: ``phi <- phi + f dt + g d``,
    ``f <- f + g^2 / (2 - g) d / dt`` with ``d`` the wrapped innovation of the measured phase (critically damped;
    gain ``g`` per sample). It removes the window estimate's sample-to-sample noise at the cost of a lag of a
    few samples for a change of rate."""

    def __init__(self, gain: float, dt: float):
        self.g, self.dt = gain, dt
        self.reset()

    def reset(self):
        self.phi = self.f = None

    def update(self, z: float, f_meas: float) -> float:
        if self.phi is None:
            self.phi, self.f = z, f_meas
            return z % 1.0
        pred = self.phi + self.f * self.dt
        d = (z - pred + 0.5) % 1.0 - 0.5
        self.phi = pred + self.g * d
        self.f += self.g**2 / (2.0 - self.g) * d / self.dt
        return self.phi % 1.0


def _respiration(r, dt, c_var, on, t_d, n_harmonics, min_cycles, min_m, ratio, min_explained):
    """Step 4: ``(present, period)`` from the respiratory band ``r`` (m, 3) over the trailing window (searched on
    samples ~0.2 s apart: breathing is slow)."""
    q = max(1, int(round(0.2 / dt)))
    r, dt = r[::-1][::q][::-1], dt * q
    s = (np.arange(r.shape[0]) - (r.shape[0] - 1)) * dt
    duration = r.shape[0] * dt
    f_lo = max(RR_RANGE_HZ[0], min_cycles / duration)
    if f_lo >= RR_RANGE_HZ[1]:
        return False, t_d
    trend = harmonic_design(s, 1.0, 0, 1)
    detr = r - trend @ np.linalg.lstsq(trend, r, rcond=None)[0]
    total = float(np.sum(detr**2))
    if total <= 0:
        return False, t_d
    freqs = np.geomspace(f_lo, RR_RANGE_HZ[1], 60)
    rss = harmonic_fit(s, r, freqs, n_harmonics, 1)[1]
    k = int(np.argmin(rss))
    if k == 0 or k == freqs.size - 1:  # the best frequency at an end of the range: not (yet) a breath
        return False, t_d
    f = freqs[k]
    den = rss[k - 1] - 2 * rss[k] + rss[k + 1]
    if den > 0:  # parabolic refinement on the log-frequency grid
        off = 0.5 * (rss[k - 1] - rss[k + 1]) / den
        f = float(np.exp(np.log(f) + off * np.log(freqs[1] / freqs[0])))
    explained = 1.0 - harmonic_fit(s, r, f, n_harmonics, 1)[1] / total
    amp = np.sqrt(max(explained, 0.0) * total / r.shape[0])  # std of the harmonic part
    need = max(min_m, ratio * np.sqrt(max(c_var, 0.0)))
    present = explained >= min_explained and amp > (0.5 * need if on else need)
    return present, (1.0 / f if present else t_d)
