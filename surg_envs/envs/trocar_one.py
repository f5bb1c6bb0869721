"""One-row forms of the trocar arm's per-step maths (``trocar_math.py``) on Python floats, for the single env.

The batched functions of :mod:`surg_envs.envs.trocar_math` take ``(N, ...)`` arrays so that the single env (``N = 1``)
and the native vector env share one definition; for one env, NumPy's per-call cost on arrays of one row dominates
(the arm block took ~240 us of a VesselClamping step). Each function here does the same IEEE operations in the same
order on floats (sums in the order NumPy adds these 3- and 6-term contractions on this build), so it returns the
batched function's row bit for bit; :func:`one_row_forms_exact` checks that once per process on random rows (NaN,
saturation and limit edge cases included), and where it fails :class:`~surg_envs.envs.trocar_arm.TrocarArm` calls
the batched functions with ``N = 1`` instead (slower, equally exact). ``tests/test_trocar_one.py`` guards both.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from surg_envs.envs import trocar_math as tm


def saturate_joint_velocity_one(qdot: list, limit: list) -> tuple[list, bool]:
    """:func:`trocar_math.saturate_joint_velocity` of one row: the joint velocities scaled down together by the
    largest ``|qdot_i| / limit_i`` when it exceeds 1 (a NaN ratio, as NumPy's ``max``, propagates and saturates
    nothing), and whether they were."""
    ratios = [abs(x) / lim for x, lim in zip(qdot, limit)]
    ratio = math.nan if any(r != r for r in ratios) else max(ratios)
    if ratio > 1.0:
        return [x / ratio for x in qdot], True
    return list(qdot), False


def ft_external_one(sensordata, f_adr: int, t_adr: int) -> list:
    """:meth:`TrocarPhysics.ft_external` without the weight (``compensate_gravity=False``): the negated flange
    force and torque sensor readings, the wrench of the environment on the instrument (sensor frame)."""
    f = sensordata[f_adr:f_adr + 3].tolist()
    t = sensordata[t_adr:t_adr + 3].tolist()
    return [-f[0], -f[1], -f[2], -t[0], -t[1], -t[2]]


def compensate_tool_weight_one(wrench: list, ft_xmat: list, weight: list, com: list, ft_pos: list) -> list:
    """:func:`trocar_math.compensate_tool_weight` of one wrench (a new list): ``ft_xmat`` the sensor frame's 9
    row-major entries, ``weight`` ``m g`` (world), ``com`` the instrument's centre of mass, ``ft_pos`` the sensor
    origin (world)."""
    r = ft_xmat
    w = [r[i] * weight[0] + r[3 + i] * weight[1] + r[6 + i] * weight[2] for i in range(3)]  # R^T (m g)
    d = [com[0] - ft_pos[0], com[1] - ft_pos[1], com[2] - ft_pos[2]]
    c = [r[i] * d[0] + r[3 + i] * d[1] + r[6 + i] * d[2] for i in range(3)]  # R^T (com - o_s)
    return [wrench[0] - w[0], wrench[1] - w[1], wrench[2] - w[2],
            wrench[3] - (c[1] * w[2] - c[2] * w[1]),
            wrench[4] - (c[2] * w[0] - c[0] * w[2]),
            wrench[5] - (c[0] * w[1] - c[1] * w[0])]


def ft_reading_one(ft: list, bias: list, std: list, noisy: bool, normals: list | None) -> list:
    """The F/T reading of :func:`trocar_math.write_ft_reading` for one env: ``ft + bias (+ normals * std)``."""
    if noisy:
        return [(f + b) + n * s for f, b, n, s in zip(ft, bias, normals, std)]
    return [f + b for f, b in zip(ft, bias)]


def termination_code_one(closure: float, closure_limit: float | None, lateral: float, hard_force_limit: float,
                         q: list, q_low: list, q_high: list, depth: float, depth_end: tuple[float, float],
                         abs_det: float, min_det: float) -> int:
    """:func:`trocar_math.termination_codes` of one env: the index into ``TERMINATION_REASONS`` of the first end
    condition that holds (0: none), with the batched comparisons' NaN behaviour."""
    if closure_limit is not None and not closure <= closure_limit:
        return 1
    if lateral > hard_force_limit:
        return 2
    if any(x < lo or x > hi for x, lo, hi in zip(q, q_low, q_high)):
        return 3
    if not (depth_end[0] <= depth and depth <= depth_end[1]):
        return 4
    if abs_det < min_det:
        return 5
    return 0


