"""Frozen ids behave exactly as recorded (see ``tests/golden.py``)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.golden import POLICIES, SEEDS, golden_path, rollout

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
        np.testing.assert_array_equal(have, want, err_msg=f"{env_id} {name} seed {seed}: {key} changed")
