"""Scaling over the devices of one host: total training iterations/s and evaluation env-steps/s
on 1, 2, 4, 8 devices (as many as exist), with the scaling efficiency throughput_N / (N x
throughput_1).

    python benchmarks/scaling.py                                  # the GPUs of this host
    python benchmarks/scaling.py --host-devices 2 --out benchmarks/results/scaling_cpu.json  # CPU

Weak scaling, the way the work grows in practice: N devices train N x `--seeds-per-device` EDP-TD3
seeds (3 x 256 networks, batch 256, locomotion shapes 17/6, a synthetic 100k-row dataset copied to
every device) and evaluate N x `--episodes-per-device` episodes of one policy (halfcheetah, which
never terminates early, so every step counts; EAS over 50 candidates with the 15-step
DPM-Solver). The programs are the training loop's own (`program.make_train` + `state_sharding`,
`evaluator.make_evaluator` + `over_policies` on a `parallel.make_mesh` mesh). Iterations/s count
gradient updates summed over seeds; env-steps/s count episode steps. Compile time is reported
apart, per device count. `--host-devices N` splits the CPU into N XLA devices (set before jax is
imported); they share the host's cores, so on CPU this checks the mechanics, not a speed-up.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

OBS, ACT = 17, 6

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))


def parse_args(argv=None):
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--devices", default=None, help="device counts, e.g. 1,2,4,8 (default: all)")
    p.add_argument("--host-devices", type=int, default=0, help="XLA CPU devices (0: as is)")
    p.add_argument("--seeds-per-device", type=int, default=None, help="CPU 1, GPU 4")
    p.add_argument("--chunk", type=int, default=None, help="updates per compiled chunk (CPU 20)")
    p.add_argument("--chunks", type=int, default=3, help="timed chunks (best kept)")
    p.add_argument("--episodes-per-device", type=int, default=None, help="CPU 25, GPU 500")
    p.add_argument("--horizon", type=int, default=None, help="steps per episode (CPU 5, GPU 100)")
    p.add_argument("--repeats", type=int, default=2, help="timed evaluations (best kept)")
    p.add_argument("--backend", default="auto", choices=["auto", "mjx", "c"])
    p.add_argument("--skip-eval", action="store_true")
    p.add_argument("--skip-train", action="store_true")
    p.add_argument("--out", default=None, help="write the results as JSON here")
    return p.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    if args.host_devices:  # before anything queries a device
        from mjx_edp.parallel import force_host_devices

        force_host_devices(args.host_devices)
    import jax
    import jax.numpy as jnp
    import numpy as np

    from mjx_edp import parallel
    from mjx_edp.agents import make_agent
    from mjx_edp.data.dataset import Transitions
    from mjx_edp.envs import make
    from mjx_edp.eval.evaluator import make_evaluator, over_policies
    from mjx_edp.run.config import RunConfig, TrainSection
    from mjx_edp.run.state import state_sharding
    from mjx_edp.train.program import make_train

    devs = jax.devices()
    on_cpu = devs[0].platform == "cpu"
    if args.devices:
        counts = [int(n) for n in args.devices.split(",")]
    else:
        counts = [n for n in (1, 2, 4, 8) if n < len(devs)] + [len(devs)]
    counts = sorted({n for n in counts if 1 <= n <= len(devs)})
    seeds_per = args.seeds_per_device or (1 if on_cpu else 4)
    chunk = args.chunk or (20 if on_cpu else 1000)
    episodes_per = args.episodes_per_device or (25 if on_cpu else 500)
    horizon = args.horizon or (5 if on_cpu else 100)
    backend = args.backend if args.backend != "auto" else ("c" if on_cpu else "mjx")
    block = 25 if on_cpu else None  # the evaluator's CPU policy blocks (eval.policy_block)
    from mjx_edp.run import runinfo  # imports jax: after the flags are set

    report = {
        **runinfo.provenance(__file__, argv),
        "device_kind": devs[0].device_kind,
        "platform": devs[0].platform,
        "devices": [str(d) for d in devs],
        "processes": jax.process_count(),
        "cpu_count": os.cpu_count(),
        "load_average_at_start": os.getloadavg(),  # other work on the host skews CPU figures
        "python": platform.python_version(),
        "jax": jax.__version__,
        "settings": {
            "seeds_per_device": seeds_per,
            "chunk": chunk,
            "chunks": args.chunks,
            "episodes_per_device": episodes_per,
            "horizon": horizon,
            "backend": backend,
            "policy_block": block,
            "env": "halfcheetah",
            "agent": "edp_td3",
        },
        "train": {},
        "eval": {},
    }
    print(
        f"# {len(devs)} x {devs[0].device_kind} ({devs[0].platform}), {os.cpu_count()} CPU cores, "
        f"jax {jax.__version__}; device counts {counts}"
    )

    def save():
        if args.out:
            with open(args.out, "w") as f:
                json.dump(report, f, indent=1)

    agent = make_agent("edp_td3")
    n_rows = 100_000
    k = jax.random.split(jax.random.PRNGKey(123), 4)
    obs = np.asarray(jax.random.normal(k[0], (n_rows, OBS)))
    data_np = Transitions(
        obs=obs,
        action=np.asarray(jax.random.uniform(k[1], (n_rows, ACT), minval=-0.999, maxval=0.999)),
        reward=np.asarray(jax.random.normal(k[2], (n_rows,))),
        next_obs=obs + 0.01 * np.asarray(jax.random.normal(k[3], (n_rows, OBS))),
        terminal=np.zeros(n_rows, np.float32),
        timeout=np.zeros(n_rows, np.float32),
    )

    def bench_train(n):
        seeds = seeds_per * n
        cfg = RunConfig(num_seeds=seeds, train=TrainSection(steps=chunk, chunk=chunk))
        mesh = parallel.make_mesh(seeds, devices=n)
        shard, whole = state_sharding(mesh), parallel.replicated(mesh)
        init, train_chunk = make_train(cfg, agent, OBS, ACT)
        data = parallel.replicate(data_np, mesh)
        ts = jax.jit(init, out_shardings=shard)(
            jax.random.PRNGKey(0), jnp.zeros(OBS), jnp.ones(OBS)
        )
        fn = jax.jit(train_chunk, in_shardings=(shard, whole), out_shardings=(shard, whole))
        t = time.perf_counter()
        compiled = fn.lower(ts, data).compile()
        compile_s = time.perf_counter() - t
        ts, _ = compiled(ts, data)  # warm-up
        jax.block_until_ready(ts)
        times = []
        for _ in range(args.chunks):
            t = time.perf_counter()
            ts, m = compiled(ts, data)
            jax.block_until_ready((ts, m))
            times.append(time.perf_counter() - t)
        best = min(times)
        return {
            "num_seeds": seeds,
            "mesh": dict(mesh.shape),
            "compile_s": compile_s,
            "chunk_s": best,
            "iterations_per_s": seeds * chunk / best,
            "iterations_per_s_per_seed": chunk / best,
        }

    env = make("halfcheetah", backend=backend, episode_length=horizon)

    def bench_eval(n):
        episodes = episodes_per * n
        mesh = parallel.make_mesh(1, episodes, devices=n)
        evaluate = make_evaluator(
            env, agent.act, agent.eval_sampling, episodes, policy_block=block, mesh=mesh
        )
        state = jax.tree.map(lambda x: x[None], agent.init(jax.random.PRNGKey(0), OBS, ACT))
        keys = jax.random.split(jax.random.PRNGKey(1), 1)
        state, keys = parallel.shard((state, keys), mesh, parallel.SEEDS)
        t = time.perf_counter()
        compiled = over_policies(evaluate, mesh).lower(state, keys).compile()
        compile_s = time.perf_counter() - t
        jax.block_until_ready(compiled(state, keys))  # warm-up
        times, steps = [], 0.0
        for _ in range(args.repeats):
            t = time.perf_counter()
            out = jax.block_until_ready(compiled(state, keys))
            times.append(time.perf_counter() - t)
            steps = float(np.sum(np.asarray(out["lengths"])))
        best = min(times)
        return {
            "episodes": episodes,
            "mesh": dict(mesh.shape),
            "compile_s": compile_s,
            "run_s": best,
            "env_steps": steps,
            "env_steps_per_s": steps / best,
        }

    for name, bench, key, skip in (
        ("train", bench_train, "iterations_per_s", args.skip_train),
        ("eval", bench_eval, "env_steps_per_s", args.skip_eval),
    ):
        if skip:
            continue
        rows = report[name]
        unit = "iterations/s" if name == "train" else "env-steps/s"
        print(f"\n## {name}: {unit} (weak scaling, efficiency = rate_N / (N x rate_1))")
        for n in counts:
            r = rows[str(n)] = bench(n)
            base = rows["1"][key] if "1" in rows else None
            r["efficiency"] = r[key] / (n * base) if base else None
            size = f"{r['num_seeds']} seeds" if name == "train" else f"{r['episodes']} episodes"
            eff = f"{r['efficiency']:.2f}" if r["efficiency"] is not None else "-"
            print(
                f"  {n} device(s), {size:>14s}: {r[key]:12,.0f} {unit}  efficiency {eff}  "
                f"(compile {r['compile_s']:.1f} s)"
            )
            save()
    save()
    if args.out:
        print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
