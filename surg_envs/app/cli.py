"""The ``surg-envs`` command: ``list``, ``rollout``, ``evaluate``, ``reproduce``, ``bench``, ``soak``, ``train`` and
``benchmark`` (``surg-envs COMMAND --help`` for each). User errors are one line on stderr with exit status 2:
every option is checked (types and ranges by argparse, output paths writable) before any compute. Output into a
closed pipe (``surg-envs list | head -1``) ends quietly."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import gymnasium as gym
import numpy as np

import surg_envs
from baselines import registry
from surg_envs.registration import describe, env_ids


_CURRENT_ARGS = None  # the parsed command line (read by policy_factory for --device)


class CLIError(Exception):
    """A user error: printed as one line, exit status 2."""


class OneLineParser(argparse.ArgumentParser):
    """argparse with its errors as one line (``surg-envs COMMAND: error: ...``), exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def int_at_least(lo: int, hi: int | None = None):
    """An argparse type: an integer in ``[lo, hi]``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        if value < lo or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"must be an integer in [{lo}, {hi if hi is not None else 'inf'}], "
                                             f"got {value}")
        return value
    return parse


POSITIVE = int_at_least(1)
SEED = int_at_least(0, 2**32 - 1)


def require_writable(*paths, directories=()) -> None:
    """One-line error, before any compute, if an output file (or a file inside an output directory) cannot be
    written."""
    from surg_envs.results import check_writable

    try:
        for path in paths:
            if path:
                if os.path.isdir(path):
                    raise ValueError(f"output path {path!r} is a directory, not a file")
                check_writable(path)
        for d in directories:
            if d:
                if os.path.exists(d) and not os.path.isdir(d):
                    raise ValueError(f"output directory {d!r} exists and is not a directory")
                check_writable(os.path.join(d, "probe"), "output directory")
    except ValueError as e:
        raise CLIError(str(e)) from None


def parse_json_arg(name: str, text: str | None) -> dict:
    if not text:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise CLIError(f"{name} is not valid JSON ({e.msg} at position {e.pos}); expected an object like "
                       f"'{{\"depth\": 0.1}}'") from None
    if not isinstance(value, dict):
        raise CLIError(f"{name} must be a JSON object like '{{\"depth\": 0.1}}', got {type(value).__name__}")
    return value


def require_envs(*ids: str) -> None:
    """One-line error for env ids that are not registered."""
    unknown = [e for e in ids if e not in env_ids()]
    if unknown:
        names = repr(unknown[0]) if len(unknown) == 1 else str(unknown)
        raise CLIError(f"unknown env {names}; registered: {', '.join(env_ids())}")


def make_env(env_id: str, env_kwargs: dict):
    require_envs(env_id)
    check_env_kwarg_names(env_id, env_kwargs)
    try:
        return gym.make(env_id, **env_kwargs)
    except (TypeError, ValueError) as e:
        raise CLIError(f"cannot make {env_id} with {env_kwargs}: {e}") from None


def build_policy(name: str, env_id: str, env, policy_kwargs: dict):
    try:
        return registry.policy_for(env, name, **policy_kwargs)
    except ValueError as e:
        raise CLIError(str(e)) from None


def cmd_list(args) -> int:
    if args.policies:
        for name, cls in sorted(registry.POLICIES.items()):
            envs = "any env" if "*" in cls.supported_envs else ", ".join(registry.supported_envs(name))
            doc = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
            print(f"{name:24s} {envs}\n{'':24s} {doc}")
        return 0
    for env_id in env_ids():
        print(f"{env_id:32s} {describe(env_id)}")
    return 0


def policy_factory(name: str, env_id: str, policy_kwargs: dict):
    """A callable ``env -> policy`` for a policy name (or ``sb3:DIR`` for a trained agent); checks the name
    and env support up front."""
    if name.startswith("sb3:"):
        run_dir = name[4:]
        require_rl("--policy sb3:DIR")
        from agents.sb3_policy import SB3Policy, read_policy_run
        from agents.train import resolve_device

        try:
            read_policy_run(run_dir)
            device = resolve_device(getattr(_CURRENT_ARGS, "device", None) or "auto")
        except ValueError as e:
            raise CLIError(str(e)) from None

        def make_sb3(env):
            try:
                return SB3Policy(env.observation_space, env.action_space, env.unwrapped.policy_params(),
                                 run_dir=run_dir, env_id=env_id, device=device)
            except ValueError as e:
                raise CLIError(str(e)) from None

        return make_sb3

    try:
        registry.policy_class(name)
        if not registry.supports(name, env_id):
            registry.make_policy(name, env_id, None, None)  # raises the one-line "does not support" error
    except ValueError as e:
        raise CLIError(str(e)) from None
    return lambda env: build_policy(name, env_id, env, policy_kwargs)


def resolve_run_args(args) -> tuple[str, str, dict, dict]:
    """Merge ``--config`` (YAML) with ``--env``/``--policy`` and the JSON kwargs (command line wins)."""
    from surg_envs.configs import load_config

    cfg = {"env_kwargs": {}, "policy_kwargs": {}}
    if getattr(args, "config", None):
        try:
            cfg = load_config(args.config)
        except ValueError as e:
            raise CLIError(str(e)) from None
    env_id = args.env or cfg.get("env_id")
    if not env_id:
        raise CLIError("--env is required (or an env_id in --config)")
    policy = getattr(args, "policy", None) or cfg.get("policy")
    if not policy:
        raise CLIError("--policy is required (or a policy in --config); see 'surg-envs list --policies'")
    env_kwargs = {**cfg["env_kwargs"], **parse_json_arg("--env-kwargs", args.env_kwargs)}
    policy_kwargs = {**cfg["policy_kwargs"], **parse_json_arg("--policy-kwargs", args.policy_kwargs)}
    return env_id, policy, env_kwargs, policy_kwargs


def cmd_evaluate(args) -> int:
    from surg_envs.evaluation import evaluate, format_table
    from surg_envs.metrics import recorder_for
    from surg_envs.results import write_json

    env_id, policy, env_kwargs, policy_kwargs = resolve_run_args(args)
    if args.episodes < 1:
        raise CLIError(f"--episodes must be a positive integer, got {args.episodes}")
    require_envs(env_id)
    if args.plot:
        require_matplotlib("--plot")
    check_env_kwarg_names(env_id, env_kwargs)
    require_writable(args.json, args.plot)
    factory = policy_factory(policy, env_id, policy_kwargs)
    if not policy.startswith("sb3:"):
        env_kwargs = {**registry.env_kwargs_for(policy, env_id), **env_kwargs}
    else:  # a trained agent: the env kwargs it was trained and is evaluated with (run.json), --env-kwargs win
        from agents.sb3_policy import read_policy_run
        from agents.train import evaluation_env_kwargs

        env_kwargs = {**evaluation_env_kwargs(read_policy_run(policy[4:])), **env_kwargs}
    try:
        result = evaluate(env_id, factory, episodes=args.episodes, seed=args.seed, env_kwargs=env_kwargs,
                          policy_name=policy, progress=not args.quiet)
    except CLIError:
        raise
    except (TypeError, ValueError) as e:
        raise CLIError(str(e)) from None
    print(format_table(result))
    if args.json:
        write_json(args.json, result)
        print(f"wrote {args.json}")
    if args.plot:
        recorder_for(env_id).plot(result["traces"][0], args.plot, f"{env_id} - {policy} (seed {args.seed})")
        print(f"wrote {args.plot}")
    return 0


def cmd_reproduce(args) -> int:
    import importlib

    from surg_envs.app.reproductions import REPRODUCTIONS

    if args.name not in REPRODUCTIONS:
        raise CLIError(f"unknown reproduction {args.name!r}; available: {', '.join(sorted(REPRODUCTIONS))}")
    if args.episodes < 1:
        raise CLIError(f"--episodes must be a positive integer, got {args.episodes}")
    require_matplotlib(f"reproduce {args.name} (it writes a figure)")
    require_writable(directories=[args.out])
    mod = importlib.import_module(REPRODUCTIONS[args.name])
    extra = {}
    if args.env is not None:
        envs = getattr(mod, "ENV_IDS", ())
        if args.env not in envs:
            raise CLIError(f"--env for {args.name} must be one of {', '.join(envs) or '(none: fixed env)'}, "
                           f"got {args.env!r}")
        extra["env_id"] = args.env
    result = mod.run_cli(episodes=args.episodes, seed=args.seed, robustness=args.robustness, progress=not args.quiet,
                         **extra)
    paths = mod.write(result, args.out)
    print(mod.markdown_table(result))
    for kind, path in paths.items():
        print(f"wrote {kind}: {path}")
    return 0


def cmd_bench(args) -> int:
    from surg_envs.app import bench as benchmark

    envs = args.envs or None
    require_envs(*(envs or []))
    require_writable(args.json, args.md)
    results = benchmark.run(quick=args.quick, envs=envs, progress=not args.quiet, steps=args.steps,
                            repeats=args.repeats)
    print(benchmark.markdown(results))
    benchmark.write(results, args.json, args.md)
    for path in (args.json, args.md):
        if path:
            print(f"wrote {path}")
    return 0


def require_rl(what: str) -> None:
    import importlib.util

    missing = [m for m in ("stable_baselines3", "torch") if importlib.util.find_spec(m) is None]
    if missing:
        raise CLIError(f"{what} needs the rl extra (missing {', '.join(missing)}): pip install 'surg-envs[rl]'")


def cmd_train(args) -> int:
    require_rl("training")
    from agents.train import train
    from agents.zoo_config import ALGOS

    if args.algo == "bc" and getattr(args, "residual_on", None):
        raise CLIError("--residual-on is for ppo, sac and td3, not bc")
    if args.algo == "bc":
        return cmd_train_bc(args)
    if args.dataset:
        raise CLIError(f"--dataset is for --algo bc, not {args.algo}")
    if not args.env:
        raise CLIError("--env is required (except with --algo bc, which takes the env from --dataset)")
    if args.algo not in ALGOS:
        raise CLIError(f"unknown algorithm {args.algo!r}; available: {', '.join(ALGOS)}")
    require_envs(args.env)
    if args.resume and args.out:
        raise CLIError("--resume DIR continues the run in DIR: leave out --out")
    if args.resume and args.overwrite:
        raise CLIError("--resume and --overwrite contradict each other: resume keeps the run, overwrite replaces it")
    if args.config and not os.path.isfile(args.config):
        raise CLIError(f"--config {args.config!r}: no such file")
    require_writable(directories=[args.resume or args.out or "runs"])
    residual = residual_arg(args)
    # bad env kwargs fail in train() (check_env_kwargs), in one line, before the run directory exists
    env_kwargs = parse_json_arg("--env-kwargs", args.env_kwargs) if args.env_kwargs is not None else None
    try:
        info = train(args.env, args.algo, config=args.config, seed=args.seed, timesteps=args.timesteps,
                     n_envs=args.n_envs, out=args.out, resume=args.resume, overwrite=args.overwrite,
                     env_kwargs=env_kwargs, progress=not args.quiet, keep_checkpoints=args.keep_checkpoints or None,
                     device=args.device, vec=args.vec, residual=residual)
    except ValueError as e:
        raise CLIError(str(e)) from None
    if info.get("resumed") == "finished":
        print(f"{info['run_dir']} is already finished ({info['timesteps_done']:,} steps); nothing to do")
        return 0
    extra = ""
    if info["timesteps_done"] != info["target_timesteps"]:
        unit = ("whole rollouts of n_steps x n_envs steps" if info["algo"] in ("ppo", "a2c", "recurrentppo")
                else "in blocks of train_freq x n_envs steps")
        extra = (f" (target {info['target_timesteps']:,}: {info['algo']} collects {unit}, so it stops at the first "
                 f"boundary past the target)")
    print(f"trained {info['algo']} on {info['env_id']} for {info['timesteps_done']:,} steps{extra} in "
          f"{info['wall_time_s']:.1f} s ({info.get('steps_per_s', 0.0):,.0f} steps/s) on {info.get('device', 'cpu')}: "
          f"{info['run_dir']}")
    write_zoo_copy(args, info)
    print(f"evaluate it with: surg-envs evaluate --env {info['env_id']} --policy sb3:{info['run_dir']}")
    return 0


def residual_arg(args) -> dict | None:
    """``--residual-on POLICY [--residual-scale S] [--residual-policy-kwargs JSON]`` -> the residual record
    (agents/residual.py), with one-line errors for an unknown base or one that does not drive the env."""
    if not getattr(args, "residual_on", None):
        for flag in ("residual_policy_kwargs", "residual_memory", "residual_memory_steps"):
            if getattr(args, flag, None) is not None:
                raise CLIError(f"--{flag.replace('_', '-')} needs --residual-on POLICY")
        return None
    if args.resume:
        raise CLIError("--residual-on is not for --resume: a resumed run keeps the residual base it was started with")
    from agents.residual import DEFAULT_MEMORY_STEPS, DEFAULT_SCALE, residual_spec

    scale = DEFAULT_SCALE if args.residual_scale is None else args.residual_scale
    memory_arg, steps_arg = getattr(args, "residual_memory", None), getattr(args, "residual_memory_steps", None)
    memory = [b.strip() for b in memory_arg.split(",")] if memory_arg else None
    if steps_arg is not None and not memory:
        raise CLIError("--residual-memory-steps needs --residual-memory BLOCK[,BLOCK]")
    steps = DEFAULT_MEMORY_STEPS if steps_arg is None else steps_arg
    try:
        spec = residual_spec(args.env, args.residual_on, parse_json_arg("--residual-policy-kwargs",
                                                                        args.residual_policy_kwargs), scale,
                             memory, steps)
    except ValueError as e:
        raise CLIError(str(e)) from None
    if not args.quiet:
        print(f"[train] residual agent on {spec['policy']} (params {spec['params']}): action = clip(base + "
              f"{spec['scale']:g} x agent)", file=sys.stderr, flush=True)
    return spec


def require_matplotlib(what: str) -> None:
    """One-line error before the work when a figure is asked for and matplotlib is missing."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise CLIError(f"{what} needs matplotlib: pip install 'surg-envs[plot]'") from None


