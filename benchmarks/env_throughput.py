"""Env-steps/s of our MJX envs at several batch sizes, against native MuJoCo C on the same model.

    python benchmarks/env_throughput.py                       # CPU defaults
    python benchmarks/env_throughput.py --batch-sizes 1024,4096,16384 --out bench.json  # GPU

For every env it prints MJX env-steps/s per batch size (compile time separately), and in the same
run native MuJoCo C on the *same compiled MjModel*: `mujoco.mj_step` on one thread and
`mujoco.rollout` on all cores, with the ratios. An env step is `n_frames` physics steps plus the
task's reward/observation/termination (MJX) or just the physics (C). `ant_maze_bare` is the ant on
an empty floor: the large maze's cost is reported relative to it. `--host-devices N` splits the
batch over N XLA CPU devices (one per core), which is how MJX uses more than one CPU core.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

ENV_SPECS = {
    "hopper": ("hopper", {}),
    "hopper_c": ("hopper", {"backend": "c"}),
    "hopper_fast": ("hopper", {"preset": "fast"}),
    "walker2d": ("walker2d", {}),
    "halfcheetah": ("halfcheetah", {}),
    "ant_maze_bare": ("ant_maze", {"maze": "large", "with_walls": False}),
    "ant_maze_large": ("ant_maze", {"maze": "large"}),
    "walker2d_c": ("walker2d", {"backend": "c"}),
    "halfcheetah_c": ("halfcheetah", {"backend": "c"}),
    "ant_maze_large_c": ("ant_maze", {"maze": "large", "backend": "c"}),
    "ant_maze_large_noculling": (
        "ant_maze",
        {"maze": "large", "max_geom_pairs": None, "max_contact_points": None},
    ),
}


def parse_args(argv=None):
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--envs",
        default="hopper,hopper_c,walker2d,halfcheetah,ant_maze_bare,ant_maze_large,ant_maze_large_c",
        help=f"comma-separated, from {sorted(ENV_SPECS)}",
    )
    p.add_argument("--batch-sizes", default="16,32,64,128")
    p.add_argument("--steps", type=int, default=20, help="env steps per timed chunk")
    p.add_argument("--seconds", type=float, default=3.0, help="minimum timed seconds per point")
    p.add_argument("--native-steps", type=int, default=2000, help="env steps for the native loop")
    p.add_argument("--host-devices", type=int, default=0, help="XLA CPU devices (0: leave as is)")
    p.add_argument("--out", default=None, help="write results as JSON here")
    return p.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    if args.host_devices:  # before anything queries a device
        from mjx_edp.parallel import force_host_devices

        force_host_devices(args.host_devices)
    import jax
    import mujoco
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec
    from mujoco import rollout

    from mjx_edp import envs

    devices = jax.devices()
    mesh = Mesh(np.array(devices), ("batch",))
    batch_sharding = NamedSharding(mesh, PartitionSpec("batch"))
    device_name = f"{len(devices)} x {devices[0].device_kind} ({devices[0].platform})"
    print(
        f"# device: {device_name}; cpu cores: {os.cpu_count()}; jax {jax.__version__}, mujoco {mujoco.__version__}"
    )

    def mjx_rate(env, batch):
        def chunk(state, key):
            def body(s, k):
                a = jax.random.uniform(k, (batch, env.action_size), minval=-1.0, maxval=1.0)
                return jax.vmap(env.step)(
                    s, jax.lax.with_sharding_constraint(a, batch_sharding)
                ), None

            state, _ = jax.lax.scan(body, state, jax.random.split(key, args.steps))
            return state

        keys = jax.device_put(jax.random.split(jax.random.PRNGKey(0), batch), batch_sharding)
        state = jax.jit(jax.vmap(env.reset))(keys)
        run = jax.jit(chunk, donate_argnums=0)
        t0 = time.perf_counter()
        state = jax.block_until_ready(run(state, jax.random.PRNGKey(1)))
        compile_s = time.perf_counter() - t0
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < args.seconds or n < 2:
            state = run(state, jax.random.PRNGKey(n + 2))
            n += 1
        jax.block_until_ready(state)
        rate = n * args.steps * batch / (time.perf_counter() - t0)
        return rate, compile_s

    def native_rates(env):
        m = env.mj_model
        d = mujoco.MjData(m)
        rng = np.random.default_rng(0)
        ctrl = rng.uniform(-1, 1, (args.native_steps, m.nu))
        t0 = time.perf_counter()
        for i in range(args.native_steps):
            d.ctrl[:] = ctrl[i]
            mujoco.mj_step(m, d, env.n_frames)
        single = args.native_steps / (time.perf_counter() - t0)
        # mujoco.rollout: a batch of open-loop rollouts on all cores.
        nthread = os.cpu_count() or 1
        nbatch, nstep = 8 * nthread, max(args.native_steps // 8, 50) * env.n_frames
        mujoco.mj_resetData(m, d)
        mujoco.mj_forward(m, d)
        size = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        state0 = np.zeros(size)
        mujoco.mj_getState(m, d, state0, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        controls = rng.uniform(-1, 1, (nbatch, nstep, m.nu))
        datas = [mujoco.MjData(m) for _ in range(nthread)]
        rollout.rollout(
            m, datas, np.tile(state0, (nbatch, 1)), controls[:, :10], nstep=10
        )  # warm pool
        t0 = time.perf_counter()
        rollout.rollout(m, datas, np.tile(state0, (nbatch, 1)), controls)
        multi = nbatch * nstep / env.n_frames / (time.perf_counter() - t0)
        return single, multi, nthread

    from mjx_edp.run import runinfo  # imports jax: after the flags are set

    results = {
        **runinfo.provenance(__file__, argv),
        "device": device_name,
        "cpu_cores": os.cpu_count(),
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
        "envs": {},
    }
    batch_sizes = [int(b) for b in args.batch_sizes.split(",")]
    for key in args.envs.split(","):
        if key not in ENV_SPECS:
            sys.exit(f"unknown benchmark env {key!r}; valid: {sorted(ENV_SPECS)}")
        name, overrides = ENV_SPECS[key]
        env = envs.make(name, **overrides)
        cfg = env.unwrapped.config
        single, multi, nthread = native_rates(env)
        row = {"native_1thread": single, f"native_rollout_{nthread}threads": multi, "mjx": {}}
        print(
            f"\n## {key}  (integrator {mujoco.mjtIntegrator(env.mj_model.opt.integrator).name}, "
            f"iterations {env.mj_model.opt.iterations}, ls {env.mj_model.opt.ls_iterations}; "
            f"config {cfg})"
        )
        print(
            f"native MuJoCo C: {single:,.0f} env-steps/s (1 thread), {multi:,.0f} (rollout, {nthread} threads)"
        )
        for batch in batch_sizes:
            if batch % len(devices):
                continue
            rate, compile_s = mjx_rate(env, batch)
            row["mjx"][batch] = {"steps_per_s": rate, "compile_s": compile_s}
            print(
                f"  ours ({env.backend}) batch {batch:6d}: {rate:12,.0f} env-steps/s  ratio vs C 1-thread {rate / single:6.2f}"
                f"  vs rollout {rate / multi:6.2f}   (compile {compile_s:.1f} s)"
            )
        best = max(row["mjx"].items(), key=lambda kv: kv[1]["steps_per_s"])
        row["best_batch"], row["best_steps_per_s"] = best[0], best[1]["steps_per_s"]
        row["ratio_vs_native_1thread"] = best[1]["steps_per_s"] / single
        row["ratio_vs_rollout"] = best[1]["steps_per_s"] / multi
        print(
            f"  best: batch {best[0]}: ratio {row['ratio_vs_native_1thread']:.2f} vs one native thread"
        )
        results["envs"][key] = row
        if args.out:  # written after every env, so a run cut short keeps what it measured
            with open(args.out, "w") as f:
                json.dump(results, f, indent=1)
    if "ant_maze_bare" in results["envs"] and "ant_maze_large" in results["envs"]:
        bare, large = results["envs"]["ant_maze_bare"], results["envs"]["ant_maze_large"]
        common = sorted(set(bare["mjx"]) & set(large["mjx"]))
        costs = {b: bare["mjx"][b]["steps_per_s"] / large["mjx"][b]["steps_per_s"] for b in common}
        results["ant_maze_large_cost_vs_bare"] = costs
        print(
            "\nant-maze large cost per step relative to the bare ant: "
            + ", ".join(f"batch {b}: {c:.2f}x" for b, c in costs.items())
        )
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1)
        print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
