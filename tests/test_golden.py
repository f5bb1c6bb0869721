"""Frozen ids behave exactly as recorded (see ``tests/golden.py``)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.golden import (GOLDEN_ABS_FLOOR, GOLDEN_RANGE_TOL, GOLDEN_RTOL, POLICIES, SEEDS, golden_path,
                          rollout)

CASES = [(env_id, name, seed) for env_id, names in POLICIES.items() for name in names for seed in SEEDS]


def test_every_registered_id_has_goldens():
    from surg_envs.registration import env_ids

    assert sorted(POLICIES) == sorted(env_ids())
    for env_id in POLICIES:
        assert golden_path(env_id).exists(), f"no golden rollouts for {env_id}: python -m tests.golden {env_id}"


@pytest.mark.parametrize("env_id,name,seed", CASES)
def test_rollout_matches_golden(env_id, name, seed):
    with np.load(golden_path(env_id)) as data:
        prefix = f"{name}/{seed}/"
        expected = {k[len(prefix):]: data[k] for k in data.files if k.startswith(prefix)}
    got = rollout(env_id, name, seed)
    missing = sorted(set(expected) - set(got))
    assert not missing, f"recorded entries disappeared: {missing}"
    for key, want in expected.items():
        have = got[key]
        if key.startswith("info."):
            # an info key may be added later (e.g. at reset, where it was absent, recorded as NaN): compare
            # where it was recorded
            recorded = ~np.isnan(want)
            assert have.shape == want.shape, f"{env_id} {name} seed {seed}: {key} has another length"
            have, want = have[recorded], want[recorded]
        assert_same(have, want, key, msg=f"{env_id} {name} seed {seed}: {key} changed")


def assert_same(have, want, key, *, msg):
    """Flags exactly; numbers to the golden tolerance (see ``tests/golden.py``)."""
    if key in ("terminated", "truncated") or want.dtype == bool:
        np.testing.assert_array_equal(have, want, err_msg=msg)
        return
    want = want.astype(float)
    scale = float(np.max(np.abs(want))) if want.size else 0.0
    atol = GOLDEN_RANGE_TOL * scale + GOLDEN_ABS_FLOOR.get(key, 1e-12)
    np.testing.assert_allclose(have, want, rtol=GOLDEN_RTOL, atol=atol, err_msg=msg)


def test_golden_tolerance_catches_a_behaviour_change():
    """The tolerance still fails on a real change: a 0.1 % change of one reward, or a flipped flag."""
    with np.load(golden_path("SurgEnvs/TrocarTeleop-v1")) as data:
        reward = data["hybrid_ls/0/reward"].astype(float)
        flags = data["hybrid_ls/0/terminated"]
    assert_same(reward.copy(), reward, "reward", msg="")
    changed = reward.copy()
    changed[np.argmax(np.abs(reward))] *= 1.001
    with pytest.raises(AssertionError):
        assert_same(changed, reward, "reward", msg="")
    flipped = flags.copy()
    flipped[0] = not flipped[0]
    with pytest.raises(AssertionError):
        assert_same(flipped, flags, "terminated", msg="")