def check_env_kwarg_names(env_id: str, env_kwargs: dict) -> None:
    from surg_envs.registration import env_kwarg_names

    valid = env_kwarg_names(env_id)
    unknown = sorted(set(env_kwargs) - set(valid))
    if valid and unknown:
        raise CLIError(f"--env-kwargs: {env_id} has no kwarg(s) {unknown}; valid: {', '.join(valid)}")


def write_zoo_copy(args, info) -> None:
    if getattr(args, "zoo_log_folder", None):
        from agents.zoo import write_zoo_layout

        path = write_zoo_layout(info["run_dir"], args.zoo_log_folder)
        print(f"wrote the rl-zoo3 layout: {path} (python -m rl_zoo3.enjoy --algo "
              f"{info.get('sb3_class', info['algo'])} --env {info['env_id']} --gym-packages surg_envs "
              f"-f {args.zoo_log_folder} --exp-id {path.rsplit('_', 1)[-1]})")


def cmd_train_bc(args) -> int:
    """``train --algo bc --dataset ID``: behaviour cloning (agents/bc.py)."""
    from agents.bc import train_bc

    if not args.dataset:
        raise CLIError("--algo bc needs --dataset NAMESPACE/NAME-vK (record one with 'surg-envs collect')")
    try:
        seed = 0 if args.seed is None else args.seed
        info = train_bc(args.dataset, out=args.out, n_episodes=args.bc_episodes, seed=seed,
                        device=args.device or "auto", overwrite=args.overwrite, progress=not args.quiet,
                        epochs=args.epochs)
        if args.env and args.env != info["env_id"]:
            raise CLIError(f"--env {args.env} differs from the dataset's env {info['env_id']}")
    except ValueError as e:
        raise CLIError(str(e)) from None
    print(f"trained bc on {info['dataset_id']} ({info['n_episodes']} episodes, {info['n_transitions']:,} "
          f"transitions, {info['epochs']} epochs) in {info['wall_time_s']:.1f} s on {info['device']}: action MSE "
          f"{info['final_action_mse']:.4g}: {info['run_dir']}")
    kw = f" --env-kwargs '{json.dumps(info['env_kwargs'])}'" if info["env_kwargs"] else ""
    print(f"evaluate it with: surg-envs evaluate --env {info['env_id']} --policy sb3:{info['run_dir']}{kw}")
    write_zoo_copy(args, info)
    return 0


