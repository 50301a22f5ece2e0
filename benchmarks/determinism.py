"""Is an MJX rollout bitwise reproducible on this device, and what does XLA's deterministic mode
cost? Two identical calls of one compiled rollout, per env, side by side with the same rollout
under `XLA_FLAGS=--xla_gpu_deterministic_ops=true` (a separate process: XLA reads its flags once).

    python benchmarks/determinism.py                                  # CPU: short horizon
    python benchmarks/determinism.py --horizon 1000 --out det.json    # GPU: one evaluation

Why: on an H100 two evaluations of the same walker2d checkpoints with the same keys in one
batched program (the ablation cells of the EDP paper's Appendix C.4, tau = 1 and noise = 1, the
same sampler) gave different scores for every checkpoint and seed (up to 9 normalized points),
while hopper's were equal to the bit. The suspect is scatter-add on the GPU (atomics: the order of a sum of three or more
terms varies from call to call), which MJX uses to accumulate contact forces; walker2d is chaotic
enough that a last-bit difference grows into another episode. This measures it directly.

Each env runs `--envs-per-call` episodes (the tables' 100 episodes x 3 seeds) of `--horizon`
steps with termination off, under a fixed random linear policy tanh(W obs): the same inputs each
call. A call's result is its per-episode returns and final qpos; the report says how many
episodes of the second call differ from the first's and by how much. Compile time is apart.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

DETERMINISTIC_FLAG = "--xla_gpu_deterministic_ops=true"
ENVS = ("hopper", "walker2d", "halfcheetah", "ant_maze")


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--envs", default="hopper,walker2d,halfcheetah", help=f"of {','.join(ENVS)}")
    p.add_argument("--envs-per-call", type=int, default=300)
    p.add_argument("--horizon", type=int, default=None, help="steps per episode (CPU: 50)")
    p.add_argument("--out", default=None, help="write the results as JSON here")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    return p.parse_args(argv)


def measure(env_name: str, n: int, horizon: int) -> dict:
    """Two timed calls of one compiled rollout of `n` episodes; how far apart they are."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
    from mjx_edp.envs import make

    extra = {"terminate_when_unhealthy": False} if env_name in ("hopper", "walker2d") else {}
    env = make(env_name, backend="mjx", episode_length=horizon, **extra)
    w = 0.3 * jax.random.normal(jax.random.PRNGKey(0), (env.action_size, env.observation_size))

    def episode(key):
        def step(state, _):
            state = env.step(state, jnp.tanh(w @ state.obs))
            return state, state.reward

        state, rewards = jax.lax.scan(step, env.reset(key), None, length=horizon)
        return rewards.sum(), state.data.qpos

    rollout = jax.jit(jax.vmap(episode))
    keys = jax.random.split(jax.random.PRNGKey(1), n)
    t0 = time.perf_counter()
    compiled = rollout.lower(keys).compile()
    compile_s = time.perf_counter() - t0
    calls, times = [], []
    for _ in range(2):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(keys))
        times.append(time.perf_counter() - t0)
        calls.append([np.asarray(x) for x in out])
    (ret_a, q_a), (ret_b, q_b) = calls
    differ = np.any(q_a != q_b, axis=-1) | (ret_a != ret_b)
    return {
        "episodes": n,
        "horizon": horizon,
        "compile_s": compile_s,
        "rollout_s": min(times),
        "steps_per_s": n * horizon / min(times),
        "episodes_differing": int(differ.sum()),
        "max_return_diff": float(np.abs(ret_a - ret_b).max()),
        "max_qpos_diff": float(np.abs(q_a - q_b).max()),
        "mean_return": float(ret_a.mean()),
    }


def child(args) -> None:
    import jax

    horizon = args.horizon or (50 if jax.default_backend() == "cpu" else 1000)
    out = {"device": f"{jax.devices()[0].device_kind} ({jax.default_backend()})"}
    out["envs"] = {e: measure(e, args.envs_per_call, horizon) for e in args.envs.split(",")}
    print("RESULT " + json.dumps(out), flush=True)


def run_mode(args, deterministic: bool) -> dict:
    env = dict(os.environ)
    if deterministic:
        env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {DETERMINISTIC_FLAG}".strip()
    cmd = [sys.executable, __file__, "--child", "--envs", args.envs]
    cmd += ["--envs-per-call", str(args.envs_per_call)]
    if args.horizon:
        cmd += ["--horizon", str(args.horizon)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        sys.stderr.write(proc.stderr[-4000:])
        raise SystemExit(f"the {'deterministic' if deterministic else 'default'} run failed")
    return json.loads(lines[-1][len("RESULT ") :])


def main(argv=None) -> dict:
    args = parse_args(argv)
    unknown = set(args.envs.split(",")) - set(ENVS)
    if unknown:
        raise SystemExit(f"unknown env(s) {sorted(unknown)}; choose from {list(ENVS)}")
    if args.child:
        child(args)
        return {}
    default, det = run_mode(args, False), run_mode(args, True)
    print(f"device: {default['device']}; {args.envs_per_call} episodes per call")
    from mjx_edp.run import runinfo  # imports jax: after the flags are set

    result = {
        **runinfo.provenance(__file__, argv),
        "device": default["device"],
        "flag": DETERMINISTIC_FLAG,
        "envs": {},
    }
    for e, a in default["envs"].items():
        b = det["envs"][e]
        ratio = a["rollout_s"] / b["rollout_s"]
        print(
            f"{e:12s} default: {a['episodes_differing']:4d}/{a['episodes']} episodes differ "
            f"between two calls (max |return diff| {a['max_return_diff']:.3g}), "
            f"{a['steps_per_s']:,.0f} steps/s, compile {a['compile_s']:.1f} s | "
            f"deterministic ops: {b['episodes_differing']:4d} differ, "
            f"{b['steps_per_s']:,.0f} steps/s, compile {b['compile_s']:.1f} s | "
            f"deterministic speed {ratio:.2f}x default"
        )
        result["envs"][e] = {"default": a, "deterministic": b, "speed_ratio": ratio}
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)
    return result


if __name__ == "__main__":
    main()
