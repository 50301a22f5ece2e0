"""What XLA's persistent compilation cache saves on the runner's batched evaluations: programs of
one structure (the ablation and EAS cells of one env, one run's checkpoints each) evaluated one
after another, as `experiments run --deferred-eval` does, side by side in one run:

    python benchmarks/compile_cache.py                         # CPU: hopper, 3 programs
    python benchmarks/compile_cache.py --env ant_maze --programs 2

Each way is a fresh process (XLA reads the cache options once) evaluating `--programs` runs of
freshly initialised agent states (one structure, other weights) through `batch.evaluate_runs`:
- `no_cache`: no persistent cache (the baseline);
- `cache_no_clear`: a fresh cache, but JAX's in-process tracing caches kept between programs,
  as before `evaluate_runs` cleared them (`jax.clear_caches` made a no-op): a later lowering
  of the structure may differ from the first in helper functions' names, and miss;
- `cache`: a fresh cache, as `evaluate_runs` runs now (the second program of a kind hits);
- `warm_cache`: a new process on `cache`'s directory (a later command on the same machine).
Compile time is the `lower().compile()` of each program (`timing.compile_s`): tracing and
lowering, which a cache hit still pays, and XLA's compile, which it skips; run times are
reported apart. `cache_entries` names the evaluation programs XLA compiled into each cache (one
per distinct lowering). The ratio is of the later programs' compile times, no_cache over cache.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

WAYS = ("no_cache", "cache_no_clear", "cache", "warm_cache")


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--env", default="hopper", choices=["hopper", "walker2d", "halfcheetah", "ant_maze"]
    )
    p.add_argument("--algo", default="edp_td3", help="edp_td3 / edp_iql / edp_crr (EAS) or td3bc")
    p.add_argument("--programs", type=int, default=3, help="evaluations of one structure")
    p.add_argument("--checkpoints", type=int, default=2, help="checkpoints per run")
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--horizon", type=int, default=20, help="steps per episode")
    p.add_argument("--backend", default="mjx", choices=["mjx", "c"])
    p.add_argument("--out", default=None, help="write the results as JSON here")
    p.add_argument("--worker", choices=WAYS, default=None, help=argparse.SUPPRESS)
    return p.parse_args(argv)


def worker(args) -> dict:
    """One way, in this process: evaluate `--programs` runs one after another."""
    import jax

    from mjx_edp.eval import batch
    from mjx_edp.run.config import AlgoSection, EnvSection, EvalSection, RunConfig
    from mjx_edp.run.setup import build_agent, build_env

    if args.worker == "cache_no_clear":
        jax.clear_caches = lambda: None  # the behaviour before evaluate_runs cleared them
    cfg = RunConfig(
        env=EnvSection(args.env, episode_length=args.horizon),
        algo=AlgoSection(args.algo),
        eval=EvalSection(episodes=args.episodes, backend=args.backend),
        num_seeds=args.seeds,
    ).resolve()
    agent = build_agent(cfg)
    env = build_env(cfg)
    obs_dim, act_dim = env.observation_size, env.action_size
    steps = [1000 * (c + 1) for c in range(args.checkpoints)]
    per_program = []
    for p in range(args.programs):
        n = args.checkpoints * args.seeds
        keys = jax.random.split(jax.random.PRNGKey(100 + p), n)
        states = jax.vmap(lambda k: agent.init(k, obs_dim, act_dim))(keys)
        states = jax.tree.map(
            lambda x: x.reshape((args.checkpoints, args.seeds) + x.shape[1:]), states
        )
        run = batch.RunCheckpoints(Path("."), cfg, steps, states, obs_dim, act_dim)
        t = time.perf_counter()
        _, timing = batch.evaluate_runs([run], args.episodes, backend=args.backend)
        per_program.append(
            {
                "compile_s": round(timing["compile_s"], 2),
                "run_s": round(timing["run_s"], 3),
                "total_s": round(time.perf_counter() - t, 2),
            }
        )
    device = f"{jax.devices()[0].device_kind} ({jax.default_backend()}, {os.cpu_count()} cores)"
    return {"way": args.worker, "device": device, "jax": jax.__version__, "programs": per_program}


def run_way(way: str, argv: list[str], cache: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    if cache is not None:
        env["JAX_COMPILATION_CACHE_DIR"] = cache
    with tempfile.NamedTemporaryFile(suffix=".json") as f:
        cmd = [sys.executable, __file__, *argv, "--worker", way, "--out", f.name]
        r = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if r.returncode != 0:
            sys.exit(f"compile_cache.py: the {way} worker failed:\n{r.stderr[-3000:]}")
        return json.loads(Path(f.name).read_text())


def main(argv=None) -> dict:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(argv)
    if args.worker:
        res = worker(args)
        if args.out:
            Path(args.out).write_text(json.dumps(res))
        return res
    passed = [a for i, a in enumerate(argv) if a != "--out" and (i == 0 or argv[i - 1] != "--out")]
    with tempfile.TemporaryDirectory() as tmp:
        caches = {"no_cache": None, "cache_no_clear": f"{tmp}/a", "cache": f"{tmp}/b"}
        caches["warm_cache"] = caches["cache"]
        ways = {}
        for way in WAYS:
            ways[way] = run_way(way, passed, caches[way])
            c = [p["compile_s"] for p in ways[way]["programs"]]
            print(
                f"{way:15s} compile per program (s): " + " ".join(f"{x:6.1f}" for x in c),
                flush=True,
            )
        entries = {  # the evaluation programs XLA compiled into each cache ("<name>-<hash>-cache")
            w: sorted(
                n[: -len("-cache")]
                for n in os.listdir(caches[w])
                if n.startswith("jit_evaluate") and n.endswith("-cache")
            )
            for w in ("cache_no_clear", "cache")
        }

    def later(way):  # the programs after the first of its structure
        return sum(p["compile_s"] for p in ways[way]["programs"][1:])

    ratio = later("no_cache") / max(later("cache"), 1e-9)
    from mjx_edp.run import runinfo  # imports jax: after the flags are set

    result = {
        **runinfo.provenance(__file__, argv),
        "benchmark": "compile_cache",
        "device": ways["no_cache"]["device"],
        "jax": ways["no_cache"]["jax"],
        "env": args.env,
        "algo": args.algo,
        "backend": args.backend,
        "programs": args.programs,
        "policies_per_program": args.checkpoints * args.seeds,
        "episodes": args.episodes,
        "horizon": args.horizon,
        "ways": {w: ways[w]["programs"] for w in WAYS},
        "cache_entries": entries,
        "later_compile_s": {w: round(later(w), 2) for w in WAYS},
        "ratio_later_compile_no_cache_over_cache": round(ratio, 2),
    }
    print(f"device: {result['device']}; {args.env} {args.algo}, physics {args.backend}")
    print(
        "evaluation programs XLA compiled: "
        + ", ".join(f"{w} {len(e)}" for w, e in entries.items())
        + f" (of {args.programs} lowerings of one structure)"
    )
    print(
        f"compile of programs 2..{args.programs}: no cache {later('no_cache'):.1f} s, "
        f"cache without clearing {later('cache_no_clear'):.1f} s, cache {later('cache'):.1f} s; "
        f"ratio no cache / cache {ratio:.1f}x"
    )
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=2)
    return result


if __name__ == "__main__":
    main()
