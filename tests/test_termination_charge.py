"""The early-termination charge of the trocar task envs (SurgEnvs/VesselClamping-v2, SurgEnvs/CleaningSuction-v2).

On v1 every per-step reward is (mostly) a penalty and a safety limit ends the episode uncharged, so crashing early
paid. v2 charges a failing termination the worst non-terminating step's cost for every step left to the horizon
(``surg_envs/tasks/reward_terms.py: TerminationCharge``). Short horizons keep the episodes fast; the push
(full ``omega_y``) reaches the 20 N lateral limit within ~1.5 s on both envs."""

import math

import numpy as np
import pytest

from surg_envs.tasks.reward_terms import remaining_steps

CLAMPING = ("SurgEnvs/VesselClamping-v1", "SurgEnvs/VesselClamping-v2")
SUCTION = ("SurgEnvs/CleaningSuction-v1", "SurgEnvs/CleaningSuction-v2")
V2 = (CLAMPING[1], SUCTION[1])
PUSH = np.array([0, 0, 0, 0, 1, 0, 0], dtype=np.float32)  # full omega_y: the shaft levers against the trocar
ZERO = np.zeros(7, dtype=np.float32)
HORIZON_S = 3.0


def _episode(make, env_id, action, seed=0, **kwargs):
    """One episode holding ``action``: (return, rewards, per-step reward terms, last info, env)."""
    env = make(env_id, horizon_s=HORIZON_S, **kwargs)
    env.reset(seed=seed)
    rewards, terms = [], []
    while True:
        _, r, terminated, truncated, info = env.step(action)
        rewards.append(r)
        terms.append(info["reward_terms"])
        if terminated or truncated:
            return sum(rewards), rewards, terms, info, env


@pytest.mark.parametrize("env_id", V2)
def test_v2_crash_costs_more_than_holding_still_to_the_horizon(make, env_id):
    crash, _, terms, info, env = _episode(make, env_id, PUSH)
    assert info["termination_reason"] == "lateral_force_limit"
    u = env.unwrapped
    steps_left = u.max_episode_steps - len(terms)
    assert steps_left > 50
    # the charge: the per-step charge times the steps left, on the terminating step only
    assert terms[-1]["termination"] == pytest.approx(u.termination.per_step * steps_left)
    assert all(t["termination"] == 0.0 for t in terms[:-1])
    assert info["reward_weights"]["termination"] == -1.0
    still, _, still_terms, still_info, _ = _episode(make, env_id, ZERO)
    assert still_info["termination_reason"] == "horizon"
    assert all(t["termination"] == 0.0 for t in still_terms)  # no charge on the horizon's truncation
    assert crash < still


@pytest.mark.parametrize("v1, v2", (CLAMPING, SUCTION))
def test_v1_has_no_charge_and_v2_is_v1_plus_the_charge(make, v1, v2):
    r1, rewards1, terms1, info1, env1 = _episode(make, v1, PUSH)
    # CleaningSuction-v2 also has the dirt penalty (tested below): switched off here
    r2, rewards2, terms2, info2, env2 = _episode(make, v2, PUSH, **({"dirt_penalty": False} if v2 == SUCTION[1]
                                                                     else {}))
    assert env1.unwrapped.termination is None
    assert all("termination" not in t for t in terms1) and "termination" not in info1["reward_weights"]
    assert len(rewards1) == len(rewards2) and info1["termination_reason"] == info2["termination_reason"]
    assert rewards2[:-1] == rewards1[:-1]  # bit for bit before the crash
    assert rewards2[-1] == pytest.approx(rewards1[-1] - terms2[-1]["termination"], rel=1e-12)
    assert {k: v for k, v in terms2[-1].items() if k != "termination"} == terms1[-1]
    assert r2 < r1 - 1000.0


@pytest.mark.parametrize("env_id", V2)
def test_termination_charge_steps_caps_the_charge(make, env_id):
    _, _, terms, _, env = _episode(make, env_id, PUSH, termination_charge_steps=7)
    u = env.unwrapped
    assert u.max_episode_steps - len(terms) > 7
    assert terms[-1]["termination"] == pytest.approx(7 * u.termination.per_step)
    assert u.termination.steps(HORIZON_S - 2 * u.control_dt) == 2.0  # fewer steps left than the cap: those


def test_per_step_charge_is_the_worst_step_from_the_envs_own_weights_and_limits(make):
    """Clamping: 0.2 * 25 (features) + 0.5 (visibility) + (20 / 5)^2 (lateral) + (10 / 2)^2 (tissue) + 0.05 * 4
    (action rate) = 46.7; suction: 0.05 * 12 (residual, 600 mL x 0.02 s) + 0.2 * 600 (spill) + 25 + 1 + 0.01 + 16 +
    0.2 + 0.1 (dirty) = 162.91. It follows the weights and the limits."""
    assert make(V2[0]).unwrapped.termination.per_step == pytest.approx(46.7)
    assert make(V2[1]).unwrapped.termination.per_step == pytest.approx(162.91)  # 162.81 + 0.1 of the dirt term
    u = make(V2[0], reward_weights={"features": -0.4, "clamp": 5.0}, hard_force_limit=10.0).unwrapped
    assert u.termination.per_step == pytest.approx(46.7 + 5.0 - 12.0)  # positive weights add nothing
    u = make(V2[0], reward_weights={"clamp": -1.0}).unwrapped  # a term turned into a penalty counts at its cap
    assert u.termination.per_step == pytest.approx(47.7)
    assert make(V2[1], horizon_s=30.0).unwrapped.termination.per_step == pytest.approx(162.91 - 0.54 - 108.0)


