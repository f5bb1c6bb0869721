"""``surg-envs bench``: throughput of every registered env, against Gymnasium's Reacher-v5 and its own raw physics,
vectorised throughput, rendering speed and the per-call cost of every reference policy's ``act()``.

Every figure is measured in this run, on this machine, and reported as min/median/max over repeats. Targets
(issue 7, for the 2-core CPU class this project runs on) are printed next to the numbers, never asserted.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import time
from collections.abc import Callable

import gymnasium as gym
import mujoco
import numpy as np

from baselines import registry
from baselines.heart.motion_estimation import RecursiveMotionEstimator, fit_batch
from surg_envs.results import machine_info, package_versions, write_json
from surg_envs.registration import env_ids

TARGETS = {"steps_per_s": 5000.0, "sim_s_per_wall_s": 100.0, "overhead_factor": 1.5, "fps_84": 200.0,
           "act_us": 100.0}


def _stats(values: list[float]) -> dict[str, float]:
    return {"min": float(min(values)), "median": float(statistics.median(values)), "max": float(max(values))}


def _repeat(fn: Callable[[], float], repeats: int) -> dict[str, float]:
    return _stats([fn() for _ in range(repeats)])


def env_step_rates(env, n: int, seed: int = 0) -> tuple[float, float]:
    """``(steps per wall-clock second, steps per CPU second of this process)`` with random actions (sampled up
    front), resets included when episodes end. On a shared machine the CPU figure is the steadier of the two."""
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(min(n, 1000))]
    env.reset(seed=seed)
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(n):
        _, _, term, trunc, _ = env.step(actions[i % len(actions)])
        if term or trunc:
            env.reset()
    return n / (time.perf_counter() - t0), n / max(time.process_time() - c0, 1e-9)


def env_step_rate(env, n: int, seed: int = 0) -> float:
    """Steps per second with random actions (sampled up front), resets included when episodes end."""
    return env_step_rates(env, n, seed)[0]


def reset_time_ms(env, n: int) -> float:
    t0 = time.perf_counter()
    for i in range(n):
        env.reset(seed=i)
    return (time.perf_counter() - t0) / n * 1e3


def raw_physics_rates(env, n: int) -> tuple[float, float]:
    """``(wall, CPU)`` control steps per second of the env's own MuJoCo model, stepped the same number of physics
    steps per control step with no Python env logic (the bound the env's Python side is measured against)."""
    u = env.unwrapped
    env.reset(seed=0)
    model = u.model
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:], data.act[:] = u.data.qpos, u.data.qvel, u.data.act
    mujoco.mj_forward(model, data)
    nstep = u.n_substeps
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        mujoco.mj_step(model, data, nstep=nstep)
    return n / (time.perf_counter() - t0), n / max(time.process_time() - c0, 1e-9)


def raw_physics_rate(env, n: int) -> float:
    """Control steps per second of the env's own MuJoCo model, stepped the same number of physics steps per control
    step with no Python env logic (the bound the env's Python side is measured against)."""
    return raw_physics_rates(env, n)[0]


def physics_share(env, n: int, seed: int = 0) -> float:
    """Fraction of the wall time of ``env.step`` (random actions, resets excluded) spent in the env's MuJoCo
    physics (``_step_physics``: ``mj_step`` over one control period and its warning check)."""
    u = env.unwrapped
    spent = [0.0]
    original = u._step_physics

    def timed(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            spent[0] += time.perf_counter() - t0

    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(min(n, 1000))]
    env.reset(seed=seed)
    u._step_physics = timed
    total = 0.0
    try:
        for i in range(n):
            t0 = time.perf_counter()
            _, _, term, trunc, _ = env.step(actions[i % len(actions)])
            total += time.perf_counter() - t0
            if term or trunc:
                del u._step_physics  # resets (and their settling physics) are not timed
                env.reset()
                u._step_physics = timed
    finally:
        del u._step_physics
    return spent[0] / total


