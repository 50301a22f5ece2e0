"""Training pace while an evaluation program compiles beside it, against the pace alone.

    python benchmarks/compile_overlap.py [--seeds 6] [--episodes 10] [--out results.json]
    python benchmarks/compile_overlap.py --loop [--agent td3bc] [--seeds 3] [--out results.json]

`--deferred-eval` with `--compile-ahead` (the runner's default on an accelerator) compiles the
evaluation's programs in a thread while the runs train, and `--stop-early` projects a training's
end from its pace. This measures what that thread costs the training: `--agent` updates
(locomotion shapes, batch 256, `--seeds` runs vmapped, `lax.scan` chunks as in train_step.py)
are timed chunk by chunk, first alone, then while a thread compiles the agent's evaluation
program on hopper (MJX physics, 1000-step horizon, `--episodes` episodes, the agent's own
evaluation sampler: the program `--compile-ahead` builds), then alone again. Prints the paces,
their ratio and the compile's own time; the training's compile is reported apart.

`--loop` times the chunks through the training loop itself (`mjx_edp.train.loop.train`, deferred
evaluation, a dataset of random transitions with hopper's shapes), with its turn on the host
between chunks (metrics to the host, their jsonl and TensorBoard rows): the thread starts after
`--warm-chunks` chunks, and the training stops once `--after-chunks` chunks have ended after the
compile. A fast agent's chunk (TD3+BC's) is short beside that turn.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

from checkpoint_overlap import last_compile_s, random_dataset  # noqa: E402
from train_step import fake_dataset, prepare_agent  # noqa: E402

from mjx_edp.agents import make_agent  # noqa: E402
from mjx_edp.agents.spec import agent_names  # noqa: E402
from mjx_edp.envs import registry  # noqa: E402
from mjx_edp.eval.evaluator import make_evaluator, over_policies  # noqa: E402
from mjx_edp.experiments.tables import ALGO_LABELS  # noqa: E402
from mjx_edp.run import runinfo  # noqa: E402
from mjx_edp.run.config import (  # noqa: E402
    AlgoSection,
    EnvSection,
    EvalSection,
    RunConfig,
    TrainSection,
)
from mjx_edp.train.loop import train  # noqa: E402


def compile_evaluation(agent_name: str, n_policies: int, episodes: int) -> float:
    """Seconds to lower and compile hopper's evaluation of `n_policies` states of the agent."""
    agent = make_agent(agent_name)
    env = registry.make("hopper")
    keys = jax.random.split(jax.random.key(1), n_policies)
    states = jax.vmap(lambda k: agent.init(k, env.observation_size, env.action_size))(keys)
    evaluate = make_evaluator(env, agent.act, agent.eval_sampling, episodes)
    t = time.perf_counter()
    over_policies(evaluate).lower(states, keys).compile()
    return time.perf_counter() - t


def pace(run_chunk, chunk: int, seconds: float | None = None, while_alive=None) -> list[float]:
    """Updates per second of each chunk: for `seconds`, or while `while_alive` runs."""
    paces, t0 = [], time.perf_counter()
    while True:
        t = time.perf_counter()
        run_chunk()
        paces.append(chunk / (time.perf_counter() - t))
        if while_alive is not None and not while_alive.is_alive():
            return paces
        if seconds is not None and time.perf_counter() - t0 > seconds:
            return paces


class _Enough(Exception):
    """Raised from the loop's per-chunk hook: enough chunks timed."""


def _compile_beside(box: dict, agent_name: str, seeds: int, episodes: int) -> threading.Thread:
    def run():
        try:
            box["s"] = compile_evaluation(agent_name, seeds, episodes)
        except Exception as e:  # noqa: BLE001 - re-raised by the caller, after the paces
            box["error"] = e

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def bare_paces(args, chunk: int) -> tuple[list, list, list, float, float]:
    """(before, during, after) paces of a bare chunk loop, the training's and the evaluation's
    compile seconds."""
    run_chunk, res = prepare_agent(args.agent, fake_dataset(), 256, chunk, args.seeds)
    print(f"  compiled the training ({args.seeds} runs): {res['compile_s']:.1f} s", file=sys.stderr)
    before = pace(run_chunk, chunk, args.alone_s)
    box = {}
    thread = _compile_beside(box, args.agent, args.seeds, args.episodes)
    during = pace(run_chunk, chunk, while_alive=thread)
    thread.join()
    if "error" in box:
        raise box["error"]
    after = pace(run_chunk, chunk, args.alone_s)
    return before, during, after, res["compile_s"], box["s"]