def cmd_collect(args) -> int:
    """``collect``: a Minari dataset of a policy's episodes (agents/datasets.py)."""
    from agents.datasets import DatasetError, collect, require_minari

    try:
        require_minari("collect")
    except DatasetError as e:
        raise CLIError(str(e)) from None
    env_id, policy, env_kwargs, policy_kwargs = resolve_run_args(args)
    require_envs(env_id)
    check_env_kwarg_names(env_id, env_kwargs)
    if policy.startswith("sb3:"):
        require_rl("--policy sb3:DIR")
    factory = policy_factory(policy, env_id, policy_kwargs)
    if not policy.startswith("sb3:"):
        env_kwargs = {**registry.env_kwargs_for(policy, env_id), **env_kwargs}
    try:
        ds = collect(env_id, factory, args.dataset_id, episodes=args.episodes, seed=args.seed,
                     env_kwargs=env_kwargs, policy_name=policy, overwrite=args.overwrite, progress=not args.quiet)
    except CLIError:
        raise
    except (TypeError, ValueError) as e:
        raise CLIError(str(e)) from None
    print(f"wrote Minari dataset {args.dataset_id}: {ds.total_episodes} episodes, {ds.total_steps:,} steps of "
          f"{policy} on {env_id} -> {ds.spec.data_path}")
    print(f"load it with: minari.load_dataset({args.dataset_id!r}); train on it with: surg-envs train --algo bc "
          f"--dataset {args.dataset_id}")
    return 0