@pytest.mark.parametrize("env_id", V2)
def test_per_step_charge_bounds_every_non_terminating_step(make, env_id):
    """No step of a random episode that stays inside the limits costs more than the per-step charge."""
    env = make(env_id, horizon_s=HORIZON_S)
    env.reset(seed=3)
    env.action_space.seed(3)
    per_step = env.unwrapped.termination.per_step
    worst = 0.0
    while True:
        _, r, terminated, truncated, info = env.step(env.action_space.sample())
        if terminated or truncated:
            break
        worst = min(worst, r)
    assert -worst <= per_step


def test_suction_finishing_is_not_charged_but_an_unstable_step_is(make):
    env = make(V2[1], horizon_s=HORIZON_S)
    env.reset(seed=0)
    for _ in range(10):
        _, _, _, _, info = env.step(ZERO)
    u = env.unwrapped
    u._just_finished = True  # the step that finished the task (the "finished" termination) is a success
    assert u._reward_terms(dict(info), True)["termination"] == 0.0
    # an unstable simulation ends the episode like a failure and is charged for the steps left
    _, r, terminated, truncated, info = u._unstable_step("test")
    left = float(remaining_steps(HORIZON_S, u.data.time, u.control_dt))
    assert truncated and not terminated and left > 100
    assert info["reward_terms"]["termination"] == pytest.approx(u.termination.per_step * left)
    assert r < -u.termination.per_step * left + 1.0


@pytest.mark.parametrize("env_id", CLAMPING + SUCTION)
@pytest.mark.parametrize("kwargs, match", (
    ({"termination_charge_steps": -1}, "termination_charge_steps"),
    ({"termination_charge_steps": 2.5}, "termination_charge_steps"),
    ({"termination_charge": "yes"}, "termination_charge"),
))
def test_bad_charge_arguments_are_one_line_errors(make, env_id, kwargs, match):
    with pytest.raises(ValueError, match=match) as e:
        make(env_id, **kwargs)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("env_id", (CLAMPING[0], SUCTION[0]))
def test_charge_steps_without_the_charge_is_an_error(make, env_id):
    with pytest.raises(ValueError, match="termination_charge_steps=100 needs termination_charge=True"):
        make(env_id, termination_charge_steps=100)
    with pytest.raises(ValueError, match="unknown term 'termination'"):
        make(env_id, reward_weights={"termination": -1.0})


def test_remaining_steps_is_shared_with_the_heart():
    from surg_envs.envs import heart_math

    assert heart_math.remaining_steps is remaining_steps
    assert remaining_steps(1.0, 0.25, 0.01) == 75.0 and remaining_steps(1.0, 2.0, 0.01) == 0.0
    assert math.isclose(float(remaining_steps(150.0, 0.0, 0.01)), 15000.0)


def test_suction_v2_charges_the_dirt_left_so_holding_still_no_longer_pays(make):
    """CleaningSuction-v2's ``dirty`` term (weight -0.1) is ``1 - coverage`` every step: holding still costs 0.11
    per step (0.01 of ``time``) against v1's 0.01, so over the 300 s horizon -1,650 against the paper controller's
    ~-600 (v1: holding still -150 out-scored the controller's -456)."""
    from surg_envs.envs.cleaning_suction import DIRT_WEIGHT

    r1, rewards1, terms1, info1, _ = _episode(make, SUCTION[0], ZERO)
    r2, rewards2, terms2, info2, env2 = _episode(make, SUCTION[1], ZERO)
    assert DIRT_WEIGHT == -0.1 and info2["reward_weights"]["dirty"] == DIRT_WEIGHT
    assert "dirty" not in info1["reward_weights"] and all("dirty" not in t for t in terms1)
    assert info2["coverage"] == 0.0 and all(t["dirty"] == 1.0 for t in terms2)
    n = len(rewards2)
    assert n == len(rewards1) == env2.unwrapped.max_episode_steps
    assert r2 == pytest.approx(r1 + DIRT_WEIGHT * n, rel=1e-9)
    assert r2 == pytest.approx(-0.11 * n, rel=1e-3)
    # the term counts in the per-step charge at its cap; off with dirt_penalty=False; a bad value is named
    assert env2.unwrapped.termination.per_step == pytest.approx(
        make(SUCTION[1], dirt_penalty=False, horizon_s=HORIZON_S).unwrapped.termination.per_step + 0.1)
    with pytest.raises(ValueError, match="dirt_penalty"):
        make(SUCTION[1], dirt_penalty="yes")
