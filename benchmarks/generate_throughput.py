"""Dataset-generation throughput: transitions/s of the collector (policy + physics + recording),
and the time for 1M transitions, with the device named.

    python benchmarks/generate_throughput.py                           # CPU: backend c, batch 64
    python benchmarks/generate_throughput.py --num-envs 4096 --transitions 2000000  # GPU (mjx)

Cases: `random` (uniform actions), `mlp` (the 2 x 256 tanh-Gaussian behaviour policy, random
weights: the same compute as a trained one), `antmaze` (planner + controller + noise, large maze).
Each case is compiled and warmed with one chunk first (compile time printed apart), then timed
on `--transitions` rows through `Collector.run` (the host copy and flattening included). Targets:
1M transitions (a D4RL dataset's size) in <= 10 min on 2 CPU cores, <= 1 min on one GPU.
"""

from __future__ import annotations

import argparse
import json
import time


def run_case(case: str, env_name: str, args) -> dict:
    import jax

    from mjx_edp import envs
    from mjx_edp.data.generate import antmaze, collector, default_backend, policy

    backend = args.backend or default_backend()
    kw = {"backend": backend}
    if env_name == "ant_maze":
        kw.update(maze="large", start_mode="multi", goal_mode="diverse", terminate_at_goal=False)
        kw["episode_length"] = 1000
    env = envs.make(env_name, **kw)
    obs_dim, act_dim = env.observation_size, env.action_size
    observe = collector.default_observe
    if case == "random":
        fn, params = collector.uniform_policy(act_dim), None
    elif case == "mlp":
        fn = policy.sample_action
        params = policy.init_params(jax.random.PRNGKey(0), obs_dim, act_dim)
    else:
        planner = antmaze.Planner.for_maze("large")
        fn = antmaze.make_collection_policy(planner, policy.sample_action)
        params = policy.init_params(jax.random.PRNGKey(0), antmaze.CONTROLLER_INPUT_DIM, act_dim)
        observe = antmaze.observe_with_goal
    chunk = min(1000, max(64, args.transitions // (8 * args.num_envs)))
    col = collector.Collector(env, fn, num_envs=args.num_envs, chunk_steps=chunk, observe=observe)
    t0 = time.perf_counter()
    col.run(params, 1, seed=1, progress=False)  # compiles reset + chunk, runs >= one chunk
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    data = col.run(params, args.transitions, seed=0, progress=False)
    wall = time.perf_counter() - t0
    rows = len(data["rewards"])
    stepped = col.last_env_steps
    rate = rows / wall
    return {
        "case": case,
        "env": env_name,
        "backend": backend,
        "num_envs": args.num_envs,
        "chunk_steps": chunk,
        "transitions": rows,
        "env_steps_simulated": stepped,
        "compile_and_first_chunk_s": round(compile_s, 2),
        "seconds": round(wall, 2),
        "transitions_per_s": round(rate, 1),
        "env_steps_per_s": round(stepped / wall, 1),
        "minutes_per_1M_extrapolated": round(1e6 / rate / 60, 2),
    }


def _timed_case(case: str, env_name: str, args) -> dict:
    """`run_case` with the policy where the generator puts it (`policy_device`)."""
    import jax

    from mjx_edp.data.generate import default_backend, policy_device

    with jax.default_device(policy_device(args.backend or default_backend())):
        return run_case(case, env_name, args)


def main(argv=None) -> int:
    import jax

    from mjx_edp.data.generate import device_name

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cases", default="hopper:random,hopper:mlp,ant_maze:antmaze")
    p.add_argument("--transitions", type=int, default=200_000)
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--backend", choices=["mjx", "c"], default=None)
    p.add_argument(
        "--baseline-backend",
        choices=["mjx", "c"],
        default=None,
        help="also time each case with this backend on the same machine and print the ratio "
        "(on a GPU: c, MuJoCo C on the CPU cores, what the results runs generate with)",
    )
    p.add_argument("--baseline-num-envs", type=int, default=64)
    p.add_argument("--baseline-transitions", type=int, default=200_000)
    p.add_argument("--out", default=None, help="write the results as JSON here (after each case)")
    args = p.parse_args(argv)
    from mjx_edp.run import runinfo  # imports jax: after the flags are set

    summary = {
        **runinfo.provenance(__file__, argv),
        "device": device_name(),
        "cpu_count": __import__("os").cpu_count(),
        "jax": jax.__version__,
        "results": [],
    }
    results = summary["results"]
    for item in args.cases.split(","):
        env_name, case = item.split(":")
        r = _timed_case(case, env_name, args)
        print(json.dumps(r), flush=True)
        if args.baseline_backend:
            base = argparse.Namespace(
                **{
                    **vars(args),
                    "backend": args.baseline_backend,
                    "num_envs": args.baseline_num_envs,
                    "transitions": args.baseline_transitions,
                }
            )
            r["baseline"] = _timed_case(case, env_name, base)
            r["ratio_vs_baseline"] = round(
                r["transitions_per_s"] / r["baseline"]["transitions_per_s"], 2
            )
            print(json.dumps(r["baseline"]), flush=True)
        results.append(r)
        if args.out:  # after every case: a run stopped early keeps what it measured
            with open(args.out, "w") as f:
                json.dump(summary, f, indent=2)
    print(f"device: {summary['device']}")
    for r in results:
        line = (
            f"  {r['env']:>9s} {r['case']:>7s} [{r['backend']}, batch {r['num_envs']}]: "
            f"{r['transitions_per_s']:>9.0f} transitions/s -> 1M in "
            f"{r['minutes_per_1M_extrapolated']:.2f} min ({'measured' if r['transitions'] >= 1_000_000 else 'extrapolated'} from {r['transitions']})"
        )
        if "baseline" in r:
            b = r["baseline"]
            line += (
                f"; ratio {r['ratio_vs_baseline']:.2f}x vs {b['backend']} batch {b['num_envs']} "
                f"on the same machine ({b['transitions_per_s']:.0f} transitions/s)"
            )
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
