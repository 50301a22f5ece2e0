"""Evaluating a run's checkpoints: one at a time, as the training loop does (`eval.every`), against
all of them in one batched program, as `--deferred-eval` does, side by side in one run.

    python benchmarks/checkpoint_batching.py                       # CPU: short horizon
    python benchmarks/checkpoint_batching.py --horizon 1000        # GPU: the tables' episodes

Both ways run the same policies (`--checkpoints` x `--seeds` agent states, freshly initialised:
the cost of a step does not depend on the weights) on the same episodes; the loop's way is
`--checkpoints` calls of one program over `--seeds` policies, the deferred way one call of one
program over all of them. Every episode runs the horizon (termination off), so an untrained policy
costs what a trained one does. Compile time is reported apart; the ratio is of run times.
`--runs R` stacks R runs (a grouped row: 3 datasets of one env) into both ways.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_edp.run import runinfo

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from mjx_edp.agents import make_agent  # noqa: E402
from mjx_edp.diffusion.samplers import SamplingConfig  # noqa: E402
from mjx_edp.envs import make  # noqa: E402
from mjx_edp.eval.evaluator import make_evaluator, over_policies  # noqa: E402


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="walker2d", choices=["hopper", "walker2d", "halfcheetah"])
    p.add_argument("--agent", default="edp_td3", help="edp_td3 (EAS) or td3bc (its actor)")
    p.add_argument("--checkpoints", type=int, default=10)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--runs", type=int, default=1, help="runs stacked in both ways (a grouped row)")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--horizon", type=int, default=None, help="steps per episode (CPU: 10)")
    p.add_argument("--backend", default="auto", choices=["auto", "mjx", "c"])
    p.add_argument("--candidates", type=int, default=50)
    p.add_argument("--nfe", type=int, default=15)
    p.add_argument("--out", default=None, help="write the results as JSON here")
    return p.parse_args(argv)


def main(argv=None) -> dict:
    args = parse_args(argv)
    on_cpu = jax.default_backend() == "cpu"
    backend = ("c" if on_cpu else "mjx") if args.backend == "auto" else args.backend
    horizon = args.horizon or (10 if on_cpu else 1000)
    extra = {} if args.env == "halfcheetah" else {"terminate_when_unhealthy": False}
    env = make(args.env, backend=backend, episode_length=horizon, **extra)
    agent = make_agent(args.agent)
    obs_dim, act_dim = env.observation_size, env.action_size
    sampling = None
    if args.agent != "td3bc":
        sampling = SamplingConfig(nfe=args.nfe, num_candidates=args.candidates)
    per_call = args.seeds * args.runs  # the policies of one of the loop's evaluations
    total = per_call * args.checkpoints
    keys = jax.random.split(jax.random.PRNGKey(0), total)
    states = jax.vmap(lambda k: agent.init(k, obs_dim, act_dim))(keys)
    eval_keys = jax.random.split(jax.random.PRNGKey(1), total)
    block = 25 if on_cpu else None
    evaluate = make_evaluator(env, agent.act, sampling, args.episodes, policy_block=block)
    device = f"{jax.devices()[0].device_kind} ({jax.default_backend()}, {os.cpu_count()} cores)"
    print(
        f"device: {device}; {args.env}, physics {backend}, horizon {horizon}, {args.agent}"
        + (f" EAS-{args.candidates} over DPM-Solver {args.nfe}" if sampling else "")
        + f"; {args.checkpoints} checkpoints x {per_call} policies x {args.episodes} episodes"
    )

    def part(tree, lo, hi):
        return jax.tree.map(lambda x: x[lo:hi], tree)

    def compiled(n):
        t = time.perf_counter()
        fn = over_policies(evaluate).lower(part(states, 0, n), eval_keys[:n]).compile()
        return fn, time.perf_counter() - t

    one, compile_one = compiled(per_call)
    every, compile_all = compiled(total)
    jax.block_until_ready(one(part(states, 0, per_call), eval_keys[:per_call]))  # warm
    t = time.perf_counter()
    steps_loop = 0.0
    for c in range(args.checkpoints):  # the loop: one evaluation per checkpoint, results to host
        lo = c * per_call
        out = jax.device_get(one(part(states, lo, lo + per_call), eval_keys[lo : lo + per_call]))
        steps_loop += float(np.sum(out["lengths"]))
    loop_s = time.perf_counter() - t
    jax.block_until_ready(every(states, eval_keys))  # warm
    t = time.perf_counter()
    out = jax.device_get(every(states, eval_keys))
    batched_s = time.perf_counter() - t
    steps_batched = float(np.sum(out["lengths"]))
    same = bool(np.allclose(steps_loop, steps_batched))
    result = {
        **runinfo.provenance(__file__, argv),
        "benchmark": "checkpoint_batching",
        "device": device,
        "jax": jax.__version__,
        "env": args.env,
        "backend": backend,
        "agent": args.agent,
        "sampling": None if sampling is None else f"EAS-{args.candidates}, DPM-Solver {args.nfe}",
        "horizon": horizon,
        "checkpoints": args.checkpoints,
        "policies_per_evaluation": per_call,
        "episodes": args.episodes,
        "loop": {
            "seconds": round(loop_s, 3),
            "compile_s": round(compile_one, 2),
            "env_steps_per_s": round(steps_loop / loop_s, 1),
        },
        "batched": {
            "seconds": round(batched_s, 3),
            "compile_s": round(compile_all, 2),
            "env_steps_per_s": round(steps_batched / batched_s, 1),
        },
        "env_steps": steps_batched,
        "same_env_steps": same,
        "ratio_loop_over_batched": round(loop_s / batched_s, 2),
    }
    print(
        f"loop    ({args.checkpoints} programs of {per_call} policies): {loop_s:8.2f} s, "
        f"{steps_loop / loop_s:10.0f} env-steps/s (compile {compile_one:.1f} s)"
    )
    print(
        f"batched (1 program of {total} policies):  {batched_s:8.2f} s, "
        f"{steps_batched / batched_s:10.0f} env-steps/s (compile {compile_all:.1f} s)"
    )
    print(f"ratio loop / batched run time: {loop_s / batched_s:.2f}x")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=2)
    return result


if __name__ == "__main__":
    jnp.zeros(())  # initialise the backend before timing anything
    main()
