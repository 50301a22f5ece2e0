"""Env-steps/s of full policy evaluation — EAS over 50 candidates, each drawn with the 15-step
DPM-Solver, plus the physics — batched in one compiled program (`mjx_edp.eval.evaluator`), against,
in the same run, the authors' way: one Gymnasium MuJoCo env stepped in Python with one jitted
policy call (EAS included) per step.

    python benchmarks/eval_throughput.py                                   # CPU: short horizon
    python benchmarks/eval_throughput.py --horizon 1000 --episodes 100,500,1000 --backend mjx  # GPU

The policy is the EDP-TD3 noise net and critics at the paper's size (3 x 256), freshly initialised
(`--run DIR` uses a trained run's latest checkpoint, seed 0): the cost of a step does not depend on
the weights. Env-steps count live episode steps only (finished episodes are masked, not counted).
On CPU `--horizon` is kept short because every evaluation step costs the same: the rate is
steady-state from the first step. Compile time is reported apart from run time.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import numpy as np

from mjx_edp.run import runinfo

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from mjx_edp.agents import make_agent  # noqa: E402
from mjx_edp.diffusion.samplers import SamplingConfig  # noqa: E402
from mjx_edp.envs import make  # noqa: E402
from mjx_edp.eval.evaluator import make_evaluator  # noqa: E402
from mjx_edp.eval.gym_check import gym_rollouts  # noqa: E402


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="hopper", choices=["hopper", "walker2d", "halfcheetah"])
    p.add_argument("--episodes", default="100,500,1000")
    p.add_argument("--horizon", type=int, default=None, help="steps per episode (CPU: 10)")
    p.add_argument("--backend", default="auto", choices=["auto", "mjx", "c"])
    p.add_argument("--candidates", type=int, default=50)
    p.add_argument("--nfe", type=int, default=15)
    p.add_argument("--policy-block", type=int, default=None, help="default: 25 on CPU, all on GPU")
    p.add_argument("--sequential-steps", type=int, default=300)
    p.add_argument("--repeats", type=int, default=2, help="timed runs per size (best kept)")
    p.add_argument("--run", default=None, help="a training run dir: use its latest checkpoint")
    p.add_argument(
        "--allow-termination",
        action="store_true",
        help="let episodes end when the hopper/walker falls (default: every episode runs the "
        "whole horizon, so an untrained policy costs what a good one does)",
    )
    p.add_argument("--out", default=None, help="write the results as JSON here")
    return p.parse_args(argv)


def policy(args, obs_dim, act_dim):
    if args.run:
        from mjx_edp.run.checkpoint import load_policy

        pol = load_policy(args.run)
        return pol.agent, pol.seed_state(0), pol.config.env.name
    agent = make_agent("edp_td3")
    return agent, agent.init(jax.random.PRNGKey(0), obs_dim, act_dim), args.env


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def main(argv=None):
    args = parse_args(argv)
    on_cpu = jax.default_backend() == "cpu"
    backend = ("c" if on_cpu else "mjx") if args.backend == "auto" else args.backend
    horizon = args.horizon or (10 if on_cpu else 1000)
    probe = make(args.env)
    agent, state, env_name = policy(args, probe.observation_size, probe.action_size)
    sampling = SamplingConfig(nfe=args.nfe, num_candidates=args.candidates)
    # The evaluator's loop stops once every episode has ended; an untrained hopper falls within
    # ~15 steps, which would time a few dozen steps, not `horizon`. Same physics and policy cost
    # per step either way.
    full = not args.allow_termination and env_name != "halfcheetah"
    extra = {"terminate_when_unhealthy": False} if full else {}
    env = make(env_name, backend=backend, episode_length=horizon, **extra)
    device = f"{jax.devices()[0].device_kind} ({jax.default_backend()}, {os.cpu_count()} cores)"
    print(
        f"device: {device}; env {env_name}, physics backend {backend}, horizon {horizon}"
        + (" (termination off: every episode runs the horizon)" if full else "")
    )
    print(f"policy: EAS-{args.candidates} over DPM-Solver {args.nfe} NFE, hidden 3x256")

    # Policy FLOPs per env step (XLA's count for one observation): both ways do the same
    # arithmetic per step, so on a compute-bound CPU the ratio is bounded by achieved FLOP/s.
    one = jax.jit(lambda s, o, k: agent.act(s, o, k, sampling))
    cost = one.lower(
        state, np.zeros((1, probe.observation_size), np.float32), jax.random.PRNGKey(0)
    )
    cost = cost.compile().cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    flops = float(cost.get("flops", float("nan"))) if cost else float("nan")
    print(f"policy: {flops / 1e9:.3f} GFLOP per env step (XLA cost analysis)")

    # The authors' way: one env, Python loop, a jitted per-step policy call.
    seq = gym_rollouts(
        env_name,
        1000,
        agent.act,
        state,
        sampling,
        episodes=10**6,
        max_env_steps=args.sequential_steps,
    )
    seq_rate = seq["env_steps"] / seq["seconds"]
    print(
        f"sequential gymnasium loop: {seq['env_steps']} steps in {seq['seconds']:.2f} s "
        f"= {seq_rate:.1f} env-steps/s ({seq_rate * flops / 1e9:.0f} GFLOP/s)"
    )

    rows = []
    for n in [int(x) for x in args.episodes.split(",")]:
        block = args.policy_block or (25 if on_cpu else None)
        evaluate = jax.jit(make_evaluator(env, agent.act, sampling, n, policy_block=block))
        t = time.perf_counter()
        fn = evaluate.lower(state, jax.random.PRNGKey(0)).compile()
        compile_s = time.perf_counter() - t
        best = None
        for r in range(args.repeats):
            t = time.perf_counter()
            out = jax.block_until_ready(fn(state, jax.random.PRNGKey(r)))
            dt = time.perf_counter() - t
            steps = float(np.sum(out["lengths"]))
            if best is None or steps / dt > best[0] / best[1]:
                best = (steps, dt)
        rate = best[0] / best[1]
        rows.append(
            dict(
                episodes=n,
                env_steps=best[0],
                seconds=best[1],
                env_steps_per_s=rate,
                compile_s=compile_s,
                ratio_vs_sequential=rate / seq_rate,
            )
        )
        print(
            f"batched {n:5d} episodes: {best[0]:8.0f} live env-steps in {best[1]:7.2f} s = "
            f"{rate:9.1f} env-steps/s  ({rate / seq_rate:6.1f}x sequential, "
            f"{rate * flops / 1e9:.0f} GFLOP/s; compile {compile_s:.1f} s)"
        )
        if not on_cpu or horizon >= 1000:
            print(
                f"    -> {n} episodes x {horizon} steps would take "
                f"{n * horizon / rate:.1f} s at this rate"
            )
    bound = None
    if on_cpu:
        # The ceiling of any batching on a compute-bound CPU: both ways do the same FLOPs per
        # step, so the ratio cannot exceed (matmul roofline) / (the sequential loop's GFLOP/s).
        sys.path.insert(0, os.path.dirname(__file__))
        from train_step import matmul_chain

        run, chain_flops = matmul_chain(1250, [(256, 256)] * 3, 20)
        best_s = min(_timed(run) for _ in range(5))
        roofline = chain_flops / best_s / 1e9
        bound = roofline / (seq_rate * flops / 1e9)
        print(
            f"matmul roofline {roofline:.0f} GFLOP/s (1250 x 256 chain): no batching of this "
            f"policy can beat the sequential loop by more than {bound:.2f}x on this machine"
        )
    result = dict(
        **runinfo.provenance(__file__, argv),
        device=device,
        env=env_name,
        backend=backend,
        horizon=horizon,
        full_length_episodes=full or env_name == "halfcheetah",
        candidates=args.candidates,
        policy_flops=flops,
        nfe=args.nfe,
        jax=jax.__version__,
        sequential=dict(
            env_steps=seq["env_steps"], seconds=seq["seconds"], env_steps_per_s=seq_rate
        ),
        batched=rows,
        cpu_ratio_bound_at_roofline=bound,
    )
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=2)
    return result


if __name__ == "__main__":
    main()
