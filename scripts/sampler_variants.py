"""Does a diffusion policy switch between its data's modes from step to step? One table per run.

    python scripts/sampler_variants.py RUN [RUN ...] --checkpoints 60000,100000 [--episodes N]
        [--variants eas,eas_episode,one,one_episode,zero] [--backend c|mjx] [--out FILE.json]

Evaluates the same checkpoints and episodes (the same resets) with five samplers and prints
mean ± std over seeds (of each seed's mean score) per checkpoint:
- `eas`: the run's own sampler (EAS over `sampling.num_candidates` DPM-Solver samples);
- `eas_episode`: the same with `episode_noise` (every candidate's a_K and EAS's draw frozen for
  the episode);
- `one`: one diffusion sample per step (EAS off);
- `one_episode`: one sample whose a_K is drawn once per episode (`sampling.episode_noise`);
- `zero`: one sample from a_K = 0 (C.4's deterministic sampling).

How to read it: if fresh noise every step makes the policy alternate between gaits of a mixed
dataset (medium and expert halves), freezing the noise per episode commits each episode to one
and `one_episode` scores near `zero`, above `one` (DPM-Solver maps a_K to the action continuously
in the state, so one a_K keeps nearby states on one branch of the policy). If instead the samples
away from the centre are worse actions, `one_episode` scores at or below `one`: a frozen a_K off
the centre biases every step of its episode the same way, where fresh draws average out, and
`zero` beats both (hopper-medium-expert EDP-IQL, docs/findings.md, section 3).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax
import numpy as np

from mjx_edp.eval import __main__ as eval_cli
from mjx_edp.eval import batch
from mjx_edp.run import runinfo
from mjx_edp.run.checkpoint import CheckpointError
from mjx_edp.run.config import ConfigError

VARIANTS = {
    "eas": {},
    "eas_episode": {"episode_noise": True},
    "one": {"num_candidates": 1},
    "one_episode": {"num_candidates": 1, "episode_noise": True},
    "zero": {"num_candidates": 1, "init_noise_scale": 0.0},
}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("runs", nargs="+")
    p.add_argument("--checkpoints", required=True, help="all, last, or comma-separated steps")
    p.add_argument("--episodes", type=int, default=None, help="per seed (default: the runs')")
    p.add_argument("--variants", default=",".join(VARIANTS))
    p.add_argument("--backend", choices=("c", "mjx"), default=None, help="default: c on CPU")
    p.add_argument("--seed", type=int, default=None, help="evaluation seed (default: the run's)")
    p.add_argument("--out", default=None, help="write the table's numbers as JSON here")
    args = p.parse_args(argv)
    names = args.variants.split(",")
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        print(f"error: unknown variants {unknown}; choose from {list(VARIANTS)}", file=sys.stderr)
        return 2
    backend = args.backend or ("c" if jax.default_backend() == "cpu" else "mjx")
    try:
        # the eval CLI's parsing and checks of runs and checkpoints
        given = eval_cli.parse(
            [*(f"run={r}" for r in args.runs), f"checkpoints={args.checkpoints}"]
        )
        loaded = [batch.load_run(r, given.checkpoints) for r in given.runs]
        jobs = [(r, n, batch.with_sampling(r, VARIANTS[n])) for r in loaded for n in names]
    except (ConfigError, CheckpointError) as e:  # one line naming the problem
        print(f"error: {e}", file=sys.stderr)
        return 2
    episodes = args.episodes or max(r.config.eval.episodes for r in loaded)
    t0 = time.perf_counter()
    # One call: variants that share a program (a runtime knob: zero vs one) compile once.
    results, timing = batch.evaluate_runs([j[2] for j in jobs], episodes, args.seed, backend)
    rows, table = [], {}  # table: (run, step) -> variant -> row
    for (run, name, _), res in zip(jobs, results, strict=True):
        per_seed = np.asarray(res["scores"]).mean(-1)  # (ckpts, seeds)
        for i, step in enumerate(res["steps"]):
            rows.append(
                {
                    "run": str(run.run_dir),
                    "step": int(step),
                    "variant": name,
                    "mean": float(per_seed[i].mean()),
                    "seed_std": float(per_seed[i].std()),
                    "per_seed": per_seed[i].tolist(),
                    "episodes": int(np.asarray(res["scores"])[i].size),
                }
            )
            table.setdefault((run.run_dir.name, int(step)), {})[name] = rows[-1]
    print(f"{episodes} episodes per seed, physics {backend}, {jax.devices()[0].device_kind}")
    print(
        f"compile {timing['compile_s']:.0f} s, run {timing['run_s']:.0f} s in {timing['programs']} programs\n"
    )
    print("| run | step | " + " | ".join(names) + " |")
    print("|---|---:|" + "---:|" * len(names))
    for (run, step), cell in table.items():
        vals = " | ".join(f"{cell[n]['mean']:.1f} ± {cell[n]['seed_std']:.1f}" for n in names)
        print(f"| {run} | {step} | {vals} |")
    if args.out:
        doc = {
            **runinfo.provenance(__file__, argv),
            "backend": backend,
            "device": jax.devices()[0].device_kind,
            "episodes_per_seed": episodes,
            "timing": timing,
            "wall_s": time.perf_counter() - t0,
            "variants": {n: VARIANTS[n] for n in names},
            "rows": rows,
        }
        with open(args.out, "w") as f:
            json.dump(doc, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
