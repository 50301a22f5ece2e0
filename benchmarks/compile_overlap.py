"""Training pace while an evaluation program compiles beside it, against the pace alone.

    python benchmarks/compile_overlap.py [--seeds 6] [--episodes 10] [--out results.json]

`--deferred-eval` with `--compile-ahead` (the runner's default on an accelerator) compiles the
evaluation's programs in a thread while the runs train, and `--stop-early` projects a training's
end from its pace. This measures what that thread costs the training: EDP-TD3 updates (locomotion
shapes, batch 256, `--seeds` runs vmapped, `lax.scan` chunks as in train_step.py) are timed chunk
by chunk, first alone, then while a thread compiles hopper's EAS-50 evaluation program (MJX
physics, 1000-step horizon, `--episodes` episodes: the program `--compile-ahead` builds), then
alone again. Prints the paces, their ratio and the compile's own time; the training's compile is
reported apart.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

from train_step import fake_dataset, prepare_agent  # noqa: E402

from mjx_edp.agents import make_agent  # noqa: E402
from mjx_edp.envs import registry  # noqa: E402
from mjx_edp.eval.evaluator import make_evaluator, over_policies  # noqa: E402
from mjx_edp.run import runinfo  # noqa: E402


def compile_evaluation(n_policies: int, episodes: int) -> float:
    """Seconds to lower and compile hopper's EAS evaluation of `n_policies` EDP-TD3 states."""
    agent = make_agent("edp_td3")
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


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, default=6, help="runs vmapped in the training program")
    p.add_argument("--chunk", type=int, default=None, help="updates per scan (CPU 10, GPU 1000)")
    p.add_argument("--episodes", type=int, default=10, help="episodes of the compiled evaluation")
    p.add_argument(
        "--alone-s", type=float, default=None, help="seconds timed alone (CPU 20, GPU 15)"
    )
    p.add_argument("--out", default=None, help="write JSON here")
    args = p.parse_args(argv)

    dev = jax.devices()[0]
    on_cpu = dev.platform == "cpu"
    chunk = args.chunk or (10 if on_cpu else 1000)
    alone_s = args.alone_s or (20.0 if on_cpu else 15.0)
    run_chunk, res = prepare_agent("edp_td3", fake_dataset(), 256, chunk, args.seeds)
    print(f"  compiled the training ({args.seeds} runs): {res['compile_s']:.1f} s", file=sys.stderr)

    before = pace(run_chunk, chunk, alone_s)
    box = {}

    def compile_beside():
        try:
            box["s"] = compile_evaluation(args.seeds, args.episodes)
        except Exception as e:  # noqa: BLE001 - re-raised below, after the paces
            box["error"] = e

    thread = threading.Thread(target=compile_beside, daemon=True)
    thread.start()
    during = pace(run_chunk, chunk, while_alive=thread)
    thread.join()
    if "error" in box:
        raise box["error"]
    after = pace(run_chunk, chunk, alone_s)

    alone = float(np.median(before + after))
    beside = float(np.median(during))
    device, device_line = runinfo.benchmark_device()
    report = {
        **runinfo.provenance(__file__, argv),
        **device,
        "seeds": args.seeds,
        "chunk": chunk,
        "episodes": args.episodes,
        "train_compile_s": res["compile_s"],
        "eval_compile_s": box["s"],
        "steps_per_s_alone": alone,
        "steps_per_s_beside_compile": beside,
        "ratio_beside_over_alone": beside / alone,
        "chunks": {"before": before, "during": during, "after": after},
    }
    lines = [
        device_line,
        f"EDP-TD3, {args.seeds} runs in one program, {chunk} updates per chunk (chunk medians)",
        f"  alone (before and after):        {alone:9.1f} steps/s "
        f"({len(before) + len(after)} chunks)",
        f"  beside the evaluation's compile: {beside:9.1f} steps/s ({len(during)} chunks)",
        f"  ratio beside / alone: {beside / alone:.2f}",
        f"  the evaluation's compile ({args.episodes} episodes, hopper, EAS-50): {box['s']:.1f} s",
        f"  the training's compile: {res['compile_s']:.1f} s",
    ]
    runinfo.finish_benchmark(lines, report, args.out)


if __name__ == "__main__":
    main()