def action_rate_one(action: list, prev_action: list) -> float:
    """The ``action_rate`` term of :func:`trocar_math.arm_reward_terms` for one env: mean of ``(a_t - a_{t-1})^2``
    over the 6 components (summed in order, as NumPy's 6-term row dot does on this build)."""
    s = 0.0
    for a, b in zip(action, prev_action):
        d = a - b
        s += d * d
    return s / 6.0


def safety_cost_one(lateral: float, force_limit: float) -> float:
    """:func:`trocar_math.safety_cost` of one env."""
    return 1.0 if lateral > force_limit else 0.0


@functools.cache
def one_row_forms_exact() -> bool:
    """Whether every one-row form here equals its batched function of :mod:`trocar_math` bit for bit on this
    machine (256 random rows plus edge cases, once per process): the forms hard-code the order in which this NumPy
    build adds small contractions (matmul, row dots), which another build may change."""
    rng = np.random.default_rng(20261216)
    n = 256
    qdot = rng.normal(size=(n, 6)) * rng.choice([0.1, 1.0, 10.0], (n, 1))
    qdot[0, 2] = np.nan
    limit = rng.uniform(0.5, 2.0, 6)
    sat, flags = tm.saturate_joint_velocity(qdot, limit)
    wrench, xmat = rng.normal(size=(n, 6)) * 5.0, rng.normal(size=(n, 9))
    weight, com, ft_pos = rng.normal(size=3) * [0.1, 0.1, 5.0], rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    comp = tm.compensate_tool_weight(wrench.copy(), xmat.reshape(n, 3, 3), weight, com, ft_pos)
    bias, std, normals = rng.normal(size=6), rng.uniform(0.0, 0.1, 6), rng.normal(size=(n, 6))
    obs_sl = {"ft_force": slice(0, 3), "ft_torque": slice(3, 6)}
    reading = np.empty((n, 6))
    tm.write_ft_reading(reading, obs_sl, wrench, bias[None], std, True, normals)
    plain = np.empty((n, 6))
    tm.write_ft_reading(plain, obs_sl, wrench, bias[None], std, False, None)
    # termination inputs around every limit, NaNs included
    closure = rng.choice([0.0, 5e-4, 1e-3, 2e-3, np.nan], n)
    lateral = rng.choice([0.0, 19.0, 20.0, 21.0, np.nan], n)
    q_low, q_high = -np.ones(6), np.ones(6)
    q = rng.choice([-1.5, -1.0, 0.0, 1.0, 1.5, np.nan], (n, 6), p=[0.02, 0.05, 0.81, 0.05, 0.02, 0.05])
    depth = rng.choice([0.005, 0.01, 0.2, 0.39, 0.4, np.nan], n)
    det = rng.choice([0.0, 0.5, 1.0, 2.0, np.nan], n)
    codes = tm.termination_codes(closure, 1e-3, lateral, 20.0, q, q_low, q_high, depth, (0.01, 0.39), det, 1.0)
    codes_open = tm.termination_codes(closure, None, lateral, 20.0, q, q_low, q_high, depth, (0.01, 0.39), det, 1.0)
    action, prev = rng.uniform(-1, 1, (n, 6)), rng.uniform(-1, 1, (n, 6))
    _, rate = tm.arm_reward_terms(lateral, 5.0, action, prev)
    cost = tm.safety_cost(lateral, 20.0)
    lim, w_l = limit.tolist(), weight.tolist()
    for i in range(n):
        one, flag = saturate_joint_velocity_one(qdot[i].tolist(), lim)
        if not _same(one, sat[i]) or flag != bool(flags[i]):
            return False
        if not _same(compensate_tool_weight_one(wrench[i].tolist(), xmat[i].tolist(), w_l, com[i].tolist(),
                                                ft_pos[i].tolist()), comp[i]):
            return False
        if not (_same(ft_reading_one(wrench[i].tolist(), bias.tolist(), std.tolist(), True, normals[i].tolist()),
                      reading[i])
                and _same(ft_reading_one(wrench[i].tolist(), bias.tolist(), std.tolist(), False, None), plain[i])):
            return False
        args = (lateral[i], 20.0, q[i].tolist(), q_low.tolist(), q_high.tolist(), depth[i], (0.01, 0.39), det[i], 1.0)
        if (termination_code_one(closure[i], 1e-3, *args) != codes[i]
                or termination_code_one(closure[i], None, *args) != codes_open[i]):
            return False
        if action_rate_one(action[i].tolist(), prev[i].tolist()) != rate[i] \
                or safety_cost_one(float(lateral[i]), 20.0) != cost[i]:
            return False
    return True


def _same(values: list, row: np.ndarray) -> bool:
    """Bit-for-bit equality of a list of floats and an array row (NaN equals NaN)."""
    return np.array_equal(np.array(values, dtype=float), row, equal_nan=True)
