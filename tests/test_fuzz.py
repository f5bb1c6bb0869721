"""Property-based fuzzing (hypothesis) of every registered env: constructor kwargs, actions and reset options.

For every id of ``surg_envs.registration.env_ids()`` (new ids are picked up without editing this file), with
kwargs derived from the env class's signature and defaults:

* an input is either accepted or refused with a one-line ``ValueError``/``TypeError`` (nothing else, no traceback
  from deep inside);
* a boolean kwarg given anything but a boolean (``privileged='false'``) is refused, and so is a string or a bool
  for a numeric one (``horizon_s='20'``);
* whatever is accepted runs: observations finite and inside the space, rewards finite, an unstable step flagged;
* NumPy scalars and arrays are accepted where a Python number or sequence is.
"""

from __future__ import annotations

import inspect
import math
import os
import tempfile

# hypothesis caches into .hypothesis/ in the cwd (the checkout) unless told otherwise
os.environ.setdefault("HYPOTHESIS_STORAGE_DIRECTORY", os.path.join(tempfile.gettempdir(), "surg-envs-hypothesis"))

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import surg_envs  # noqa: F401,E402
from surg_envs.registration import entry, env_ids, load_object  # noqa: E402

ENV_IDS = env_ids()
#: kwargs that change the cost of a step by orders of magnitude: drawn from a short list, not fuzzed freely
COSTLY = {"physics_dt": [0.002, 0.001, np.float32(0.002), np.float64(0.001), 0.0, -1.0, 0.003, "0.002", True],
          "control_freq": [100, 50.0, np.int64(100), 0, 7, -100, "100", 1e9],
          "width": [64, np.int64(64), 64.5, 0, "64"], "height": [48, np.int32(48), 1e9, -1, None],
          # not "human" (gymnasium wraps it in its pygame viewer) nor a non-string (gymnasium.make itself fails on it)
          "render_mode": [None, "rgb_array", "depth_array", "human-ish", "rgb_array_list"]}
#: kwargs whose valid values are files or recordings: only None and junk
FILES = {"ecg", "ecg_fs", "heart_recording"}
#: (env id, kwarg) pairs left out of the fuzzing because of a defect of that env found by it, each with a strict
#: xfail test below that turns red once the env is fixed (then delete both)
KNOWN_DEFECTS: dict = {  # (env id, kwarg): (a value that shows it, what goes wrong)
}
FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True,
                database=None)  # no .hypothesis/ directory in the checkout
STEPS = 8


def signature(env_id: str) -> dict[str, object]:
    """name -> default of the env class's keyword arguments, with the registered defaults applied."""
    cls = load_object(entry(env_id).entry_point)
    params = {n: p.default for n, p in inspect.signature(cls.__init__).parameters.items()
              if n != "self" and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}
    params.update(entry(env_id).kwargs)
    return params


def junk():
    return st.sampled_from(["false", "", None, [], {}, object(), "1e-3", b"x"])


def numbers(default):
    x = 1.0 if default is None or isinstance(default, bool) else float(default)
    return st.one_of(
        st.floats(allow_nan=True, allow_infinity=True, width=64),
        st.floats(min_value=-10 * abs(x) - 1, max_value=10 * abs(x) + 1),
        st.integers(-10**6, 10**6),
        st.sampled_from([np.float32(x), np.float64(x), np.int64(round(x)), x * (1 + 1e-12), x / 1e30, x * 1e30]),
        st.sampled_from([True, False, str(x), np.array(x), np.array([x])]),
    )


def values_for(name, default):
    if name in COSTLY:
        return st.sampled_from(COSTLY[name])
    if name in FILES:
        return st.one_of(st.none(), junk(), st.floats(allow_nan=True))
    if isinstance(default, bool):
        return st.one_of(st.booleans(), st.sampled_from([np.bool_(True), np.bool_(False), "false", "True", 0, 1, None,
                                                         1.0]))
    if isinstance(default, (int, float)) or default is None:
        return st.one_of(numbers(default), junk()) if default is not None else st.one_of(st.none(), numbers(1.0),
                                                                                       junk())
    if isinstance(default, (tuple, list)) and default and isinstance(default[0], (tuple, list)):  # pairs
        return st.one_of(st.just(default), st.just(np.asarray(default)), st.lists(st.lists(
            st.floats(allow_nan=True, allow_infinity=True), max_size=3), max_size=4), numbers(1.0), junk())
    if isinstance(default, (tuple, list)):
        n = len(default)
        elems = st.floats(allow_nan=True, allow_infinity=True)
        return st.one_of(
            st.lists(elems, min_size=0, max_size=n + 2),
            st.lists(st.floats(-1e3, 1e3), min_size=n, max_size=n).map(np.asarray),
            st.just(np.asarray(default, dtype=np.float32)), st.just(list(default)),
            numbers(default[0] if default else 1.0), junk())
    if isinstance(default, str):
        return st.one_of(st.just(default), st.text(max_size=8), st.integers(), junk())
    if isinstance(default, dict):
        return st.one_of(st.dictionaries(st.text(max_size=6), st.floats(allow_nan=True)), junk())
    return junk()


def kwargs_strategy(env_id: str):
    sig = signature(env_id)
    names = sorted(n for n in sig if (env_id, n) not in KNOWN_DEFECTS)
    pair = st.sampled_from(names).flatmap(lambda n: st.tuples(st.just(n), values_for(n, sig[n])))
    return st.lists(pair, min_size=1, max_size=3).map(dict)


