"""Helper of tests/test_parallel.py, run in a subprocess (JAX fixes its device count at import):

    python tests/parallel_run.py --devices N --out DIR [--dataset FILE]
           [--coordinator HOST:PORT --processes P --process-id I]

Sets `--xla_force_host_platform_device_count=N` before importing jax. Without --dataset, writes
a tiny one to DIR/hopper-tiny.hdf5. Then, for `parallel.devices` = 1 and N in turn (one setting,
all devices, with --processes), through `jax.distributed.initialize` (a one-process "cluster"
unless --processes is given): trains a tiny 4-seed EDP-TD3 run (2 chunks, evaluation at the end),
and evaluates seed 0 of its last checkpoint with the batch evaluator over 8 episodes in policy
blocks of 2 (a (1, N) seeds x episodes mesh). Writes DIR/devices_<N|all>/result.npz and info.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import socket
import sys
from pathlib import Path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--devices", type=int, required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--dataset", default=None)
    p.add_argument("--coordinator", default=None)
    p.add_argument("--processes", type=int, default=None)
    p.add_argument("--process-id", type=int, default=None)
    args = p.parse_args()
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={args.devices}"
    )
    os.environ["JAX_PLATFORMS"] = "cpu"
    sys.path.insert(0, os.path.dirname(__file__))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    distributed = {
        "coordinator_address": args.coordinator or f"localhost:{free_port()}",
        "num_processes": args.processes or 1,
        "process_id": args.process_id or 0,
    }
    if args.processes:
        run(out / "devices_all", args.dataset, None, distributed)
        return
    # One process: the first train() starts jax.distributed (a cluster of one), so the dataset
    # is written after it, and nothing may touch JAX before.
    dataset = args.dataset or str(out / "hopper-tiny.hdf5")
    for devices in (1, args.devices):
        run(out / f"devices_{devices}", dataset, devices, distributed)


def run(out: Path, dataset: str, devices: int | None, distributed: dict) -> None:
    from test_train_support import tiny_config, without_timing, write_tiny_dataset

    from mjx_edp import parallel
    from mjx_edp.run.config import ParallelSection

    cfg = tiny_config(
        dataset,
        out / "run",
        algo={"name": "edp_td3"},
        train={"steps": 20, "chunk": 10},
        eval={"every": 20, "episodes": 4, "policy_block": 2},
        sampling={"nfe": 3, "order": 1},
        num_seeds=4,
    )
    section = ParallelSection(devices=devices, **distributed)
    cfg = dataclasses.replace(cfg, parallel=section)
    parallel.initialize_distributed(**distributed)  # what train() does; here before the dataset
    import jax
    import numpy as np

    from mjx_edp.eval import batch
    from mjx_edp.run import checkpoint as ck
    from mjx_edp.run.sinks import read_metrics
    from mjx_edp.train.loop import train

    if jax.process_index() == 0 and not Path(dataset).exists():
        write_tiny_dataset(dataset)
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices("dataset")
    run_dir = train(cfg)
    info = {"device_count": jax.device_count(), "processes": jax.process_count()}
    result = {}
    state = ck.load_policy(run_dir).state.agent  # every process: orbax restores together
    if jax.process_count() > 1:  # restored as saved, split over the processes
        from jax.experimental import multihost_utils

        state = multihost_utils.process_allgather(state, tiled=True)
    for i, leaf in enumerate(jax.tree.leaves(state)):
        result[f"param_{i}"] = np.asarray(leaf)
    if jax.process_index() == 0:
        info["metrics"] = without_timing(read_metrics(run_dir))
        info["run_info"] = json.loads((run_dir / "run_info.json").read_text())
    if jax.process_count() == 1:
        # Seed 0 of the last checkpoint, 8 episodes in policy blocks of 2: with N devices a
        # (1, N) mesh, episodes and blocks split over the devices.
        r = batch.load_run(run_dir, "last")
        one = dataclasses.replace(
            r,
            config=dataclasses.replace(r.config, num_seeds=1),
            states=jax.tree.map(lambda x: x[:, :1], r.states),
        )
        res, timing = batch.evaluate_runs([one], episodes=8, devices=devices)
        result["batch_returns"] = res[0]["returns"]
        result["batch_lengths"] = res[0]["lengths"]
        info["batch_meshes"] = timing["meshes"]
        n = devices or jax.device_count()
        info["meshes"] = {
            f"{s}x{e}": dict(parallel.make_mesh(s, e or None, devices=n).shape)
            for s, e in ((6, 0), (4, 0), (4, 100), (1, 100), (2, 6), (3, 5))
        }
    if jax.process_index() == 0:
        np.savez(out / "result.npz", **result)
        (out / "info.json").write_text(json.dumps(info))


if __name__ == "__main__":
    main()
