"""Evaluation with and without compaction (`mjx_edp.eval.evaluator`), side by side in one run:
the same episodes, once in one batch that steps until the longest has ended, once in stages of
shrinking batches that set the ended episodes aside (synthetic mode: also once with the stages
stopped at one whole policy block, as before the sub-block stages).

    python benchmarks/eval_compaction.py --out benchmarks/results/eval_compaction_cpu.json
    python benchmarks/eval_compaction.py --episodes 100 --horizon 1000 --mean-length 200
    python benchmarks/eval_compaction.py --run runs/hopper-medium-replay__edp_iql --step 100000

What a mediocre policy costs: each episode's length is drawn at reset, exponential with mean
`--mean-length`, capped at `--horizon` (hopper-medium-replay EDP-IQL at 100k steps evaluated to a
mean of 204 steps in a 1000-step loop; the env's own termination is off), so that a freshly
initialised policy - whose cost per step is a trained one's - gives the episode lengths of a
half-trained one. Policy: EDP-TD3 at the paper's size (3 x 256), EAS-50 over the 15-step
DPM-Solver; physics: MuJoCo C on CPU, MJX on a GPU. All ways return the same episodes (checked
here). Env-steps count live steps only; compile time is reported apart.

`--run DIR` instead evaluates a training run's checkpoint (`--step`, default its last), all its
seeds in one program as the training loop does, with its own evaluation keys and episode lengths:
the case the synthetic lengths stand for.
"""

from __future__ import annotations

import argparse
import dataclasses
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
from mjx_edp.eval.evaluator import make_evaluator, stage_sizes  # noqa: E402


class DrawnLengths:
    """`env` with each episode ending after a length drawn at reset (Exp(mean), in [1, horizon])."""

    def __init__(self, env, mean: float, horizon: int):
        self.env, self.mean, self.episode_length = env, mean, horizon

    def reset(self, key):
        k_env, k_len = jax.random.split(key)
        s = self.env.reset(k_env)
        end = jnp.ceil(jax.random.exponential(k_len) * self.mean)
        end = jnp.clip(end, 1, self.episode_length).astype(jnp.int32)
        return s.replace(info={**s.info, "end_at": end, "t": jnp.zeros((), jnp.int32)})

    def step(self, s, a):
        ns = self.env.step(s, a)
        t = s.info["t"] + 1
        done = (t >= s.info["end_at"]).astype(jnp.float32)
        info = {**ns.info, "end_at": s.info["end_at"], "t": t}
        return ns.replace(done=done, truncation=jnp.zeros_like(done), info=info)


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="hopper", choices=["hopper", "walker2d"])
    p.add_argument("--episodes", type=int, default=None, help="default 100 (--run: the run's)")
    p.add_argument("--horizon", type=int, default=1000)
    p.add_argument("--mean-length", type=float, default=200.0)
    p.add_argument("--policy-block", type=int, default=None, help="default: 25 on CPU, all on GPU")
    p.add_argument("--repeats", type=int, default=1, help="timed runs per way (best kept)")
    p.add_argument("--run", default=None, help="a training run dir: evaluate its checkpoint")
    p.add_argument("--step", type=int, default=None, help="with --run: which checkpoint")
    p.add_argument("--out", default=None, help="write the results as JSON here")
    return p.parse_args(argv)


def on_run(args, device: str) -> dict:
    """Both ways on a run's checkpoint: `batch.evaluate_runs` with `eval.compact` off and on."""
    from mjx_edp.eval import batch

    run = batch.load_run(args.run, "last" if args.step is None else [args.step])
    episodes = args.episodes or run.config.eval.episodes
    rows, scores = {}, {}
    print(f"device: {device}; {args.run} at step {run.steps[0]}, {episodes} episodes per seed")
    for name, compact in (("one_batch", False), ("compacted", True)):
        ev = dataclasses.replace(run.config.eval, compact=compact)
        one = dataclasses.replace(run, config=dataclasses.replace(run.config, eval=ev))
        res, timing = batch.evaluate_runs([one], episodes)
        scores[name] = res[0]["scores"]
        rows[name] = dict(
            seconds=timing["run_s"],
            env_steps=timing["env_steps"],
            env_steps_per_s=timing["env_steps"] / timing["run_s"],
            compile_s=timing["compile_s"],
        )
        print(
            f"{name:10s}: {timing['env_steps']:8.0f} live env-steps in {timing['run_s']:7.2f} s "
            f"(compile {timing['compile_s']:.1f} s); normalized score {scores[name].mean():.1f}"
        )
    same = bool(np.allclose(scores["one_batch"], scores["compacted"], rtol=1e-5, atol=1e-4))
    ratio = rows["one_batch"]["seconds"] / rows["compacted"]["seconds"]
    print(f"compacted / one batch: {ratio:.2f}x faster; same episodes: {same}")
    return dict(
        device=device,
        run=args.run,
        step=run.steps[0],
        episodes=episodes,
        seeds=int(scores["one_batch"].shape[1]),
        jax=jax.__version__,
        ways=rows,
        speedup=ratio,
        same_episodes=same,
    )


