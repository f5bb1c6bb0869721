"""The ``surg-envs`` command: ``list``, ``rollout``, ``evaluate``, ``reproduce``, ``bench``, ``train`` and
``benchmark`` (``surg-envs COMMAND --help`` for each). User errors are one line on stderr with exit status 2."""

from __future__ import annotations

import argparse
import json
import sys
import time

import gymnasium as gym
import numpy as np

import surg_envs
from baselines import registry
from surg_envs.registration import describe, env_ids


class CLIError(Exception):
    """A user error: printed as one line, exit status 2."""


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
        from agents.sb3_policy import SB3Policy
        from agents.train import read_run

        try:
            read_run(run_dir)
        except ValueError as e:
            raise CLIError(str(e)) from None

        def make_sb3(env):
            try:
                return SB3Policy(env.observation_space, env.action_space, run_dir=run_dir, env_id=env_id)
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
    factory = policy_factory(policy, env_id, policy_kwargs)
    if not policy.startswith("sb3:"):
        env_kwargs = {**registry.env_kwargs_for(policy, env_id), **env_kwargs}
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
    results = benchmark.run(quick=args.quick, envs=envs, progress=not args.quiet)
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

    if args.algo not in ALGOS:
        raise CLIError(f"unknown algorithm {args.algo!r}; available: {', '.join(ALGOS)}")
    require_envs(args.env)
    for name in ("timesteps", "n_envs"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise CLIError(f"--{name.replace('_', '-')} must be a positive integer, got {v}")
    try:
        info = train(args.env, args.algo, config=args.config, seed=args.seed, timesteps=args.timesteps,
                     n_envs=args.n_envs, out=args.out, resume=args.resume, overwrite=args.overwrite,
                     env_kwargs=parse_json_arg("--env-kwargs", args.env_kwargs), progress=not args.quiet)
    except ValueError as e:
        raise CLIError(str(e)) from None
    print(f"trained {info['algo']} on {info['env_id']} for {info['timesteps_done']:,} steps in "
          f"{info['wall_time_s']:.1f} s ({info['steps_per_s']:,.0f} steps/s): {info['run_dir']}")
    print(f"evaluate it with: surg-envs evaluate --env {info['env_id']} --policy sb3:{info['run_dir']}")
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
    try:
        paths = run_benchmark(envs, algos, seeds=args.seeds, budget=args.budget, out_dir=args.out,
                              episodes=args.episodes, progress=not args.quiet, timesteps=args.timesteps)
    except ValueError as e:
        raise CLIError(str(e)) from None
    print(open(paths["table"]).read())
    for kind, path in paths.items():
        print(f"wrote {kind}: {path}")
    return 0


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
    parser = argparse.ArgumentParser(prog="surg-envs", description=f"surg-envs {surg_envs.__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("list", help="list registered environments (or policies)")
    p.add_argument("--policies", action="store_true", help="list policies and the envs each supports")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("rollout", help="run a policy in an env for N steps and print steps per second")
    p.add_argument("--env", required=True, help="env id, e.g. SurgEnvs/TrocarTeleop-v0")
    p.add_argument("--policy", default="random", help="policy name (see 'surg-envs list --policies')")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--env-kwargs", default=None, help="JSON object of gymnasium.make kwargs")
    p.add_argument("--policy-kwargs", default=None, help="JSON object of policy parameters")
    p.set_defaults(func=cmd_rollout)

    p = sub.add_parser("evaluate", help="evaluate a policy over episodes: metrics table, JSON, plot")
    p.add_argument("--env", default=None, help="env id (or env_id in --config)")
    p.add_argument("--policy", default=None, help="policy name (see 'surg-envs list --policies')")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--seed", type=int, default=0, help="episode i uses seed S+i for env and policy")
    p.add_argument("--env-kwargs", default=None, help="JSON object of gymnasium.make kwargs (overrides --config)")
    p.add_argument("--policy-kwargs", default=None, help="JSON object of policy parameters (overrides --config)")
    p.add_argument("--config", default=None, help="YAML file or named config with env_id/env_kwargs/policy_kwargs")
    p.add_argument("--json", default=None, help="write the result JSON here")
    p.add_argument("--plot", default=None, help="write the first episode's time series plot here (PNG)")
    p.add_argument("--quiet", action="store_true", help="no per-episode progress lines")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("train", help="train a Stable-Baselines3 agent (needs the rl extra)")
    p.add_argument("--env", required=True)
    p.add_argument("--algo", required=True, help="ppo, sac or td3")
    p.add_argument("--config", default=None, help="zoo-format YAML (default: configs/agents/<algo>.yml)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timesteps", type=int, default=None, help="env steps (default: the config's n_timesteps)")
    p.add_argument("--n-envs", type=int, default=None, help="parallel envs (default: the config's n_envs)")
    p.add_argument("--out", default=None, help="run directory (default: runs/<env>_<algo>_s<seed>)")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue an interrupted run")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run in --out")
    p.add_argument("--env-kwargs", default=None, help="JSON object of gymnasium.make kwargs")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("benchmark", help="reference controllers vs trained agents over seeds: table, JSON, curves")
    p.add_argument("--envs", nargs="*", default=None)
    p.add_argument("--algos", nargs="*", default=None, help="ppo sac td3 (default: all)")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--budget", choices=("small", "full"), default="small")
    p.add_argument("--timesteps", type=int, default=None, help="override the budget (env steps per run)")
    p.add_argument("--episodes", type=int, default=5, help="evaluation episodes per policy")
    p.add_argument("--out", default="benchmark", help="output directory")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_benchmark)

    p = sub.add_parser("reproduce", help="reproduce a paper figure: figure, table, JSON")
    p.add_argument("name", help="krupa-fig3, duindam-fig3, duindam-fig4 or heart-comparison")
    p.add_argument("--out", default="results", help="output directory (default: results/)")
    p.add_argument("--episodes", type=int, default=3, help="episodes (noise seeds) per cell")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--robustness", action="store_true", help="add the robustness rows (noise, friction, g and d)")
    p.add_argument("--env", default=None, help="env version to reproduce on, where the reproduction offers several "
                                               "(krupa-fig3: SurgEnvs/TrocarTeleop-v0 (default) or -v1)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("bench", help="performance benchmark: env throughput, raw physics, vector envs, rendering, act()")
    p.add_argument("--quick", action="store_true", help="a few hundred steps per env: proves it works, not timing")
    p.add_argument("--envs", nargs="*", default=None, help="env ids (default: every registered env)")
    p.add_argument("--json", default=None, help="write results JSON here")
    p.add_argument("--md", default=None, help="write the markdown table here")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except CLIError as e:
        print(f"surg-envs {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