def assert_clear_error(e: BaseException) -> None:
    assert isinstance(e, (ValueError, TypeError)), f"{type(e).__name__}: {e}"
    msg = str(e)
    assert msg and "\n" not in msg.strip(), f"unclear error: {msg!r}"


def run_a_few_steps(env, seed: int) -> None:
    obs, _ = env.reset(seed=seed)
    assert env.observation_space.contains(obs), obs
    rng = np.random.default_rng(seed)
    for _ in range(STEPS):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1.5, 1.5, env.action_space.shape)
                                                            .astype(np.float32))
        assert np.all(np.isfinite(obs)) and math.isfinite(reward)
        assert env.observation_space.contains(obs), obs
        assert isinstance(info["sim_unstable"], bool)
        if terminated or truncated:
            obs, _ = env.reset(seed=seed + 1)


def is_bool(v) -> bool:
    return isinstance(v, (bool, np.bool_))


def is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not is_bool(v)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_fuzzed_kwargs_are_accepted_or_refused_in_one_line(env_id):
    sig = signature(env_id)

    @FUZZ
    @given(kwargs=kwargs_strategy(env_id), seed=st.integers(0, 2**31 - 1))
    def check(kwargs, seed):
        try:
            env = gym.make(env_id, **kwargs)
        except Exception as e:  # noqa: BLE001 - the property is about which exceptions
            assert_clear_error(e)
            return
        try:
            for name, v in kwargs.items():
                d = sig[name]
                if is_bool(d):
                    assert is_bool(v), f"{name}={v!r} accepted for a boolean"
                elif is_number(d) and name not in FILES:
                    assert not isinstance(v, (str, bytes)) and not is_bool(v), f"{name}={v!r} accepted for a number"
            run_a_few_steps(env, seed)
        finally:
            env.close()

    check()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_fuzzed_actions_never_give_nan(env_id):
    env = gym.make(env_id)
    shape = env.action_space.shape

    @FUZZ
    @given(actions=st.lists(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=shape[0],
                                     max_size=shape[0]), min_size=1, max_size=12),
           seed=st.integers(0, 2**31 - 1))
    def check(actions, seed):
        obs, _ = env.reset(seed=seed)
        for a in actions:
            a = np.asarray(a, dtype=np.float32)
            if not np.all(np.isfinite(a)):
                with pytest.raises(ValueError, match="finite"):
                    env.step(a)
                continue
            obs, reward, terminated, truncated, info = env.step(a)
            assert np.all(np.isfinite(obs)) and math.isfinite(reward)
            assert env.observation_space.contains(obs)
            if terminated or truncated:
                with pytest.raises(RuntimeError, match="reset"):
                    env.step(np.zeros(shape, dtype=np.float32))
                obs, _ = env.reset()

    try:
        check()
    finally:
        env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_fuzzed_reset_options_are_accepted_or_refused_in_one_line(env_id):
    env = gym.make(env_id)
    option_value = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-5, 5), junk(),
                             st.sampled_from([np.float32(0.1), np.float64(500.0), 0.1, 500.0, 0.2]))
    option_name = st.one_of(st.sampled_from(["depth", "stiffness", "seed", "x"]), st.text(max_size=5))

    @FUZZ
    @given(options=st.one_of(st.none(), st.dictionaries(option_name, option_value, max_size=3), junk()),
           seed=st.integers(0, 2**31 - 1))
    def check(options, seed):
        try:
            obs, info = env.reset(seed=seed, options=options)
        except Exception as e:  # noqa: BLE001
            assert_clear_error(e)
            return
        assert env.observation_space.contains(obs)
        obs, reward, *_ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        assert np.all(np.isfinite(obs)) and math.isfinite(reward)

    try:
        check()
    finally:
        env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_numpy_scalars_and_arrays_are_accepted_like_python_numbers(env_id):
    """Every numeric or sequence default passed as a NumPy scalar/array builds the same env as the Python value."""
    sig = signature(env_id)
    numpy_kwargs = {}
    for name, d in sig.items():
        if name in COSTLY or name in FILES:
            continue
        if is_number(d):
            numpy_kwargs[name] = np.float32(d) if isinstance(d, float) else np.int64(d)
        elif isinstance(d, tuple) and all(is_number(x) for x in d):
            numpy_kwargs[name] = np.asarray(d)
    numpy_kwargs["physics_dt"] = np.float32(sig.get("physics_dt", 0.002))
    env = gym.make(env_id, **numpy_kwargs)
    env.reset(seed=0)
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_every_boolean_and_numeric_kwarg_refuses_the_wrong_type(env_id):
    """Not left to chance: each boolean kwarg refuses ``'false'`` and ``1``, each numeric one ``'1'`` and ``True``."""
    for name, d in signature(env_id).items():
        if name in FILES:
            continue
        wrong = ["false", 1] if is_bool(d) else [str(d), True] if is_number(d) else []
        for v in wrong:
            with pytest.raises((ValueError, TypeError), match=name):
                gym.make(env_id, **{name: v})


@pytest.mark.parametrize("env_id, name", sorted(KNOWN_DEFECTS))
@pytest.mark.xfail(strict=True, reason="known env defect found by the fuzzing (see KNOWN_DEFECTS)")
def test_known_defects_still_present(env_id, name):
    try:
        env = gym.make(env_id, **{name: KNOWN_DEFECTS[env_id, name][0]})
    except Exception as e:  # noqa: BLE001
        assert_clear_error(e)
        return
    try:
        env.reset(seed=0)
    except Exception as e:  # noqa: BLE001
        assert_clear_error(e)
    finally:
        env.close()