def vector_rate(env_id: str, workers: int, kind: str, n: int) -> float:
    """Total env steps per second of a vectorised env with ``workers`` processes."""
    if kind == "gymnasium_async":
        venv = gym.make_vec(f"surg_envs:{env_id}", num_envs=workers, vectorization_mode="async")
        venv.reset(seed=0)
        acts = venv.action_space.sample()
        step = lambda: venv.step(acts)  # noqa: E731
    else:
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import SubprocVecEnv

        venv = make_vec_env(f"surg_envs:{env_id}", n_envs=workers, seed=0, vec_env_cls=SubprocVecEnv)
        venv.reset()
        acts = np.array([venv.action_space.sample() for _ in range(workers)])
        step = lambda: venv.step(acts)  # noqa: E731
    for _ in range(10):
        step()
    t0 = time.perf_counter()
    iters = max(1, n // workers)
    for _ in range(iters):
        step()
    rate = iters * workers / (time.perf_counter() - t0)
    venv.close()
    return rate


NATIVE_NS = (1, 8, 64, 256)


def rollout_reference(ph):
    """The raw batched physics to compare a native vector env with: its own ``mujoco.rollout`` core, or, for an env
    stepped on one ``MjData`` per env (``vector/data_physics.py: DataPhysics``, VesselClamping), a ``BatchPhysics``
    (``mujoco.rollout``, the same threads and substeps) over the same per-env models, states and controls. None when
    the env's physics is the rollout core itself."""
    from surg_envs.vector.batch_physics import BatchPhysics

    if isinstance(ph, BatchPhysics):
        return None
    ref = BatchPhysics(ph.models[0], ph.num_envs, ph.n_substeps, ph.nthread, models=ph.models)
    for i, d in enumerate(ph.datas):
        ref.load(i, d)
    return ref


def native_vector_rates(env_id: str, steps: int, ns=NATIVE_NS) -> dict | None:
    """For each N: aggregate steps/s of the env's native vector env and of its raw batched physics (the same
    per-env models and inputs stepped by the same ``mujoco.rollout`` pool, threads and substeps, no Python),
    measured in alternating blocks in this run; ``overhead`` is their ratio (limit 1.0). Two workloads: random
    actions (``steps_per_s``; autoresets included, for the heart every ~25 steps as the tool crashes or runs
    away) and zero actions (``zero_action``: the episodes run to the horizon, the steady step cost). For an env
    whose own physics is not the rollout (:func:`rollout_reference`) the rollout is still the reference, and its own
    physics is timed too (``own_physics_steps_per_s``, ``overhead_vs_own_physics``).
    None for an id without a vector entry point, ``{"native": False}`` for a fallback."""
    from surg_envs.registration import entry

    e = entry(env_id)
    if e is None or not e.vector_entry_point:
        return None
    out = {}
    for n in ns:
        row = {}
        for workload in ("random", "zero"):
            venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
            if not getattr(venv, "native", False):
                venv.close()
                return {"native": False}
            venv.reset(seed=0)
            venv.action_space.seed(0)
            acts = [venv.action_space.sample() * (workload == "random") for _ in range(8)]
            ph = venv.physics
            ref = rollout_reference(ph)
            iters = max(10, steps // n)
            blocks = 5
            per = max(2, iters // blocks)
            for i in range(3):
                venv.step(acts[i])
            t_env = t_raw = t_own = 0.0
            for _ in range(blocks):
                t0 = time.perf_counter()
                for i in range(per):
                    venv.step(acts[i % 8])
                t1 = time.perf_counter()
                for _ in range(per):
                    (ref or ph).step()
                t2 = time.perf_counter()
                if ref is not None:
                    for _ in range(per):
                        ph.step()
                t_env += t1 - t0
                t_raw += t2 - t1
                t_own += time.perf_counter() - t2
            env_rate, raw = blocks * per * n / t_env, blocks * per * n / t_raw
            key = "" if workload == "random" else "zero_action_"
            row.update({f"{key}steps_per_s": env_rate, f"{key}raw_batched_physics_steps_per_s": raw,
                        f"{key}overhead": raw / env_rate})
            if ref is not None:  # the env's own per-env-MjData physics, for the record
                own = blocks * per * n / t_own
                row.update({f"{key}own_physics_steps_per_s": own, f"{key}overhead_vs_own_physics": own / env_rate})
                ref.close()
            row["threads"] = ph.nthread
            venv.close()
        out[str(n)] = row
    return out


def render_fps(env_id: str, width: int, height: int, n: int) -> float | None:
    env = gym.make(env_id, render_mode="rgb_array", width=width, height=height)
    env.reset(seed=0)
    env.render()
    t0 = time.perf_counter()
    for _ in range(n):
        env.render()
    fps = n / (time.perf_counter() - t0)
    env.close()
    return fps


def pixels_env(env_id: str, width: int, height: int):
    """The env with image observations of ``width x height`` (``obs_mode="pixels"`` with ``image_size`` or
    ``obs_width``/``obs_height``, whichever the env takes), or None for an env without them."""
    for size in ({"image_size": (width, height)}, {"obs_width": width, "obs_height": height}):
        try:
            return gym.make(env_id, obs_mode="pixels", **size)
        except TypeError:
            continue
    return None


def pixels_obs_rate(env_id: str, width: int, height: int, n: int) -> float | None:
    """Env steps per second with image observations (``obs_mode="pixels"``, ``image_size``), for envs that have
    them (None for the others): every step renders the observation image."""
    env = pixels_env(env_id, width, height)
    if env is None:
        return None
    rate = env_step_rate(env, n)
    env.close()
    return rate


def pixels_obs_fps(env_id: str, width: int, height: int, n: int) -> tuple[float, float] | None:
    """``(per wall-clock second, per CPU second of this process, the GL driver's threads included)``: image
    observations at ``width x height`` with no physics in between, the env's observation (the endoscope image
    rendered offscreen, plus its state vector) built ``n`` times from one state after a few random steps. None
    for an env without image observations."""
    env = pixels_env(env_id, width, height)
    if env is None:
        return None
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(5):
        env.step(env.action_space.sample())
    build = env.unwrapped._observation
    build()
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        build()
    fps = n / (time.perf_counter() - t0), n / max(time.process_time() - c0, 1e-9)
    env.close()
    return fps


def policy_act_us(env_id: str, n: int) -> dict[str, dict[str, float]]:
    """Per-call cost of ``act()`` for every registered policy that supports ``env_id``, in steady state: the
    policy first runs ``warmup`` steps in the env (estimators warm up and start refitting), then ``act()`` is
    timed on the following observations, its own internal updates included (refits too)."""
    warmup = 800
    out = {}
    for name in registry.reference_policies(env_id):
        env = gym.make(env_id, **registry.env_kwargs_for(name, env_id))
        pol = registry.policy_for(env, name)
        obs, _ = env.reset(seed=0)
        pol.reset(seed=0)
        times = []
        per_repeat = max(1, n // 3)
        for i in range(warmup + 3 * per_repeat):
            if i >= warmup and (i - warmup) % per_repeat == 0:
                elapsed = 0.0
            t0 = time.perf_counter()
            action = pol.act(obs)
            if i >= warmup:
                elapsed += time.perf_counter() - t0
                if (i - warmup) % per_repeat == per_repeat - 1:
                    times.append(elapsed / per_repeat * 1e6)
            obs, _, term, trunc, _ = env.step(action)
            if term or trunc:
                obs, _ = env.reset()
                pol.reset(seed=i)
        out[name] = _stats(times)
        env.close()
    return out


def estimator_costs(quick: bool = False) -> dict:
    """Duindam & Sastry estimator: batch fit of a 6 s window at 500 Hz sensing (real time means under 6 s),
    recursive update per sample and solve from the sums, for both bases."""
    from surg_envs.physiology.heart_motion import HeartMotionModel

    window, fs = (2.0, 100.0) if quick else (6.0, 500.0)
    t = np.arange(0.0, window, 1.0 / fs)
    phi_d, phi_h = (t / 4.0) % 1.0, (t / 1.1) % 1.0
    q, p = HeartMotionModel().pose(phi_d, phi_h)
    out = {"window_s": window, "sensing_hz": fs}
    for basis in ("triangular", "cubic_bspline"):
        t0 = time.perf_counter()
        fit_batch(phi_d, phi_h, q, p, basis=basis)
        batch = time.perf_counter() - t0
        rec = RecursiveMotionEstimator(basis=basis, forgetting=0.1)
        t0 = time.perf_counter()
        for i in range(t.size):
            rec.update(t[i], phi_d[i], phi_h[i], q[i], p[i])
        upd = (time.perf_counter() - t0) / t.size
        t0 = time.perf_counter()
        rec.solve()
        solve = time.perf_counter() - t0
        out[basis] = {"batch_fit_s": batch, "batch_fit_fraction_of_real_time": batch / window,
                      "recursive_update_us": upd * 1e6, "solve_from_sums_ms": solve * 1e3}
    return out


SUCTION_ID = "SurgEnvs/CleaningSuction-v0"
#: every CleaningSuction liquid model: the flow constants (hence the flow sub-steps) differ (v2 has v1's)
SUCTION_IDS = ("SurgEnvs/CleaningSuction-v0", "SurgEnvs/CleaningSuction-v1")


def liquid_share(n: int, seed: int = 0, env_id: str = SUCTION_ID) -> dict:
    """CleaningSuction: wall time of the liquid model (``LiquidLayer.step`` and the coverage update, i.e. the
    env's ``_step_liquid``) against the whole ``env.step``, at the default grid, with the pump alternating between
    irrigation and suction every 2 s and small random arm motions, after 50 untimed warm-up steps (the compiled
    flow kernel's one-off compilation is not a per-step cost). Target (issue 13): share <= 0.5."""
    env = gym.make(env_id)
    u = env.unwrapped
    spent = [0.0]
    original = u._step_liquid

    def timed():
        t0 = time.perf_counter()
        original()
        spent[0] += time.perf_counter() - t0

    u._step_liquid = timed
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-0.05, 0.05, size=(n, 7)).astype(np.float32)
    actions[:, 6] = np.where((np.arange(n) // 100) % 2 == 0, 1.0, -1.0)
    env.reset(seed=seed)
    for a in actions[:50]:  # warm-up, untimed: the liquid kernel compiles on its first sub-step
        env.step(a)
    env.reset(seed=seed)
    spent[0] = 0.0
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    total = time.perf_counter() - t0
    env.close()
    return {"grid": list(u.liquid.shape), "flow_substeps": u.liquid.substeps_for(u.control_dt),
            "env_step_us": total / n * 1e6, "liquid_us": spent[0] / n * 1e6, "liquid_share": spent[0] / total}


def liquid_grid_costs(steps: int, sizes=(24, 32, 48), dt: float = 0.02) -> list[dict]:
    """``LiquidLayer.step`` alone per grid size (a tilted 12 cm patch, the jet sweeping a line and the suction tip
    following it, step ``dt``), with and without suspended-load transport, and the balance errors at the end."""
    from surg_envs.physiology.surface_liquid import LiquidLayer

    rows = []
    for n in sizes:
        for carry in (True, False):
            layer = LiquidLayer.flat((n, n), 0.12 / n, slope=(0.15, 0.05), carry_contaminant=carry)
            mask = np.zeros(layer.shape, bool)
            mask[n // 5: 4 * n // 5, n // 4: 3 * n // 4] = True
            layer.reset(np.random.default_rng(0), mask)
            t0 = time.perf_counter()
            for k in range(steps):
                x = 0.03 + 0.06 * (0.5 + 0.5 * np.sin(0.01 * k))
                layer.step(dt, jet=(x, 0.06, 2e-6), suction=(x - 0.01, 0.05))
            us = (time.perf_counter() - t0) / steps * 1e6
            err_l, err_c = layer.conservation_error()
            rows.append({"grid": n, "carry_contaminant": carry, "flow_substeps": layer.substeps_for(dt),
                         "step_us": us, "liquid_balance_error": err_l, "contamination_balance_error": err_c})
    return rows


def readable(value) -> str:
    """One progress line's worth of a result: ``min / median / max`` for repeat statistics, ``key=value`` pairs
    for nested results, numbers with thousands separators (never a raw Python dict)."""
    if isinstance(value, dict):
        if {"min", "median", "max"} <= value.keys():
            return " / ".join(readable(value[k]) for k in ("min", "median", "max")) + " (min / median / max)"
        if not value:
            return "-"
        sep = "; " if any(isinstance(v, dict) for v in value.values()) else ", "
        return sep.join(f"{k}: ({readable(v)})" if isinstance(v, dict) and len(value) > 1 else
                        f"{k}: {readable(v)}" if isinstance(v, dict) else f"{k}={readable(v)}"
                        for k, v in value.items())
    if isinstance(value, (list, tuple)):
        return " x ".join(readable(v) for v in value)
    if isinstance(value, bool) or value is None:
        return str(value)
    if isinstance(value, float):
        return f"{value:,.0f}" if abs(value) >= 100 else f"{value:.3g}"
    if isinstance(value, int):
        return f"{value:,}"
    return str(value)


def run(quick: bool = False, envs: list[str] | None = None, progress: bool = True, steps: int | None = None,
        repeats: int | None = None) -> dict:
    n = steps or (300 if quick else 20000)
    repeats = repeats or (1 if quick else 3)
    log = (lambda msg: print(msg, file=sys.stderr, flush=True)) if progress else (lambda msg: None)
    results = {"quick": quick, "steps_per_repeat": n, "repeats": repeats, "versions": package_versions(),
               "machine": machine_info(), "targets": TARGETS, "envs": {}}
    try:
        reacher = gym.make("Reacher-v5")
        results["reacher_v5"] = {"steps_per_s": _repeat(lambda: env_step_rate(reacher, n), repeats)}
        reacher.close()
    except Exception as e:  # Reacher-v5 needs gymnasium's MuJoCo extras (imageio)
        results["reacher_v5"] = {"error": f"{type(e).__name__}: {e}"}
    log(f"Reacher-v5: {readable(results['reacher_v5'])}")
    has_sb3 = True
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        has_sb3 = False
    for env_id in envs or env_ids():
        env = gym.make(env_id)
        u = env.unwrapped
        r: dict = {"control_dt": u.control_dt, "n_substeps": u.n_substeps}
        rates = [env_step_rates(env, n) for _ in range(repeats)]
        r["steps_per_s"] = _stats([w for w, _ in rates])
        r["steps_per_cpu_s"] = _stats([c for _, c in rates])
        r["sim_s_per_wall_s"] = {k: v * u.control_dt for k, v in r["steps_per_s"].items()}
        r["reset_ms"] = _repeat(lambda: reset_time_ms(env, 5 if quick else 50), repeats)
        raw = [raw_physics_rates(env, n) for _ in range(repeats)]
        r["raw_physics_steps_per_s"] = _stats([w for w, _ in raw])
        r["raw_physics_steps_per_cpu_s"] = _stats([c for _, c in raw])
        r["overhead_factor"] = r["raw_physics_steps_per_s"]["median"] / r["steps_per_s"]["median"]
        r["overhead_factor_cpu"] = r["raw_physics_steps_per_cpu_s"]["median"] / r["steps_per_cpu_s"]["median"]
        r["physics_share"] = _repeat(lambda: physics_share(env, max(100, n // 4)), repeats)
        reacher_rate = results["reacher_v5"].get("steps_per_s", {}).get("median")
        r["ratio_to_reacher_v5"] = (r["steps_per_s"]["median"] / reacher_rate) if reacher_rate else None
        env.close()
        log(f"{env_id}: {r['steps_per_s']['median']:,.0f} steps/s, overhead x{r['overhead_factor']:.2f}")
        vec = {}
        for kind in ("gymnasium_async", "sb3_subproc"):
            if kind == "sb3_subproc" and not has_sb3:
                continue
            vec[kind] = {str(w): vector_rate(env_id, w, kind, n if not quick else 100) for w in (1, 2, 4)}
        r["vector_steps_per_s"] = vec
        log(f"{env_id}: vectorised steps/s by worker count: {readable(vec)}")
        r["native_vector"] = native_vector_rates(env_id, 400 if quick else 20000,
                                                    ns=(1, 8) if quick else NATIVE_NS)
        log(f"{env_id}: native vector env: {readable(r['native_vector'])}")
        if "rgb_array" in u.metadata.get("render_modes", []):
            r["render_fps"] = {f"{w}x{h}": _repeat(lambda w=w, h=h: render_fps(env_id, w, h, 20 if quick else 200),
                                                   repeats) for w, h in ((84, 84), (640, 480))}
            log(f"{env_id}: render frames/s: {readable(r['render_fps'])}")
        if pixels_obs_rate(env_id, 84, 84, 2) is not None:
            n_pix = 20 if quick else 500
            r["pixels_obs_steps_per_s"] = {"84x84": _repeat(lambda: pixels_obs_rate(env_id, 84, 84, n_pix), repeats)}
            log(f"{env_id}: pixels observations, steps/s: {readable(r['pixels_obs_steps_per_s'])}")
            fps = [pixels_obs_fps(env_id, 84, 84, n_pix) for _ in range(repeats)]
            r["pixels_obs_fps"] = {"84x84": _stats([w for w, _ in fps])}
            r["pixels_obs_fps_cpu"] = {"84x84": _stats([c for _, c in fps])}
            log(f"{env_id}: pixels observations built per second (no physics): {readable(r['pixels_obs_fps'])}; "
                f"per CPU second {readable(r['pixels_obs_fps_cpu'])}")
        r["policy_act_us"] = policy_act_us(env_id, 60 if quick else 3000)
        log(f"{env_id}: act() us: {readable(r['policy_act_us'])}")
        results["envs"][env_id] = r
    results["heart_estimator"] = estimator_costs(quick)
    log(f"heart estimator: {readable(results['heart_estimator'])}")
    suction_ids = [i for i in SUCTION_IDS if envs is None or i in envs]
    if suction_ids:
        shares = {i: _repeat_dict(lambda i=i: liquid_share(300 if quick else 3000, env_id=i), repeats)
                  for i in suction_ids}
        results["liquid"] = {"shares": shares, "grids": liquid_grid_costs(100 if quick else 2000)}
        if SUCTION_ID in shares:
            results["liquid"]["share"] = shares[SUCTION_ID]  # the key of earlier results: CleaningSuction-v0
        for i, sh in shares.items():
            log(f"liquid model ({i}): {readable(sh)}")
    return results


def _repeat_dict(fn: Callable[[], dict], repeats: int) -> dict:
    """Repeat ``fn`` and give min/median/max of each numeric entry (other entries from the first run)."""
    runs = [fn() for _ in range(repeats)]
    return {k: (_stats([r[k] for r in runs]) if isinstance(v, float) else v) for k, v in runs[0].items()}


def _m(d: dict | None, key: str = "median", fmt: str = "{:,.0f}") -> str:
    if not d or key not in d:
        return "-"
    return fmt.format(d[key])


def markdown(results: dict) -> str:
    t = results["targets"]
    v = results["versions"]
    lines = [f"Machine: {results['machine']['platform']}, {results['machine']['cpu_count']} CPUs; "
             f"python {v.get('python')}, mujoco {v.get('mujoco')}, gymnasium {v.get('gymnasium')}, "
             f"surg-envs {v.get('surg-envs')}; {results['repeats']} repeat(s) of {results['steps_per_repeat']} steps"
             + (" (quick mode: not representative)" if results["quick"] else ""), ""]
    lines += ["| env | steps/s (min / median / max) | sim s per wall s | reset (ms) | raw physics steps/s | "
              "overhead factor | vs Reacher-v5 |", "|---|---|---|---|---|---|---|"]
    rv = results["reacher_v5"].get("steps_per_s")
    if rv:
        lines.append(f"| Reacher-v5 | {_m(rv, 'min')} / {_m(rv)} / {_m(rv, 'max')} | - | - | - | - | 1.00 |")
    for env_id, r in results["envs"].items():
        s = r["steps_per_s"]
        ratio = f"{r['ratio_to_reacher_v5']:.2f}" if r["ratio_to_reacher_v5"] else "-"
        lines.append(f"| {env_id} | {_m(s, 'min')} / {_m(s)} / {_m(s, 'max')} | {_m(r['sim_s_per_wall_s'])} | "
                     f"{_m(r['reset_ms'], fmt='{:.2f}')} | {_m(r['raw_physics_steps_per_s'])} | "
                     f"{r['overhead_factor']:.2f} | {ratio} |")
    lines += ["", f"Targets: >= {t['steps_per_s']:,.0f} steps/s, >= {t['sim_s_per_wall_s']:.0f} simulated s per wall "
              f"s, overhead factor <= {t['overhead_factor']}, 84x84 rendering >= {t['fps_84']:.0f} frames/s, "
              f"act() <= {t['act_us']:.0f} us (trocar), <= 1000 us (heart).", ""]
    lines += ["| env | vectorised | 1 worker | 2 workers | 4 workers |", "|---|---|---|---|---|"]
    for env_id, r in results["envs"].items():
        for kind, vals in r["vector_steps_per_s"].items():
            lines.append(f"| {env_id} | {kind} | " + " | ".join(f"{vals[k]:,.0f}" for k in ("1", "2", "4")) + " |")
    lines += ["", "Native vector envs (one mujoco.rollout call per control step; overhead = raw batched physics steps/s "
              f"/ env steps/s, target <= {t['overhead_factor']} at N = 64):", "",
              "| env | N | threads | steps/s (random actions) | raw batched physics steps/s | overhead | "
              "steps/s (zero actions) | raw | overhead |", "|---|---|---|---|---|---|---|---|---|"]
    for env_id, r in results["envs"].items():
        nv = r.get("native_vector")
        if not nv or not nv.get("native", True):
            lines.append(f"| {env_id} | - | - | {'fallback (SyncVectorEnv), not native' if nv else 'none'} | - | - "
                         "| - | - | - |")
            continue
        for n, row in nv.items():
            lines.append(f"| {env_id} | {n} | {row['threads']} | {row['steps_per_s']:,.0f} | "
                         f"{row['raw_batched_physics_steps_per_s']:,.0f} | {row['overhead']:.2f} | "
                         f"{row['zero_action_steps_per_s']:,.0f} | {row['zero_action_raw_batched_physics_steps_per_s']:,.0f} "
                         f"| {row['zero_action_overhead']:.2f} |")
    lines += ["", "| env | rgb_array 84x84 frames/s | 640x480 frames/s |", "|---|---|---|"]
    for env_id, r in results["envs"].items():
        if "render_fps" in r:
            lines.append(f"| {env_id} | {_m(r['render_fps']['84x84'], fmt='{:,.0f}')} | "
                         f"{_m(r['render_fps']['640x480'], fmt='{:,.0f}')} |")
    pix = {env_id: r for env_id, r in results["envs"].items() if "pixels_obs_steps_per_s" in r}
    if pix:
        lines += ["", "Envs with image observations: `features` mode (the default) against the raw physics (wall "
                  "clock and CPU time of this process, same run), the share of `env.step` spent in MuJoCo's physics, "
                  f"and `obs_mode=\"pixels\"` at 84x84 (target >= {t['fps_84']:.0f} frames/s): image observations "
                  "built per second with no physics, and env steps per second:", "",
                  "| env | features steps/s (min / median / max) | steps per CPU s | raw physics steps/s (wall / CPU) "
                  "| overhead (wall / CPU) | physics share of env.step | pixel obs 84x84 per s (wall / CPU) | pixels env steps/s |",
                  "|---|---|---|---|---|---|---|---|"]
        for env_id, r in pix.items():
            s = r["steps_per_s"]
            oc = r.get("overhead_factor_cpu")
            lines.append(
                f"| {env_id} | {_m(s, 'min')} / {_m(s)} / {_m(s, 'max')} | {_m(r.get('steps_per_cpu_s'))} | "
                f"{_m(r['raw_physics_steps_per_s'])} / {_m(r.get('raw_physics_steps_per_cpu_s'))} | "
                f"{r['overhead_factor']:.1f} / {'-' if oc is None else f'{oc:.1f}'} | "
                f"{_m(r.get('physics_share'), fmt='{:.2f}')} | {_m((r.get('pixels_obs_fps') or {}).get('84x84'))} / "
                f"{_m((r.get('pixels_obs_fps_cpu') or {}).get('84x84'))} | "
                f"{_m(r['pixels_obs_steps_per_s']['84x84'])} |")
    lines += ["", "| env | policy | act() us (min / median / max) |", "|---|---|---|"]
    for env_id, r in results["envs"].items():
        for name, st in r["policy_act_us"].items():
            lines.append(f"| {env_id} | {name} | {st['min']:.1f} / {st['median']:.1f} / {st['max']:.1f} |")
    est = results.get("heart_estimator")
    if est:
        lines += ["", f"Duindam & Sastry estimator, {est['window_s']:g} s window at {est['sensing_hz']:g} Hz sensing "
                  "(targets: batch fit faster than real time, recursive update <= 0.2 ms per sample):", "",
                  "| basis | batch fit (s) | fraction of real time | recursive update (us/sample) | "
                  "solve from sums (ms) |", "|---|---|---|---|---|"]
        for basis in ("triangular", "cubic_bspline"):
            e = est[basis]
            lines.append(f"| {basis} | {e['batch_fit_s']:.3f} | {e['batch_fit_fraction_of_real_time']:.3f} | "
                         f"{e['recursive_update_us']:.0f} | {e['solve_from_sums_ms']:.1f} |")
    liq = results.get("liquid")
    if liq:
        shares = liq.get("shares") or {SUCTION_ID: liq["share"]}
        grid = next(iter(shares.values()))["grid"]
        lines += ["", f"CleaningSuction liquid model at the default {grid[0]} x {grid[1]} grid "
                  "(target: at most half of the env step):", "",
                  "| env id | flow sub-steps | env step (us, median) | liquid model (us, median) | "
                  "share (min / median / max) |", "|---|---|---|---|---|"]
        for i, sh in shares.items():
            lines.append(f"| {i} | {sh.get('flow_substeps', '-')} | {sh['env_step_us']['median']:.0f} | "
                         f"{sh['liquid_us']['median']:.0f} | {sh['liquid_share']['min']:.2f} / "
                         f"{sh['liquid_share']['median']:.2f} / {sh['liquid_share']['max']:.2f} |")
        lines += ["",
                  "| grid | carry contaminant | flow sub-steps | LiquidLayer.step (us) | liquid balance error | "
                  "contamination balance error |", "|---|---|---|---|---|---|"]
        for r in liq["grids"]:
            lines.append(f"| {r['grid']}x{r['grid']} | {r['carry_contaminant']} | {r['flow_substeps']} | "
                         f"{r['step_us']:.0f} | {r['liquid_balance_error']:.1e} | "
                         f"{r['contamination_balance_error']:.1e} |")
    return "\n".join(lines)


def write(results: dict, json_path: str | None, md_path: str | None) -> None:
    if json_path:
        write_json(json_path, results)
    if md_path:
        os.makedirs(os.path.dirname(os.path.abspath(md_path)), exist_ok=True)
        with open(md_path, "w") as fh:
            fh.write(markdown(results) + "\n")
