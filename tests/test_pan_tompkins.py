"""Pan-Tompkins R-peak detection on synthetic ECGs with known R times (surg_envs.physiology.pan_tompkins)."""

import numpy as np
import pytest

from surg_envs.physiology.pan_tompkins import (apply_rr_limits, classify_premature, detect_r_peaks_pt,
                                               detector_latency_s, pan_tompkins)
from surg_envs.physiology.synthetic_signals import synthesize_realistic_ecg

MATCH_S = 0.075
FS_LIST = (250, 360, 500, 1000)
CONDITIONS = {
    "baseline_wander": dict(wander_mv=1.0),
    "white_noise": dict(noise_std_mv=0.08),
    "muscle_artefact": dict(emg_rms_mv=0.15, emg_bursts_per_min=12),
    "inverted_lead": dict(inverted=True, wander_mv=0.5),
    "premature_beats": dict(pvc_prob=0.2, wander_mv=0.5),
    "microvolt_fast": dict(units="uV", heart_rate_bpm=140, wander_mv=0.5),
    "slow_with_pvcs": dict(heart_rate_bpm=45, pvc_prob=0.15, noise_std_mv=0.04),
    "everything": dict(pvc_prob=0.15, wander_mv=1.0, noise_std_mv=0.05, emg_rms_mv=0.1, inverted=True),
}


def match(true_t, det_t, tol=MATCH_S):
    """One-to-one greedy matching within +-tol: (true positives, false negatives, false positives)."""
    used = np.zeros(det_t.size, bool)
    tp = 0
    for t in true_t:
        cost = np.abs(det_t - t) + used * 1e9
        k = int(np.argmin(cost)) if det_t.size else -1
        if k >= 0 and cost[k] <= tol:
            used[k] = True
            tp += 1
    return tp, true_t.size - tp, det_t.size - tp


@pytest.mark.parametrize("fs", FS_LIST)
@pytest.mark.parametrize("condition", sorted(CONDITIONS))
def test_sensitivity_and_positive_predictivity(condition, fs):
    tp = fn = fp = 0
    for seed in range(3):
        e = synthesize_realistic_ecg(np.random.default_rng(seed), duration_s=40.0, fs=fs, **CONDITIONS[condition])
        r = detect_r_peaks_pt(e.samples, fs)
        a, b, c = match(e.r_times, r / fs)
        tp, fn, fp = tp + a, fn + b, fp + c
    se, ppv = tp / (tp + fn), tp / (tp + fp)
    assert se >= 0.99 and ppv >= 0.99, f"{condition} at {fs} Hz: Se {se:.4f}, PPV {ppv:.4f}"


def test_r_peaks_are_located_on_the_r_wave_for_normal_and_premature_beats():
    e = synthesize_realistic_ecg(np.random.default_rng(1), duration_s=40.0, fs=500, pvc_prob=0.2, wander_mv=1.0)
    r = detect_r_peaks_pt(e.samples, 500) / 500
    err = np.array([np.min(np.abs(r - t)) for t in e.r_times])
    assert np.percentile(err[~e.is_pvc], 95) < 0.006 and err[e.is_pvc].max() < 0.010


def test_polarity_agnostic_and_scale_invariant():
    e = synthesize_realistic_ecg(np.random.default_rng(4), duration_s=30.0, fs=360, pvc_prob=0.1, wander_mv=0.5)
    up = pan_tompkins(e.samples, 360)
    down = pan_tompkins(-e.samples, 360)
    micro = pan_tompkins(1000.0 * e.samples, 360)
    np.testing.assert_array_equal(up.r_peaks, down.r_peaks)
    np.testing.assert_array_equal(up.r_peaks, micro.r_peaks)
    assert np.mean(up.polarity > 0) > 0.8 and np.mean(down.polarity < 0) > 0.8


@pytest.mark.parametrize("fs", (250, 1000))
def test_search_back_recovers_weak_beats(fs):
    e = synthesize_realistic_ecg(np.random.default_rng(2), duration_s=40.0, fs=fs, noise_std_mv=0.01)
    t = np.arange(e.samples.size) / fs
    weak = e.r_times[5::6]
    gain = np.ones_like(t)
    for tr in weak:  # every sixth beat at 45 % amplitude: under THRESHOLD1, above THRESHOLD2
        gain -= 0.55 * np.exp(-0.5 * ((t - tr) / 0.12) ** 4)
    x = e.samples * gain
    with_sb = pan_tompkins(x, fs)
    without = pan_tompkins(x, fs, searchback=False)
    assert match(weak, with_sb.r_peaks / fs)[1] == 0
    sb_times = with_sb.r_peaks[with_sb.searchback] / fs
    assert sb_times.size >= weak.size - 2 and match(sb_times, weak)[1] == 0  # search-back found (only) weak beats
    assert match(e.r_times, with_sb.r_peaks / fs)[2] == 0
    assert match(weak, without.r_peaks / fs)[0] <= 1  # the first pass alone misses them


