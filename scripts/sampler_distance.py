"""How far each sampler's actions are from the diffusion policy it samples, on dataset states.

    python scripts/sampler_distance.py RUN --step N [--states 200] [--samples 256] [--nfe 15]
        [--paper-nfe 15 30 50] [--seed-index 0] [--out FILE.json]

The reference is the trained model's own ancestral sampler, DDPM over all K diffusion steps
(the chain its loss, Eqn 2, is the bound of), and a second, independent DDPM draw gives the
floor any sampler's distance sits on (finite samples). For `--states` observations spread evenly
over the run's dataset it draws `--samples` actions per state from each sampler (no EAS) and
prints, per sampler and per state averaged: the sliced Wasserstein-1 distance to the reference's
actions (random directions, in the [-1, 1] action box); the spread, the std over a state's samples
against the reference's (under 1: the sampler is narrower than the policy); and the distance
between their means. The samplers are the samplers table's at `--nfe` (`experiments.tables.
POLICY_SAMPLERS`) and the paper's (DPM-Solver-3, time-uniform) at each of `--paper-nfe`. The
fidelity benchmark (`benchmarks/sampler_fidelity.py`) asks the same of targets with exact scores;
this asks it of a policy that was trained.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_edp.agents import edp
from mjx_edp.diffusion.samplers import SamplingConfig
from mjx_edp.eval import probe
from mjx_edp.experiments.tables import POLICY_SAMPLERS, SAMPLER_LABELS

PAPER = "dpm3_time_uniform"
DIRECTIONS = 64


def sliced_w1(x: np.ndarray, y: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Per state, the mean over `dirs` of W1 between the projections of `x` and `y`, each
    (samples, states, act_dim) with equal sample counts: (states,)."""
    px, py = np.sort(x @ dirs.T, axis=0), np.sort(y @ dirs.T, axis=0)
    return np.abs(px - py).mean(axis=(0, 2))


def compare(x: np.ndarray, ref: np.ndarray, dirs: np.ndarray) -> dict:
    spread = x.std(0) / np.maximum(ref.std(0), 1e-6)  # (states, act_dim)
    return {
        "sw1": float(sliced_w1(x, ref, dirs).mean()),
        "spread_ratio": float(spread.mean()),
        "mean_offset": float(np.linalg.norm(x.mean(0) - ref.mean(0), axis=-1).mean()),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run")
    p.add_argument("--step", type=int, required=True)
    p.add_argument("--states", type=int, default=200)
    p.add_argument("--samples", type=int, default=256)
    p.add_argument("--nfe", type=int, default=15)
    p.add_argument("--paper-nfe", type=int, nargs="*", default=[15, 30, 50])
    p.add_argument("--seed-index", type=int, default=0)
    p.add_argument("--out", default=None, metavar="FILE.json")
    args = p.parse_args(argv)
    run, state, _ = probe.edp_seed(args.run, args.step, args.seed_index)
    obs, _ = probe.dataset_states(run.config, args.states)
    obs = jnp.broadcast_to(obs, (args.samples, args.states, run.obs_dim))
    base = dataclasses.replace(run.spec.sampling, num_candidates=1)

    def draw(sampling: SamplingConfig, *seeds: int) -> tuple[list[np.ndarray], float]:
        """One compile, then a draw per seed; the seconds are the first draw's."""
        fn = jax.jit(lambda k: edp.sample_actions(state, state.policy, obs, k, sampling))
        fn(jax.random.PRNGKey(seeds[0])).block_until_ready()  # compile
        t0 = time.perf_counter()
        outs = [np.asarray(fn(jax.random.fold_in(jax.random.PRNGKey(seeds[0]), 1)))]
        secs = time.perf_counter() - t0
        outs += [np.asarray(fn(jax.random.fold_in(jax.random.PRNGKey(s), 1))) for s in seeds[1:]]
        return outs, secs

    (ref, ref2), ref_s = draw(dataclasses.replace(base, method="ddpm"), 0, 1)
    dirs = np.random.default_rng(0).normal(size=(DIRECTIONS, run.act_dim))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    rows_out = [
        {"sampler": f"DDPM, all {state.config.num_diffusion_steps} steps (another draw)",
         "nfe": state.config.num_diffusion_steps, "seconds": ref_s, **compare(ref2, ref, dirs)}
    ]  # fmt: skip
    plan = [(name, args.nfe) for name in POLICY_SAMPLERS]
    plan += [(PAPER, n) for n in args.paper_nfe if n != args.nfe]
    for name, nfe in plan:
        sampling = dataclasses.replace(base, nfe=nfe, **dict(POLICY_SAMPLERS[name]))
        (x,), secs = draw(sampling, 2)
        rows_out.append(
            {"sampler": SAMPLER_LABELS[name], "nfe": nfe, "seconds": secs, **compare(x, ref, dirs)}
        )
    print(f"{args.run} step {args.step}, seed index {args.seed_index}: {args.states} dataset states "
          f"x {args.samples} samples; reference DDPM over all K steps")  # fmt: skip
    print("| sampler | NFE | sliced W1 | spread / reference | mean offset | seconds |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in rows_out:
        print(f"| {r['sampler']} | {r['nfe']} | {r['sw1']:.4f} | {r['spread_ratio']:.3f} | "
              f"{r['mean_offset']:.4f} | {r['seconds']:.2f} |")  # fmt: skip
    if args.out:
        record = {
            "command": "python scripts/sampler_distance.py " + " ".join(sys.argv[1:] if argv is None else argv),
            "run": args.run, "step": args.step, "seed_index": args.seed_index,
            "states": args.states, "samples": args.samples, "device": jax.devices()[0].device_kind,
            "rows": rows_out,
        }  # fmt: skip
        with open(args.out, "w") as f:
            json.dump(record, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
