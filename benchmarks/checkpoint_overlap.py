"""Training wall time with a checkpoint after every chunk, against none: how much of a save the
training loop hides.

    python benchmarks/checkpoint_overlap.py [--seeds 3] [--chunk N] [--chunks 20] [--repeats 2]
        [--out results.json]

`mjx_edp.train.loop` copies the state to the host, dispatches the next compiled chunk, then
saves the checkpoint, so the device trains while orbax writes it. This measures what that
hides. EDP-TD3 (hopper shapes, the default networks, batch 256, `--seeds` runs vmapped, deferred
evaluation: nothing else in the loop) trains `--chunks` chunks twice in one process through the
real loop: once saving after every chunk, once saving only at the end. Then the same state is
saved `--chunks` times with nothing running beside it. A loop that saved before dispatching the
next chunk would take a chunk's time without saves plus a save's alone; the ratio printed is the
measured time per chunk with saves against that (medians over chunks, the trainings of each kind
`--repeats` times, alternated). The timed chunks run from the first chunk's end to the one
before the last (the last saves in both), so the training's compile is apart; it is reported.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from mjx_edp.data.d4rl import write_d4rl_hdf5
from mjx_edp.run import checkpoint as ck
from mjx_edp.run import runinfo
from mjx_edp.run.config import AlgoSection, EnvSection, EvalSection, RunConfig, TrainSection
from mjx_edp.train.loop import train

OBS, ACT = 11, 3  # hopper


def random_dataset(path: Path, n: int = 100_000) -> Path:
    """Transitions in D4RL's layout with hopper's shapes; their values do not change the timing."""
    rng = np.random.default_rng(0)
    ends = np.zeros(n, bool)
    ends[999::1000] = True
    arrays = {
        "observations": rng.normal(size=(n, OBS)).astype(np.float32),
        "actions": rng.uniform(-1, 1, (n, ACT)).astype(np.float32),
        "rewards": rng.normal(size=n).astype(np.float32),
        "terminals": np.zeros(n, bool),
        "timeouts": ends,
    }
    return write_d4rl_hdf5(path, arrays, {"env": "hopper"})


class SaveLog:
    """Wraps `Checkpointer.save`: how long each call took, and the last state and meta given."""

    def __init__(self):
        self.seconds: list[float] = []
        self.last = None
        self._save = ck.Checkpointer.save

    def __enter__(self):
        log, save = self, self._save

        def timed(ckpt, step, state, meta):
            t = time.perf_counter()
            save(ckpt, step, state, meta)
            log.seconds.append(time.perf_counter() - t)
            log.last = (state, meta)

        ck.Checkpointer.save = timed
        return self

    def __exit__(self, *exc):
        ck.Checkpointer.save = self._save


def timed_run(data: Path, root: Path, name: str, seeds: int, chunk: int, chunks: int, every: int):
    """(the seconds between consecutive chunks' ends, from the first chunk's to the one before
    the last, the run's compile seconds, the saves' seconds, the last state and meta saved) of
    one training."""
    steps = chunk * chunks
    cfg = RunConfig(
        env=EnvSection("hopper"),
        algo=AlgoSection("edp_td3", {}),
        train=TrainSection(steps=steps, chunk=chunk, checkpoint_every=every),
        eval=EvalSection(every=steps, deferred=True),
        num_seeds=seeds,
        dataset_path=str(data),
        run_dir=str(root / name),
        progress=False,
    )
    ends: list[float] = []
    with SaveLog() as saves:
        run_dir = train(cfg, on_chunk=lambda step: ends.append(time.perf_counter()))
    return np.diff(ends[:-1]), last_compile_s(run_dir), saves.seconds, saves.last


def last_compile_s(run_dir: Path) -> float:
    """The compile seconds the run's last training session recorded (`run_info.json`)."""
    info = json.loads((Path(run_dir) / "run_info.json").read_text())
    return sum(info["sessions"][-1]["compile_s"].values())


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, default=3, help="runs vmapped in the training program")
    p.add_argument("--chunk", type=int, default=None, help="updates per chunk (CPU 20, GPU 1000)")
    p.add_argument("--chunks", type=int, default=20, help="chunks per training, saves alone")
    p.add_argument("--repeats", type=int, default=2, help="trainings of each kind, alternated")
    p.add_argument("--out", default=None, help="write JSON here")
    args = p.parse_args(argv)
    if args.chunks < 4:
        p.error("--chunks must be at least 4: the timings leave out the first and last chunk")

    dev = jax.devices()[0]
    chunk = args.chunk or (20 if dev.platform == "cpu" else 1000)
    steps = chunk * args.chunks
    every, none, saves_every = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        data = random_dataset(root / "hopper-random.hdf5")
        # A first run compiles (the persistent cache, where set, keeps it for the timed ones).
        timed_run(data, root, "warm", args.seeds, chunk, 4, chunk * 4)
        for i in range(args.repeats):
            gaps, compile_s, saved, (state, meta) = timed_run(
                data, root, f"every{i}", args.seeds, chunk, args.chunks, chunk
            )
            every += list(gaps)
            saves_every += saved[1:-1]
            gaps, _, _, _ = timed_run(data, root, f"none{i}", args.seeds, chunk, args.chunks, steps)
            none += list(gaps)
        alone = ck.Checkpointer(root / "alone")
        seconds_alone = []
        for i in range(args.chunks):
            t = time.perf_counter()
            alone.save(i, state, meta)
            seconds_alone.append(time.perf_counter() - t)
        alone.close()
        size = sum(
            f.stat().st_size for f in (root / "every0" / "checkpoints" / str(steps)).rglob("*")
        )

    # Per chunk (medians over every chunk timed): with a save, without, and a save alone.
    with_save, without = float(np.median(every)), float(np.median(none))
    save_alone = float(np.median(seconds_alone))
    serial = without + save_alone  # a loop that saves, then dispatches the next chunk
    hidden = 1.0 - (with_save - without) / save_alone
    device, device_line = runinfo.benchmark_device()
    report = {
        **runinfo.provenance(__file__, argv),
        **device,
        "seeds": args.seeds,
        "chunk": chunk,
        "chunks": args.chunks,
        "repeats": args.repeats,
        "checkpoint_mb": size / 2**20,
        "train_compile_s": compile_s,
        "chunk_s_with_save": with_save,
        "chunk_s_without_save": without,
        "save_s_alone": save_alone,
        "save_s_beside_training": float(np.median(saves_every)),
        "chunk_s_serial_equivalent": serial,
        "ratio_measured_over_serial": with_save / serial,
        "share_of_save_hidden": hidden,
        "per_chunk_s": {"with_save": every, "without_save": none},
        "per_save_s": {"alone": seconds_alone, "beside_training": saves_every},
    }
    lines = [
        device_line,
        f"EDP-TD3, {args.seeds} runs in one program, {chunk} updates per chunk; "
        f"checkpoint {size / 2**20:.1f} MB; medians over {len(every)} and {len(none)} chunks",
        f"  a chunk and a save:  {with_save:.3f} s",
        f"  a chunk, no save:    {without:.3f} s",
        f"  a save alone: {save_alone:.3f} s; beside the training: "
        f"{report['save_s_beside_training']:.3f} s",
        f"  saving before the next chunk would take {serial:.3f} s per chunk: ratio "
        f"{with_save / serial:.2f}, {100 * hidden:.0f}% of a save's time hidden",
        f"  the training's compile: {compile_s:.1f} s",
    ]
    runinfo.finish_benchmark(lines, report, args.out)


if __name__ == "__main__":
    sys.exit(main())