def main(argv=None):
    args = parse_args(argv)
    on_cpu = jax.default_backend() == "cpu"
    device = f"{jax.devices()[0].device_kind} ({jax.default_backend()}, {os.cpu_count()} cores)"
    result = on_run(args, device) if args.run else synthetic(args, device, on_cpu)
    result = {**runinfo.provenance(__file__, argv), **result}
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=2)
    return result


def policy_step(agent, state, sampling, obs_dim: int, block: int, calls: int = 20) -> dict:
    """One block's policy call with one key for the block (the evaluator before per-episode
    streams) and vmapped with a key per episode (now), alternated: seconds per call each."""
    from mjx_edp.eval.evaluator import _per_episode

    obs = jax.random.normal(jax.random.PRNGKey(2), (block, obs_dim))
    keys = jax.random.split(jax.random.PRNGKey(3), block)
    ways = {
        "one_key": jax.jit(lambda s, o, k: agent.act(s, o, k[0], sampling)),
        "per_episode": jax.jit(_per_episode(agent.act, sampling)),
    }
    best = {}
    for fn in ways.values():
        jax.block_until_ready(fn(state, obs, keys))  # compile
    for _ in range(calls):
        for name, fn in ways.items():
            t = time.perf_counter()
            jax.block_until_ready(fn(state, obs, keys))
            best[name] = min(best.get(name, np.inf), time.perf_counter() - t)
    ratio = best["one_key"] / best["per_episode"]
    print(
        f"policy call on {block} episodes: one key {best['one_key'] * 1e3:.1f} ms, a key per "
        f"episode {best['per_episode'] * 1e3:.1f} ms (ratio {ratio:.2f}; best of {calls})"
    )
    return dict(seconds=best, ratio_one_key_over_per_episode=ratio)


def synthetic(args, device: str, on_cpu: bool) -> dict:
    """The ways side by side on episodes of drawn lengths (module doc)."""
    args.episodes = args.episodes or 100
    block = args.policy_block or (25 if on_cpu else args.episodes)
    base = make(
        args.env,
        backend="c" if on_cpu else "mjx",
        episode_length=args.horizon,
        terminate_when_unhealthy=False,
    )
    env = DrawnLengths(base, args.mean_length, args.horizon)
    agent = make_agent("edp_td3")
    state = agent.init(jax.random.PRNGKey(0), base.observation_size, base.action_size)
    sampling = SamplingConfig(nfe=15, num_candidates=50)
    sizes = stage_sizes(args.episodes, block)
    print(
        f"device: {device}; {args.env}, {args.episodes} episodes, horizon {args.horizon}, "
        f"lengths ~ Exp({args.mean_length:g}); policy blocks of {block}; stages {sizes}"
    )

    rows, outs = {}, {}
    whole = stage_sizes(args.episodes, block, smallest=block)  # before the sub-block stages
    ways = (("one_batch", False, None), ("whole_blocks", True, whole), ("compacted", True, sizes))
    for name, compact, stages in ways:
        evaluate = make_evaluator(
            env, agent.act, sampling, args.episodes, False, block, None, compact, stages
        )
        t = time.perf_counter()
        fn = jax.jit(evaluate).lower(state, jax.random.PRNGKey(0)).compile()
        compile_s = time.perf_counter() - t
        best = None
        for _ in range(args.repeats):
            t = time.perf_counter()
            out = jax.device_get(jax.block_until_ready(fn(state, jax.random.PRNGKey(1))))
            dt = time.perf_counter() - t
            best = dt if best is None else min(best, dt)
        steps = float(np.sum(out["lengths"]))
        outs[name] = out
        rows[name] = dict(
            seconds=best, env_steps=steps, env_steps_per_s=steps / best, compile_s=compile_s
        )
        print(
            f"{name:12s}: {steps:8.0f} live env-steps in {best:7.2f} s = {steps / best:8.1f} "
            f"env-steps/s (compile {compile_s:.1f} s)"
        )
    lengths = outs["one_batch"]["lengths"]
    same = all(
        np.array_equal(lengths, o["lengths"])
        and np.allclose(outs["one_batch"]["returns"], o["returns"], rtol=1e-5)
        for o in outs.values()
    )
    ratio = rows["one_batch"]["seconds"] / rows["compacted"]["seconds"]
    sub = rows["whole_blocks"]["seconds"] / rows["compacted"]["seconds"]
    print(
        f"compacted / one batch: {ratio:.2f}x faster ({sub:.2f}x over stages of whole blocks "
        f"{whole}); episode lengths mean {lengths.mean():.0f}, max {lengths.max():.0f}; "
        f"same episodes: {bool(same)}"
    )
    return dict(
        device=device,
        env=args.env,
        episodes=args.episodes,
        horizon=args.horizon,
        mean_length_drawn=args.mean_length,
        lengths_mean=float(lengths.mean()),
        lengths_max=float(lengths.max()),
        policy_block=block,
        stages=sizes,
        stages_whole_blocks=whole,
        jax=jax.__version__,
        ways=rows,
        speedup=ratio,
        speedup_over_whole_blocks=sub,
        same_episodes=bool(same),
        policy_step=policy_step(agent, state, sampling, base.observation_size, block),
    )


if __name__ == "__main__":
    main()