@pytest.mark.parametrize("fs", (250, 1000))
def test_t_wave_discrimination_rejects_tall_t_waves(fs):
    e = synthesize_realistic_ecg(np.random.default_rng(3), duration_s=40.0, fs=fs, heart_rate_bpm=60)
    t = np.arange(e.samples.size) / fs
    x = e.samples.copy()
    for tr in e.r_times:  # hyperacute T waves: 1.2 mV, sigma 45 ms, 270 ms after R
        x += 1.2 * np.exp(-0.5 * ((t - tr - 0.27) / 0.045) ** 2)
    _, fn, fp = match(e.r_times, detect_r_peaks_pt(x, fs) / fs)
    assert fn == 0 and fp == 0
    _, _, fp_off = match(e.r_times, pan_tompkins(x, fs, t_wave_check=False).r_peaks / fs)
    assert fp_off > 0.5 * e.r_times.size


def test_refractory_period_keeps_one_detection_per_complex():
    e = synthesize_realistic_ecg(np.random.default_rng(5), duration_s=30.0, fs=1000, pvc_prob=0.2, noise_std_mv=0.05)
    r = detect_r_peaks_pt(e.samples, 1000)
    assert np.diff(r).min() > 0.2 * 1000


@pytest.mark.parametrize("fs", (250, 1000))
def test_a_notched_complex_is_one_beat(fs):
    """An R' as steep as the R, 160 ms later (a notched, bundle-branch-block-like complex): the T-wave check
    does not reject it (same slope), only the 200 ms refractory period does."""
    e = synthesize_realistic_ecg(np.random.default_rng(7), duration_s=30.0, fs=fs, heart_rate_bpm=60)
    t = np.arange(e.samples.size) / fs
    x = e.samples.copy()
    for tr in e.r_times:
        x += 0.9 * np.exp(-0.5 * ((t - tr - 0.16) / 0.008) ** 2)
    assert match(e.r_times, detect_r_peaks_pt(x, fs) / fs)[1:] == (0, 0)


def test_latency_is_documented_and_similar_at_every_rate():
    lat = [detector_latency_s(fs) for fs in (100, 250, 360, 500, 1000, 2000)]
    assert all(0.15 < v < 0.25 for v in lat) and max(lat) - min(lat) < 0.03
    assert pan_tompkins(synthesize_realistic_ecg(np.random.default_rng(0), 10.0, 360).samples, 360).latency_s == lat[2]


def test_premature_beats_are_flagged_from_detections():
    e = synthesize_realistic_ecg(np.random.default_rng(6), duration_s=120.0, fs=360, pvc_prob=0.15, wander_mv=0.5)
    r = detect_r_peaks_pt(e.samples, 360) / 360
    assert r.size == e.r_times.size
    flags = classify_premature(r)
    assert e.is_pvc[2:].sum() >= 10
    np.testing.assert_array_equal(flags[2:], e.is_pvc[2:])  # the compensatory pauses are not flagged
    assert not classify_premature(synthesize_realistic_ecg(np.random.default_rng(6), 60.0, 360).r_times).any()


def test_rr_limits_drop_spurious_and_flag_gaps():
    t = np.array([0.0, 0.8, 0.9, 1.6, 2.4, 6.0, 6.8])
    kept, gap = apply_rr_limits(t)
    np.testing.assert_allclose(kept, [0.0, 0.8, 1.6, 2.4, 6.0, 6.8])
    np.testing.assert_array_equal(gap, [False, False, False, False, True, False])
    with pytest.raises(ValueError, match="rr_min_s < rr_max_s"):
        apply_rr_limits(t, 3.0, 0.25)


def _one_line(excinfo):
    return "\n" not in str(excinfo.value)


@pytest.mark.parametrize("fs, msg", [(50, "fs must be in"), (5000, "fs must be in"), (float("nan"), "fs must be in"),
                                     ("fast", "fs must be a number")])
def test_bad_sampling_rate(fs, msg):
    with pytest.raises(ValueError, match=msg) as ei:
        detect_r_peaks_pt(np.zeros(5000), fs)
    assert _one_line(ei) and "2000" in str(ei.value)


def test_bad_samples():
    x = synthesize_realistic_ecg(np.random.default_rng(0), 10.0, 360).samples
    bad = x.copy()
    bad[100] = np.nan
    with pytest.raises(ValueError, match=r"ecg must contain only finite samples.*sample 100") as ei:
        detect_r_peaks_pt(bad, 360)
    assert _one_line(ei)
    with pytest.raises(ValueError, match=r"ecg must be at least 2 s long"):
        detect_r_peaks_pt(x[:360], 360)
    with pytest.raises(ValueError, match=r"1-D"):
        detect_r_peaks_pt(x.reshape(2, -1), 360)


@pytest.mark.parametrize("kind", ["white", "random_walk", "flat"])
def test_noise_only_has_no_detectable_beats(kind):
    rng = np.random.default_rng(11)
    x = {"white": rng.standard_normal(30 * 500), "random_walk": np.cumsum(rng.standard_normal(30 * 500)),
         "flat": np.full(30 * 500, 0.3)}[kind]
    with pytest.raises(ValueError, match=r"^ECG .*: no detectable beats") as ei:
        detect_r_peaks_pt(x, 500)
    assert _one_line(ei)