def cmd_configs(args) -> int:
    from surg_envs.configs import available_configs, config_dir

    if args.action == "path":
        print(config_dir())
    else:
        root = config_dir()
        for name in available_configs():
            print(name)
        for p in sorted((root / "agents").glob("*.yml")):
            print(f"agents/{p.name}")
    return 0


def cmd_benchmark(args) -> int:
    require_rl("benchmarking")
    from agents.benchmark import run_benchmark
    from agents.zoo_config import ALGOS

    envs = args.envs or env_ids()
    require_envs(*envs)
    algos = args.algos or list(ALGOS)
    bad = [a for a in algos if a not in ALGOS]
    if bad:
        raise CLIError(f"unknown algorithm(s) {bad}; available: {', '.join(ALGOS)}")
    if args.seeds < 1 or args.episodes < 1:
        raise CLIError("--seeds and --episodes must be positive integers")
    require_writable(directories=[args.out])
    try:
        paths = run_benchmark(envs, algos, seeds=args.seeds, budget=args.budget, out_dir=args.out,
                              episodes=args.episodes, progress=not args.quiet, timesteps=args.timesteps,
                              overwrite=args.overwrite, executor=args.executor, address=args.address)
    except ValueError as e:
        raise CLIError(str(e)) from None
    print(open(paths["table"]).read())
    for kind, path in paths.items():
        print(f"wrote {kind}: {path}")
    if args.bc_episodes:
        write_bc_rows(envs, args)
    return 0


