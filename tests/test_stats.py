"""agents/stats.py: rliable IQM and CIs, normalisation against the reference controllers, optimality gap,
probability of improvement, learning-curve bands, and their markdown."""

import numpy as np
import pytest

pytest.importorskip("rliable")

from agents.stats import benchmark_statistics, curve_band, interval, markdown, normalized  # noqa: E402

ENV = "SurgEnvs/TrocarTeleop-v1"


def _runs(returns, force=None):
    rng = np.random.default_rng(0)
    runs = []
    for i, r in enumerate(returns):
        steps = np.arange(1, 41) * 100
        curve = r * (1 - np.exp(-steps / 1000)) + rng.normal(0, 1, steps.size)
        agg = {"episode_return": {"mean": r}}
        if force is not None:
            agg["rms_lateral_force_N"] = {"mean": force[i]}
        runs.append({"seed": i, "aggregate": agg,
                     "curve": {"steps": steps.tolist(), "episode_return": curve.tolist()}})
    return runs


def _results(agent_returns, ref=100.0, zero=20.0, other=60.0):
    ref_row = lambda r: {"aggregate": {"episode_return": {"mean": r}}}  # noqa: E731
    return {"envs": {ENV: {"reference": {"zero": ref_row(zero), "hybrid_ls": ref_row(ref),
                                         "hybrid_constant": ref_row(other)},
                           "agents": {"ppo": {"runs": _runs(agent_returns, force=[0.1, 0.2, 0.3, 0.4, 10.0])}}}}}


def test_interval_is_the_interquartile_mean_with_a_bootstrap_ci():
    x = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 100.0])
    d = interval(x)
    assert d["value"] == pytest.approx(np.mean([2.0, 3.0, 4.0, 5.0]))  # the middle half: outlier ignored
    assert d["ci"][0] < d["value"] < d["ci"][1] and d["n_runs"] == 8
    assert interval(x) == d  # reproducible (fixed random state)
    assert interval(x, "mean")["value"] == pytest.approx(x.mean())
    # optimality gap below the threshold 1
    assert interval(np.array([0.5, 1.5, 2.0]), "optimality_gap")["value"] == pytest.approx(0.5 / 3)


def test_normalisation_and_comparison_against_each_reference():
    np.testing.assert_allclose(normalized([20.0, 100.0, 140.0], 100.0, 20.0), [0.0, 1.0, 1.5])
    assert normalized([1.0], 5.0, 5.0) is None
    # a reference below holding still gives no scale (it would flip: a worse-than-zero agent would score above 1)
    assert normalized([-2904.0], -456.0, -150.0) is None
    better = benchmark_statistics(_results([110, 120, 130, 140, 150]), {ENV: ["hybrid_constant", "hybrid_ls"]},
                                  {ENV: "hybrid_ls"}, {ENV: ("episode_return", "rms_lateral_force_N")}, reps=200)
    row = better["envs"][ENV]["ppo"]
    assert row["n_seeds"] == 5
    assert row["metrics"]["episode_return"]["value"] == pytest.approx(130.0)
    assert row["metrics"]["rms_lateral_force_N"]["value"] == pytest.approx(0.3)  # the 10 N outlier is trimmed
    ls = row["vs_reference"]["hybrid_ls"]
    assert ls["probability_of_improvement"]["value"] == 1.0 and ls["optimality_gap"]["value"] == 0.0
    assert ls["normalized_iqm"]["value"] == pytest.approx((130 - 20) / 80)
    worse = benchmark_statistics(_results([30, 40, 50, 60, 110]), {ENV: ["hybrid_ls"]}, {ENV: "hybrid_ls"},
                                 {ENV: ("episode_return",)}, reps=200)
    ls = worse["envs"][ENV]["ppo"]["vs_reference"]["hybrid_ls"]
    assert ls["probability_of_improvement"]["value"] == pytest.approx(0.2)  # 1 seed of 5 beats it
    s = (np.array([30, 40, 50, 60, 110]) - 20) / 80
    assert ls["optimality_gap"]["value"] == pytest.approx(np.mean(np.maximum(1 - s, 0)))
    agg = worse["aggregate"]["ppo"]
    assert agg["envs"] == [ENV] and agg["optimality_gap"]["value"] == pytest.approx(ls["optimality_gap"]["value"])
    text = markdown(worse)
    assert "| ppo | hybrid_ls |" in text and "0.2 [" in text and "Across envs" in text


def test_a_reference_below_holding_still_gets_no_normalised_score():
    """CleaningSuction-v1's reward ranks holding still (-150) above the paper controller (-456): a normalised return
    against it would flip the scale (an agent at -2904 would come out at 9.0); only P(improvement) is reported."""
    st = benchmark_statistics(_results([-2904, -1644, -1000, -500, -300], ref=-456.0, zero=-150.0),
                              {ENV: ["hybrid_ls"]}, {ENV: "hybrid_ls"}, {ENV: ("episode_return",)}, reps=200)
    ls = st["envs"][ENV]["ppo"]["vs_reference"]["hybrid_ls"]
    assert "normalized_iqm" not in ls and "optimality_gap" not in ls
    assert "below holding still" in ls["not_normalised"]
    assert ls["probability_of_improvement"]["value"] == pytest.approx(0.2)  # -300 beats -456
    assert "ppo" not in st["aggregate"]
    assert "| ppo | hybrid_ls | - (R_ref < R_zero" in markdown(st)


def test_curve_band_follows_the_seeds():
    runs = _runs([100, 110, 120, 130, 1000])
    band = curve_band(runs)
    assert band["n_seeds"] == 5 and len(band["steps"]) == 50
    low, mid, high = (np.array(band[k]) for k in ("low", "iqm", "high"))
    assert np.all(low <= mid + 1e-9) and np.all(mid <= high + 1e-9)
    assert mid[0] < 50 < 100 < mid[-1] < 130  # rises as the runs do; the IQM ignores the 1000 outlier seed
    assert curve_band(runs[:1]) is None