def loop_paces(args, chunk: int) -> tuple[list, list, list, float, float]:
    """The same through `train`: each chunk's pace from the gap between consecutive chunk ends
    (the first chunk, after the compile, is left out)."""
    ends, phases, box = [], [], {}

    def on_chunk(step: int) -> None:
        ends.append(time.perf_counter())
        thread = box.get("thread")
        phases.append("before" if thread is None else "during" if thread.is_alive() else "after")
        if thread is None and len(ends) == args.warm_chunks:
            box["thread"] = _compile_beside(box, args.agent, args.seeds, args.episodes)
        if phases.count("after") > args.after_chunks:
            raise _Enough

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        steps = chunk * 1_000_000  # never reached: the hook stops the training
        cfg = RunConfig(
            env=EnvSection("hopper"),
            algo=AlgoSection(args.agent, {}),
            train=TrainSection(steps=steps, chunk=chunk, checkpoint_every=steps),
            eval=EvalSection(every=steps, deferred=True),
            num_seeds=args.seeds,
            dataset_path=str(random_dataset(root / "hopper-random.hdf5")),
            run_dir=str(root / "run"),
            progress=False,
        )
        try:
            train(cfg, on_chunk=on_chunk)
        except _Enough:
            pass
        compile_s = last_compile_s(root / "run")
    if "thread" in box:
        box["thread"].join()
    if "error" in box:
        raise box["error"]
    if "s" not in box:
        raise SystemExit(
            "the training stopped before the evaluation compiled; raise --after-chunks"
        )
    paces = {"before": [], "during": [], "after": []}
    for gap, phase in zip(np.diff(ends), phases[1:], strict=True):
        paces[phase].append(chunk / gap)
    return paces["before"], paces["during"], paces["after"], compile_s, box["s"]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--agent", default="edp_td3", choices=agent_names(), help="the training's")
    p.add_argument("--seeds", type=int, default=6, help="runs vmapped in the training program")
    p.add_argument("--chunk", type=int, default=None, help="updates per scan (CPU 10, GPU 1000)")
    p.add_argument("--episodes", type=int, default=10, help="episodes of the compiled evaluation")
    p.add_argument(
        "--alone-s",
        type=float,
        default=None,
        help="bare loop: seconds timed alone before and after (CPU 20, GPU 15)",
    )
    p.add_argument("--loop", action="store_true", help="time the chunks through the training loop")
    p.add_argument("--warm-chunks", type=int, default=20, help="--loop: chunks before the compile")
    p.add_argument("--after-chunks", type=int, default=40, help="--loop: chunks after it")
    p.add_argument("--out", default=None, help="write JSON here")
    args = p.parse_args(argv)
    if args.loop and args.warm_chunks < 2:
        p.error("--warm-chunks must be at least 2: the first chunk's gap includes the compile")

    dev = jax.devices()[0]
    on_cpu = dev.platform == "cpu"
    chunk = args.chunk or (10 if on_cpu else 1000)
    args.alone_s = args.alone_s or (20.0 if on_cpu else 15.0)
    paces = loop_paces if args.loop else bare_paces
    before, during, after, train_compile_s, eval_compile_s = paces(args, chunk)

    alone = float(np.median(before + after))
    beside = float(np.median(during))
    label = ALGO_LABELS.get(args.agent, args.agent)
    sampling = make_agent(args.agent).eval_sampling
    candidates = sampling.num_candidates if sampling is not None else 1
    program = f"EAS-{candidates} evaluation" if candidates > 1 else "evaluation"
    how = "through the training loop" if args.loop else "a bare chunk loop"
    device, device_line = runinfo.benchmark_device()
    report = {
        **runinfo.provenance(__file__, argv),
        **device,
        "agent": args.agent,
        "agent_label": label,
        "evaluation_program": program,
        "through_training_loop": args.loop,
        "seeds": args.seeds,
        "chunk": chunk,
        "episodes": args.episodes,
        "train_compile_s": train_compile_s,
        "eval_compile_s": eval_compile_s,
        "steps_per_s_alone": alone,
        "steps_per_s_beside_compile": beside,
        "ratio_beside_over_alone": beside / alone,
        "chunks": {"before": before, "during": during, "after": after},
    }
    lines = [
        device_line,
        f"{label}, {args.seeds} runs in one program, {chunk} updates per chunk, {how} "
        "(chunk medians)",
        f"  alone (before and after):        {alone:9.1f} steps/s "
        f"({len(before) + len(after)} chunks)",
        f"  beside the evaluation's compile: {beside:9.1f} steps/s ({len(during)} chunks)",
        f"  ratio beside / alone: {beside / alone:.2f}",
        f"  the evaluation's compile ({program}, {args.episodes} episodes, hopper): "
        f"{eval_compile_s:.1f} s",
        f"  the training's compile: {train_compile_s:.1f} s",
    ]
    runinfo.finish_benchmark(lines, report, args.out)


if __name__ == "__main__":
    main()