def write_bc_rows(envs, args) -> None:
    """``benchmark --bc-episodes 1 10 100``: behaviour cloning from N reference episodes vs the reference."""
    import os

    from agents.bc import bc_rows
    from agents.benchmark import key_metrics
    from surg_envs.results import write_record

    out = {}
    lines = []
    for env_id in envs:
        r = bc_rows(env_id, tuple(args.bc_episodes), out_dir=os.path.join(args.out, "bc"), episodes=args.episodes,
                    device=args.device or "auto", progress=not args.quiet)
        out[env_id] = r
        keys = key_metrics(env_id)
        cell = lambda a, k: f"{a[k]['mean']:.4g}" if k in a and "mean" in a[k] else "-"  # noqa: E731
        lines += [f"### {env_id}: behaviour cloning of {r['reference_policy']}", "",
                  "| policy | demonstrations (episodes / transitions) | device | " + " | ".join(keys) + " |",
                  "|" + "---|" * (3 + len(keys)),
                  f"| {r['reference_policy']} (reference) | - | - | "
                  + " | ".join(cell(r["reference"], k) for k in keys) + " |"]
        for row in r["rows"]:
            lines.append(f"| bc | {row['n_episodes']} / {row['n_transitions']:,} | {row['device']} | "
                         + " | ".join(cell(row["aggregate"], k) for k in keys) + " |")
        lines.append("")
    paths = write_record(os.path.join(args.out, "bc"), "bc_results", out, "\n".join(lines))
    print("\n".join(lines))
    for kind, path in paths.items():
        print(f"wrote {kind}: {path}")


