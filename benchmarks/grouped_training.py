"""Grouped training: D datasets x S seeds in one compiled program vs one run per dataset.

    python benchmarks/grouped_training.py [--agent edp_td3] [--seeds 3] [--datasets 3] [--out f.json]
    python benchmarks/grouped_training.py --with-diffusion-bc    # + two algorithms in one program

Side by side in one run, on hopper's shapes with the paper's sizes (batch 256, 3 x 256 nets) and
datasets of D4RL's sizes (hopper medium 1M, medium-replay 400k, medium-expert 2M; random rows:
the speed does not depend on the values): the solo program (`Solo` layout of one cell, S seeds under
`vmap`: what `python -m mjx_edp.train` compiles) on one dataset, and the grouped program
(`mjx_edp.experiments.group`, D cells x S seeds on one run axis) on all D. Printed: updates/s
per run and summed over the runs, the ratio grouped / solo of the summed rate (what a table's wall time
depends on), and the compile times apart. On a GPU the grouped program fills the card that one
3-seed run leaves idle; on 2 CPU cores there is nothing idle to fill (expect ~1x).

`--with-diffusion-bc` (EDP-TD3 only): then also two algorithms of one shape in one program, the
D EDP-TD3 cells and D diffusion BC cells (EDP-TD3 with eta = 0, traced per run), against the
two groups' programs one after the other. The shared program computes the improvement term for
the diffusion BC runs too (times zero), so on a CPU, compute-bound, expect < 1x.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time

import jax
import numpy as np

from mjx_edp.run import runinfo

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from mjx_edp.data import dataset as ds  # noqa: E402
from mjx_edp.data.dataset import Transitions  # noqa: E402
from mjx_edp.experiments import group  # noqa: E402
from mjx_edp.run.config import AlgoSection, RunConfig, TrainSection  # noqa: E402
from mjx_edp.run.setup import build_agent  # noqa: E402

OBS, ACT = 11, 3  # hopper
SIZES = (1_000_000, 400_000, 2_000_000)  # D4RL hopper medium, medium-replay, medium-expert


def parse_args(argv=None):
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--agent", default="edp_td3")
    p.add_argument("--seeds", type=int, default=3, help="seeds per dataset")
    p.add_argument("--datasets", type=int, default=3, help="datasets in the group (<= 3)")
    p.add_argument("--chunk", type=int, default=None, help="updates per timed chunk (CPU 20)")
    p.add_argument("--chunks", type=int, default=3, help="timed chunks (best kept)")
    p.add_argument("--out", default=None, help="write the results as JSON here")
    p.add_argument(
        "--with-diffusion-bc",
        action="store_true",
        help="also EDP-TD3 and diffusion BC cells in one program vs their two programs",
    )
    return p.parse_args(argv)


def random_dataset(rng: np.random.Generator, n: int) -> Transitions:
    obs = rng.normal(size=(n, OBS)).astype(np.float32)
    act = np.clip(rng.normal(size=(n, ACT)), -0.99, 0.99).astype(np.float32)
    zero = np.zeros(n, np.float32)
    return Transitions(obs, act, zero, obs, zero, zero)


def time_program(cfg, agent, datasets: list[Transitions], chunks: int) -> dict:
    """Compile and time one program layout's train chunk (the one `train_group` runs; `Solo` for
    one cell); `cfg`: one `RunConfig` for every cell, or one per cell."""
    cfgs = tuple(cfg) if isinstance(cfg, list) else (cfg,) * len(datasets)
    cfg = cfgs[0]
    layout = group.layout(cfgs)
    init, chunk_fn = layout.make_train(agent, OBS, ACT)
    stats = [ds.observation_stats(d) for d in datasets]
    data = layout.data(datasets, None)
    ts = jax.jit(init)(*layout.init_args(stats))
    t = time.perf_counter()
    compiled = jax.jit(chunk_fn).lower(ts, data).compile()
    compile_s = time.perf_counter() - t
    ts, _ = compiled(ts, data)  # warm-up
    jax.block_until_ready(ts)
    best = float("inf")
    for _ in range(chunks):
        t = time.perf_counter()
        ts, _ = compiled(ts, data)
        jax.block_until_ready(ts)
        best = min(best, time.perf_counter() - t)
    runs = len(datasets) * cfg.num_seeds
    per_run = cfg.train.chunk / best
    return {
        "datasets": len(datasets),
        "runs": runs,
        "compile_s": round(compile_s, 2),
        "updates_per_s_per_run": round(per_run, 1),
        "updates_per_s_total": round(per_run * runs, 1),
    }


def two_algorithms(cfg: RunConfig, agent, datasets: list[Transitions], args) -> dict:
    """EDP-TD3's D cells and diffusion BC's D cells: two programs in turn vs one."""
    bc = dataclasses.replace(cfg, algo=AlgoSection("diffusion_bc")).resolve()
    d = len(datasets)
    parts = {
        "edp_td3": time_program(cfg, agent, datasets, args.chunks),
        "diffusion_bc": time_program(bc, build_agent(bc), datasets, args.chunks),
    }
    for name, r in parts.items():
        print(f"{name:12s} {d} datasets x {args.seeds} seeds: {r}", flush=True)
    shared = time_program([cfg] * d + [bc] * d, agent, datasets * 2, args.chunks)
    print(f"one program {2 * d} cells x {args.seeds} seeds: {shared}", flush=True)
    # Two programs in turn: every run's chunk in the sum of the two chunk times.
    in_turn = sum(r["runs"] for r in parts.values()) / sum(
        r["runs"] / r["updates_per_s_total"] for r in parts.values()
    )
    ratio = shared["updates_per_s_total"] / in_turn
    print(f"ratio (one program / the two in turn, run-updates/s summed over runs): {ratio:.2f}x")
    return {
        **parts,
        "one_program": shared,
        "in_turn_updates_per_s_total": round(in_turn, 1),
        "ratio_total_rate": round(ratio, 3),
    }


def main(argv=None) -> int:
    args = parse_args(argv)
    if not 1 <= args.datasets <= len(SIZES):
        print(f"--datasets {args.datasets}: choose 1..{len(SIZES)}", file=sys.stderr)
        return 2
    if args.with_diffusion_bc and args.agent != "edp_td3":
        print("--with-diffusion-bc pairs diffusion BC with edp_td3: drop --agent", file=sys.stderr)
        return 2
    on_cpu = jax.default_backend() == "cpu"
    chunk = args.chunk or (20 if on_cpu else 500)
    cfg = RunConfig(
        algo=AlgoSection(args.agent),
        train=TrainSection(steps=chunk, chunk=chunk),
        num_seeds=args.seeds,
    ).resolve()
    agent = build_agent(cfg)
    rng = np.random.default_rng(0)
    datasets = [random_dataset(rng, n) for n in SIZES[: args.datasets]]
    device = f"{jax.default_backend()}: {jax.devices()[0].device_kind} x{jax.device_count()}"
    print(f"# grouped training, {args.agent}, device {device}, {platform.node()}", flush=True)
    solo = time_program(cfg, agent, datasets[:1], args.chunks)
    print(f"solo    1 dataset  x {args.seeds} seeds: {solo}", flush=True)
    grouped = time_program(cfg, agent, datasets, args.chunks)
    print(f"grouped {args.datasets} datasets x {args.seeds} seeds: {grouped}", flush=True)
    ratio = grouped["updates_per_s_total"] / solo["updates_per_s_total"]
    print(
        f"ratio (grouped / solo, run-updates/s summed over runs): {ratio:.2f}x -- the "
        f"{args.datasets} solo runs one after another take {ratio:.2f}x the grouped wall time"
    )
    result = {
        **runinfo.provenance(__file__, argv),
        "benchmark": "grouped_training",
        "agent": args.agent,
        "device": device,
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "chunk": chunk,
        "solo": solo,
        "grouped": grouped,
        "ratio_total_rate": round(ratio, 3),
    }
    if args.with_diffusion_bc:
        result["two_algorithms"] = two_algorithms(cfg, agent, datasets, args)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
