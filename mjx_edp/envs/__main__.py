"""Roll out an env in MJX, batched: `python -m mjx_edp.envs ant_maze --maze umaze --episodes 16`.

A demo and smoke check of the simulation layer: runs `--episodes` episodes in one jitted,
vmapped `lax.scan` with uniform-random actions (masked once an episode ends), prints one JSON
line with returns, D4RL normalized score, env-steps/s and compile time, and for ant-maze draws the
trajectories over the maze map (PNG in --out).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time


def _parse(argv):
    p = argparse.ArgumentParser(prog="python -m mjx_edp.envs", description=__doc__.splitlines()[0])
    p.add_argument("env", help="hopper | walker2d | halfcheetah | ant_maze")
    p.add_argument("--maze", default="umaze", help="ant_maze only: umaze | medium | large")
    p.add_argument("--episodes", type=int, default=16)
    p.add_argument("--steps", type=int, default=None, help="max steps (default: episode length)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/env_demo", help="directory for the plot")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = _parse(sys.argv[1:] if argv is None else argv)
    import jax
    import jax.numpy as jnp
    import numpy as np

    from mjx_edp import envs
    from mjx_edp.data import scores

    overrides = {"maze": args.maze} if args.env == "ant_maze" else {}
    try:
        env = envs.make(args.env, **overrides)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    horizon = args.steps or env.episode_length

    def episode(key):
        k_reset, k_act = jax.random.split(key)
        s = env.reset(k_reset)

        def body(carry, k):
            s, alive = carry
            a = jax.random.uniform(k, (env.action_size,), minval=-1.0, maxval=1.0)
            s = env.step(s, a)
            reward = s.reward * alive
            alive = alive * (1.0 - jnp.maximum(s.done, s.truncation))
            return (s, alive), (reward, s.data.qpos[:2])

        (_, _), (rewards, xy) = jax.lax.scan(
            body, (s, jnp.ones(())), jax.random.split(k_act, horizon)
        )
        return rewards.sum(), xy, s.info.get("goal", jnp.zeros(2))

    run = jax.jit(jax.vmap(episode))
    keys = jax.random.split(jax.random.PRNGKey(args.seed), args.episodes)
    t0 = time.perf_counter()
    compiled = run.lower(keys).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    returns, xy, goals = jax.block_until_ready(compiled(keys))
    run_s = time.perf_counter() - t0
    returns = np.asarray(returns)
    family = "antmaze" if args.env == "ant_maze" else args.env
    result = {
        "env": args.env,
        **overrides,
        "episodes": args.episodes,
        "steps": horizon,
        "mean_return": float(returns.mean()),
        "std_return": float(returns.std()),
        "normalized_score": float(
            np.mean(
                scores.normalized_score(
                    family, np.minimum(returns, 1.0) if family == "antmaze" else returns
                )
            )
        ),
        "env_steps_per_s": args.episodes * horizon / run_s,
        "compile_s": compile_s,
        "device": jax.devices()[0].device_kind,
    }
    if args.env == "ant_maze":
        from mjx_edp.envs import plotting

        os.makedirs(args.out, exist_ok=True)
        path = os.path.join(args.out, f"ant_maze_{args.maze}_random.png")
        plotting.plot_trajectories(
            env.unwrapped.maze,
            np.asarray(xy),
            np.asarray(goals),
            path,
            title=f"antmaze-{args.maze}: {args.episodes} random-action rollouts",
        )
        result["plot"] = path
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