def cmd_soak(args) -> int:
    from surg_envs.app import soak
    from surg_envs.results import write_json

    envs = args.env or env_ids()
    require_envs(*envs)
    require_writable(args.json, args.md)
    env_kwargs = parse_json_arg("--env-kwargs", args.env_kwargs)
    for env_id in envs:
        make_env(env_id, env_kwargs).close()
        policy_factory(args.policy, env_id, {})
    records = []
    for env_id in envs:
        try:
            records.append(soak.soak(env_id, args.steps, policy=args.policy, seed=args.seed, env_kwargs=env_kwargs,
                                     progress=not args.quiet))
        except (TypeError, ValueError) as e:
            raise CLIError(f"{env_id}: {e}") from None
    table = soak.markdown(records)
    print(table)
    if args.json:
        write_json(args.json, {"soak": records})
        print(f"wrote {args.json}")
    if args.md:
        with open(args.md, "w") as fh:
            fh.write(table + "\n")
        print(f"wrote {args.md}")
    bad = sum(r["nonfinite_observations"] + r["nonfinite_rewards"] + r["exceptions"] + r["observations_outside_space"]
              for r in records)
    return 1 if bad else 0


def cmd_rollout(args) -> int:
    env_kwargs = parse_json_arg("--env-kwargs", args.env_kwargs)
    policy_kwargs = parse_json_arg("--policy-kwargs", args.policy_kwargs)
    if args.steps < 1:
        raise CLIError(f"--steps must be a positive integer, got {args.steps}")
    env = make_env(args.env, env_kwargs)
    policy = build_policy(args.policy, args.env, env, policy_kwargs)
    obs, _ = env.reset(seed=args.seed)
    policy.reset(seed=args.seed)
    episodes, ret, returns = 0, 0.0, []
    t0 = time.perf_counter()
    for _ in range(args.steps):
        obs, reward, terminated, truncated, info = env.step(policy.act(obs))
        ret += float(reward)
        if terminated or truncated:
            episodes += 1
            returns.append(ret)
            ret = 0.0
            obs, _ = env.reset()
            policy.reset(seed=None if args.seed is None else args.seed + episodes)
    elapsed = time.perf_counter() - t0
    env.close()
    sps = args.steps / elapsed
    print(f"{args.env}  policy={args.policy}  steps={args.steps}  episodes_done={episodes}  "
          f"wall={elapsed:.2f}s  steps/s={sps:,.0f}")
    if returns:
        print(f"mean episode return {np.mean(returns):.3f} over {len(returns)} episode(s)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="surg-envs", description=f"surg-envs {surg_envs.__version__}")
    parser.add_argument("--version", action="version", version=f"surg-envs {surg_envs.__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("list", help="list registered environments (or policies)")
    p.add_argument("--policies", action="store_true", help="list policies and the envs each supports")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("rollout", help="run a policy in an env for N steps and print steps per second")
    p.add_argument("--env", required=True, help="env id, e.g. SurgEnvs/TrocarTeleop-v0")
    p.add_argument("--policy", default="random", help="policy name (see 'surg-envs list --policies')")
    p.add_argument("--steps", type=POSITIVE, default=1000)
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--env-kwargs", default=None, help="JSON object of gymnasium.make kwargs")
    p.add_argument("--policy-kwargs", default=None, help="JSON object of policy parameters")
    p.set_defaults(func=cmd_rollout)

    p = sub.add_parser("soak", help="run envs for N steps: NaN, warnings, instability flags, memory growth")
    p.add_argument("--env", nargs="*", default=None, help="env id(s) (default: every registered env)")
    p.add_argument("--steps", type=POSITIVE, default=100_000, help="control steps per env")
    p.add_argument("--policy", default="random", help="policy name (default: random)")
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--env-kwargs", default=None, help="JSON object of gymnasium.make kwargs")
    p.add_argument("--json", default=None, help="write the results JSON here")
    p.add_argument("--md", default=None, help="write the markdown table here")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_soak)

    p = sub.add_parser("evaluate", help="evaluate a policy over episodes: metrics table, JSON, plot")
    p.add_argument("--env", default=None, help="env id (or env_id in --config)")
    p.add_argument("--policy", default=None, help="policy name (see 'surg-envs list --policies')")
    p.add_argument("--episodes", type=POSITIVE, default=5)
    p.add_argument("--seed", type=SEED, default=0, help="episode i uses seed S+i for env and policy")
    p.add_argument("--env-kwargs", default=None, help="JSON object of gymnasium.make kwargs (overrides --config)")
    p.add_argument("--policy-kwargs", default=None, help="JSON object of policy parameters (overrides --config)")
    p.add_argument("--config", default=None, help="YAML file or named config with env_id/env_kwargs/policy_kwargs")
    p.add_argument("--json", default=None, help="write the result JSON here")
    p.add_argument("--plot", default=None, help="write the first episode's time series plot here (PNG)")
    p.add_argument("--quiet", action="store_true", help="no per-episode progress lines")
    p.add_argument("--device", default=None, choices=("auto", "cpu", "cuda"), help="torch device for sb3:DIR")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("train", help="train a Stable-Baselines3 agent (needs the rl extra)")
    p.add_argument("--env", default=None, help="env id (not needed with --algo bc: the dataset names it)")
    p.add_argument("--algo", required=True, help="ppo, sac, td3, or bc (behaviour cloning from --dataset)")
    p.add_argument("--config", default=None, help="zoo-format YAML (default: configs/agents/<algo>.yml)")
    p.add_argument("--seed", type=SEED, default=None, help="seed (default 0; on --resume: the run's)")
    p.add_argument("--timesteps", type=POSITIVE, default=None, help="env steps (default: the config's n_timesteps)")
    p.add_argument("--n-envs", type=POSITIVE, default=None, help="parallel envs (default: the config's n_envs)")
    p.add_argument("--keep-checkpoints", type=int_at_least(0), default=3,
                   help="checkpoints to keep, newest first (0: all; default 3)")
    p.add_argument("--out", default=None, help="run directory (default: runs/<env>_<algo>_s<seed>)")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue an interrupted run")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing run in --out (only the files a run writes; yours stay)")
    p.add_argument("--env-kwargs", default=None, help="JSON object of gymnasium.make kwargs")
    p.add_argument("--vec", choices=("dummy", "subproc", "native"), default=None,
                   help="vector env: SB3 DummyVecEnv (default), SubprocVecEnv, or the env's native vector env")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--device", default=None, choices=("auto", "cpu", "cuda"),
                   help="torch device (default: the config's device:, else auto = cuda if available)")
    p.add_argument("--residual-on", default=None, metavar="POLICY",
                   help="residual RL: the agent's action (scaled) is added to this reference controller's")
    p.add_argument("--residual-scale", type=float, default=None,
                   help="largest residual correction, as a fraction of the action range (default 0.1)")
    p.add_argument("--residual-policy-kwargs", default=None, help="JSON object of the base controller's parameters")
    p.add_argument("--residual-memory", default=None, metavar="BLOCK[,BLOCK]",
                   help="residual: also give the agent the mean of these observation blocks (obs_layout names, "
                        "e.g. ft_force,ft_torque) over the episode's first observations")
    p.add_argument("--residual-memory-steps", type=int, default=None, metavar="K",
                   help="residual memory: average the first K observations (default 10)")
    p.add_argument("--dataset", default=None, help="Minari dataset id for --algo bc")
    p.add_argument("--bc-episodes", type=POSITIVE, default=None, help="bc: use the dataset's first N episodes (all)")
    p.add_argument("--epochs", type=POSITIVE, default=None, help="bc: passes over the data (agents/bc.py default)")
    p.add_argument("--zoo-log-folder", default=None, metavar="LOGS",
                   help="also write the run in rl-zoo3's layout LOGS/<algo>/<EnvName>_<n>/")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("collect", help="record a Minari dataset of a policy's episodes (needs the datasets extra)")
    p.add_argument("--env", default=None, help="env id (or env_id in --config)")
    p.add_argument("--policy", default=None, help="policy name or sb3:DIR (a surg-envs or rl-zoo3 run)")
    p.add_argument("--episodes", type=POSITIVE, default=10)
    p.add_argument("--dataset-id", required=True, help="NAMESPACE/NAME-vK, e.g. surgenvs/trocar-hybrid_ls-v0")
    p.add_argument("--seed", type=SEED, default=0, help="episode i uses seed S+i for env and policy")
    p.add_argument("--env-kwargs", default=None, help="JSON object of gymnasium.make kwargs (overrides --config)")
    p.add_argument("--policy-kwargs", default=None, help="JSON object of policy parameters (overrides --config)")
    p.add_argument("--config", default=None, help="YAML file or named config with env_id/env_kwargs/policy_kwargs")
    p.add_argument("--device", default=None, choices=("auto", "cpu", "cuda"), help="torch device for sb3:DIR")
    p.add_argument("--overwrite", action="store_true", help="replace an existing dataset of that id")
    p.add_argument("--quiet", action="store_true", help="no per-episode progress lines")
    p.set_defaults(func=cmd_collect)

    p = sub.add_parser("configs", help="where the shipped configs are (path) or which there are (list)")
    p.add_argument("action", choices=("path", "list"), nargs="?", default="path")
    p.set_defaults(func=cmd_configs)

    p = sub.add_parser("benchmark", help="reference controllers vs trained agents over seeds: table, JSON, curves")
    p.add_argument("--envs", nargs="*", default=None)
    p.add_argument("--algos", nargs="*", default=None, help="ppo sac td3 (default: all)")
    p.add_argument("--seeds", type=POSITIVE, default=5, help="training seeds per env and algorithm (default 5)")
    p.add_argument("--budget", choices=("small", "full"), default="small")
    p.add_argument("--timesteps", type=POSITIVE, default=None, help="override the budget (env steps per run)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing runs that differ (default: reuse finished runs, resume unfinished ones)")
    p.add_argument("--episodes", type=POSITIVE, default=5, help="evaluation episodes per policy")
    p.add_argument("--out", default="benchmark", help="output directory")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="where the runs train: this process, or Ray tasks (needs the cluster extra)")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="--executor ray: an existing Ray cluster (HOST:PORT, ray://HOST:PORT, auto); default: "
                        "a local Ray")
    p.add_argument("--bc-episodes", type=POSITIVE, nargs="*", default=None, metavar="N",
                   help="also clone each env's reference from N demonstration episodes (e.g. 1 10 100)")
    p.add_argument("--device", default=None, choices=("auto", "cpu", "cuda"), help="torch device (default: auto)")
    p.set_defaults(func=cmd_benchmark)

    p = sub.add_parser("reproduce", help="reproduce a paper figure: figure, table, JSON")
    p.add_argument("name", help="krupa-fig3, duindam-fig3, duindam-fig4 or heart-comparison")
    p.add_argument("--out", default="results", help="output directory (default: results/)")
    p.add_argument("--episodes", type=POSITIVE, default=3, help="episodes (noise seeds) per cell")
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--robustness", action="store_true", help="add the robustness rows (noise, friction, g and d)")
    p.add_argument("--env", default=None, help="env version to reproduce on, where the reproduction offers several "
                                               "(krupa-fig3: SurgEnvs/TrocarTeleop-v0 (default) or -v1)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("bench", help="performance benchmark: env throughput, raw physics, vector envs, rendering, act()")
    p.add_argument("--quick", action="store_true", help="a few hundred steps per env: proves it works, not timing")
    p.add_argument("--envs", nargs="*", default=None, help="env ids (default: every registered env)")
    p.add_argument("--steps", type=POSITIVE, default=None,
                   help="env steps per repeat (default: 20000, 300 with --quick)")
    p.add_argument("--repeats", type=POSITIVE, default=None, help="repeats (default: 3, 1 with --quick)")
    p.add_argument("--json", default=None, help="write results JSON here")
    p.add_argument("--md", default=None, help="write the markdown table here")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_bench)
    for sp in sub.choices.values():  # every option's help shows its default
        sp.formatter_class = DefaultsHelpFormatter
        for action in sp._actions:
            if action.help is None and DefaultsHelpFormatter.shows_default(action):
                action.help = ""
    return parser


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Appends ``(default: X)`` to an option's help unless the help already states its default or there is none
    worth showing (None, False)."""

    @staticmethod
    def shows_default(action) -> bool:
        d = action.default
        return d is not None and d is not False and d != argparse.SUPPRESS and action.option_strings != []

    def _format_action(self, action):
        if action.help == "" and self.shows_default(action):
            action.help = "(default: %(default)s)"
        return super()._format_action(action)

    def _get_help_string(self, action):
        text = action.help or ""
        if self.shows_default(action) and "default" not in text:
            text += " (default: %(default)s)"
        return text


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse's one-line error is printed: return its status (--help/--version exit)
        if e.code in (0, None):
            raise
        return e.code if isinstance(e.code, int) else 2
    global _CURRENT_ARGS
    _CURRENT_ARGS = args
    try:
        return args.func(args)
    except (CLIError, ValueError) as e:  # user errors: one line (the project's checks raise one-line ValueErrors)
        print(f"surg-envs {args.command}: error: {str(e).splitlines()[0] if str(e) else type(e).__name__}",
              file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (| head): stop quietly, no traceback
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 141
    except KeyboardInterrupt:
        print(f"surg-envs {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
