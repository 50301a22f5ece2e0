"""Training-update speed of EDP (TD3 / CRR / IQL), TD3+BC and Diffusion-QL, side by side in one run.

    python benchmarks/train_step.py [--num-seeds 8] [--out results.json]

Locomotion shapes (obs 17, act 6), batch 256, locomotion presets; updates fused in `lax.scan`
chunks with batches sampled on the device (`run_updates`). Compile time is reported apart from
run time. FLOPs per update are the matmul FLOPs of the update's jaxpr (dot_generals, scans
multiplied out, conds averaged over branches: TD3+BC's actor branch runs every 2nd step), with
XLA's own `cost_analysis()` count shown beside it. On CPU the achieved matmul GFLOP/s is compared
with a matmul roofline measured in the same run: a dependent chain of 256-row matmuls with the
networks' shapes (17+6+16 -> 256 -> 256 -> 256 -> 39), and a 256^3 square chain for reference.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_edp.run import runinfo

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from mjx_edp.agents import make_agent, run_updates  # noqa: E402
from mjx_edp.data.dataset import Transitions, sample_batch  # noqa: E402

AGENTS = {
    "EDP-TD3": "edp_td3",
    "EDP-CRR": "edp_crr",
    "EDP-IQL": "edp_iql",
    "TD3+BC": "td3bc",
    "Diffusion-QL": "diffusion_ql",
}
OBS, ACT = 17, 6


# ---------------------------------------------------------------- FLOP counting


def _sub_jaxprs(eqn):
    for v in eqn.params.values():
        if isinstance(v, jax.extend.core.ClosedJaxpr):
            yield v.jaxpr
        elif isinstance(v, jax.extend.core.Jaxpr):
            yield v


def matmul_flops(jaxpr) -> float:
    """2 * M * N * K summed over the dot_generals of a jaxpr, recursing into sub-programs."""
    total = 0.0
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        if name == "dot_general":
            (lc, _), _ = eqn.params["dimension_numbers"]
            lhs = eqn.invars[0].aval.shape
            k = np.prod([lhs[i] for i in lc]) if lc else 1
            total += 2.0 * float(np.prod(eqn.outvars[0].aval.shape)) * float(k)
        elif name == "scan":
            total += eqn.params["length"] * matmul_flops(eqn.params["jaxpr"].jaxpr)
        elif name == "cond":
            branches = eqn.params["branches"]
            total += float(np.mean([matmul_flops(b.jaxpr) for b in branches]))
        elif name == "while":
            total += matmul_flops(eqn.params["body_jaxpr"].jaxpr)  # trip count unknown: once
        else:
            for sub in _sub_jaxprs(eqn):
                total += matmul_flops(sub)
    return total


def xla_flops(compiled) -> float | None:
    try:
        ca = compiled.cost_analysis()
    except Exception:  # not every backend implements it
        return None
    if isinstance(ca, list | tuple):
        ca = ca[0] if ca else {}
    return float(ca.get("flops", 0.0)) or None if ca else None


# ---------------------------------------------------------------- roofline


def matmul_chain(rows: int, shapes: list[tuple[int, int]], iters: int):
    """A compiled dependent chain of (rows x k) @ (k x n) matmuls, run `iters` times; its FLOPs."""
    key = jax.random.key(0)
    ws = [
        jax.random.normal(jax.random.fold_in(key, i), (k, n)) / np.sqrt(k)
        for i, (k, n) in enumerate(shapes)
    ]
    x0 = jax.random.normal(key, (rows, shapes[0][0]))

    def body(x, _):
        h = x
        for w in ws:
            h = h @ w
        return x0 + 0.5 * h, None  # keeps the chain dependent and the values bounded

    fn = jax.jit(lambda x: jax.lax.scan(body, x, None, length=iters)[0])
    fn(x0).block_until_ready()
    flops = iters * sum(2.0 * rows * k * n for k, n in shapes)
    return (lambda: fn(x0).block_until_ready()), flops


# ---------------------------------------------------------------- agents


def fake_dataset(n: int = 100_000) -> Transitions:
    k = jax.random.split(jax.random.key(123), 4)
    obs = jax.random.normal(k[0], (n, OBS))
    return Transitions(
        obs=obs,
        action=jax.random.uniform(k[1], (n, ACT), minval=-0.999, maxval=0.999),
        reward=jax.random.normal(k[2], (n,)),
        next_obs=obs + 0.01 * jax.random.normal(k[3], (n, OBS)),
        terminal=jnp.zeros(n),
        timeout=jnp.zeros(n),
    )


def prepare_agent(name, data, batch, chunk, n_seeds, unroll=1):
    """Compile the fused chunk; return (run-one-chunk callable, result dict with FLOPs/compile)."""
    agent = make_agent(name, batch_size=batch)
    key = jax.random.key(0)
    res = {"agent": name, "num_seeds": n_seeds}
    state = agent.init(key, OBS, ACT)
    if n_seeds == 1:
        one_batch = sample_batch(data, key, batch)
        jaxpr = jax.make_jaxpr(agent.update)(state, one_batch, key).jaxpr
        res["flops_per_update"] = matmul_flops(jaxpr)
        res["xla_flops_per_update"] = xla_flops(
            jax.jit(agent.update).lower(state, one_batch, key).compile()
        )

    def fused(s, k):
        return run_updates(agent.update, s, data, k, chunk, batch, unroll=unroll)

    if n_seeds == 1:
        fn, keys = jax.jit(fused), key
    else:
        fn = jax.jit(jax.vmap(fused))
        keys = jax.random.split(key, n_seeds)
        state = jax.vmap(lambda k: agent.init(k, OBS, ACT))(keys)
    t = time.perf_counter()
    compiled = fn.lower(state, keys).compile()
    res["compile_s"] = time.perf_counter() - t
    box = {"state": compiled(state, keys)[0]}  # warm-up chunk
    jax.block_until_ready(box["state"])

    def run_chunk():
        box["state"], _ = compiled(box["state"], keys)
        jax.block_until_ready(box["state"])

    return run_chunk, res


def timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def versions() -> dict:
    import flax
    import optax

    return {
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": jax.lib.__version__ if hasattr(jax.lib, "__version__") else None,
        "flax": flax.__version__,
        "optax": optax.__version__,
        "numpy": np.__version__,
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--chunk", type=int, default=None, help="updates per scan (CPU 20, GPU 1000)")
    p.add_argument("--chunks", type=int, default=5, help="timed rounds (best and median kept)")
    p.add_argument("--num-seeds", type=int, default=1, help="also time N seeds vmapped")
    p.add_argument("--agents", default=",".join(AGENTS), help="comma-separated subset")
    p.add_argument(
        "--unroll",
        default="",
        help="comma-separated lax.scan unroll factors to time as well, for the first agent "
        "and one seed (e.g. 2,4,8)",
    )
    p.add_argument("--out", default=None, help="write JSON here")
    args = p.parse_args(argv)

    dev = jax.devices()[0]
    on_cpu = dev.platform == "cpu"
    chunk = args.chunk or (20 if on_cpu else 1000)
    data = fake_dataset()
    report = {
        **runinfo.provenance(__file__, argv),
        "device_kind": dev.device_kind,
        "platform": dev.platform,
        "num_devices": jax.device_count(),
        "cpu_count": os.cpu_count(),
        "versions": versions(),
        "batch": args.batch,
        "chunk": chunk,
        "chunks": args.chunks,
        "num_seeds": args.num_seeds,
        "matmul_precision": str(jax.config.jax_default_matmul_precision),
        "agents": {},
    }
    rows = args.batch
    iters = 200 if on_cpu else 2000
    chains = {
        # the networks' shapes: (17 + 6 + 16) -> 256 -> 256 -> 256 -> 39
        "mlp_chain": matmul_chain(
            rows, [(OBS + ACT + 16, 256), (256, 256), (256, 256), (256, 39)], iters
        ),
        "square": matmul_chain(rows, [(256, 256)] * 4, iters),
    }
    labels = args.agents.split(",")
    runs = {}
    for label in labels:
        for n in sorted({1, args.num_seeds}):
            runs[(label, n)] = prepare_agent(AGENTS[label], data, args.batch, chunk, n)
            print(
                f"  compiled {label} x{n}: {runs[(label, n)][1]['compile_s']:.1f} s",
                file=sys.stderr,
            )
    unrolls = [int(u) for u in args.unroll.split(",") if u.strip()]
    for u in unrolls:
        runs[(labels[0], 1, u)] = prepare_agent(AGENTS[labels[0]], data, args.batch, chunk, 1, u)
        print(
            f"  compiled {labels[0]} unroll {u}: {runs[(labels[0], 1, u)][1]['compile_s']:.1f} s",
            file=sys.stderr,
        )
    # Round-robin timing: every round times the roofline chains and one chunk of every agent, so a
    # machine shared with other work slows all of them alike. Best and median over rounds.
    samples = {k: [] for k in list(chains) + list(runs)}
    for _ in range(args.chunks):
        for name, (fn, _) in chains.items():
            samples[name].append(timed(fn))
        for k, (fn, _) in runs.items():
            samples[k].append(timed(fn))
    for name, (_, flops) in chains.items():
        report[f"roofline_gflops_{name}"] = flops / min(samples[name]) / 1e9
        report[f"roofline_gflops_{name}_median"] = flops / float(np.median(samples[name])) / 1e9
    for label in labels:
        r = runs[(label, 1)][1]
        its = chunk / min(samples[(label, 1)])
        r["it_per_s"], r["it_per_s_median"] = its, chunk / float(np.median(samples[(label, 1)]))
        r["gflops"] = r["flops_per_update"] * its / 1e9
        r["roofline_fraction"] = r["gflops"] / report["roofline_gflops_mlp_chain"]
        r["roofline_fraction_square"] = r["gflops"] / report["roofline_gflops_square"]
        r["roofline_fraction_median"] = (
            r["flops_per_update"]
            * r["it_per_s_median"]
            / 1e9
            / report["roofline_gflops_mlp_chain_median"]
        )
        if args.num_seeds > 1:
            v = runs[(label, args.num_seeds)][1]
            r[f"it_per_s_{args.num_seeds}seeds"] = (
                args.num_seeds * chunk / min(samples[(label, args.num_seeds)])
            )
            r[f"compile_s_{args.num_seeds}seeds"] = v["compile_s"]
        report["agents"][label] = r

    a = report["agents"]
    ratios = {}
    if "EDP-TD3" in a and "TD3+BC" in a:
        ratios["EDP-TD3 / TD3+BC"] = a["EDP-TD3"]["it_per_s"] / a["TD3+BC"]["it_per_s"]
    if "Diffusion-QL" in a:
        for lab in ("EDP-TD3", "EDP-CRR", "EDP-IQL"):
            if lab in a:
                ratios[f"{lab} / Diffusion-QL"] = a[lab]["it_per_s"] / a["Diffusion-QL"]["it_per_s"]
    report["ratios"] = ratios
    if unrolls:  # same update, same seed: only the scan's unroll differs
        base = a[labels[0]]["it_per_s"]
        report["unroll"] = {
            "agent": labels[0],
            "it_per_s": {"1": base},
            "compile_s": {"1": a[labels[0]]["compile_s"]},
        }
        for u in unrolls:
            report["unroll"]["it_per_s"][str(u)] = chunk / min(samples[(labels[0], 1, u)])
            report["unroll"]["compile_s"][str(u)] = runs[(labels[0], 1, u)][1]["compile_s"]

    print(
        f"\ndevice: {dev.device_kind} ({dev.platform}), jax {jax.__version__}, batch {args.batch}"
    )
    print(
        f"updates per scan chunk: {chunk}, timed rounds: {args.chunks} (best shown; JSON has medians)"
    )
    print(
        f"matmul roofline: {report['roofline_gflops_mlp_chain']:.1f} GFLOP/s (network shapes), "
        f"{report['roofline_gflops_square']:.1f} GFLOP/s (256^3)"
    )
    hdr = f"{'agent':<13} {'it/s':>8} {'median':>8} {'compile s':>9} {'GFLOP/upd':>9} {'XLA GFLOP':>9} {'GFLOP/s':>8} {'roofline':>8} {'(256^3)':>8}"
    if args.num_seeds > 1:
        hdr += f" {'it/s x' + str(args.num_seeds):>12}"
    print(hdr)
    for label, r in a.items():
        xf = r["xla_flops_per_update"]
        line = (
            f"{label:<13} {r['it_per_s']:>8.1f} {r['it_per_s_median']:>8.1f} {r['compile_s']:>9.1f} "
            f"{r['flops_per_update'] / 1e9:>9.3f} {(xf or float('nan')) / 1e9:>9.3f} "
            f"{r['gflops']:>8.1f} {100 * r['roofline_fraction']:>7.1f}% "
            f"{100 * r['roofline_fraction_square']:>7.1f}%"
        )
        if args.num_seeds > 1:
            line += f" {r[f'it_per_s_{args.num_seeds}seeds']:>12.1f}"
        print(line)
    print("ratios (it/s):")
    for k, v in ratios.items():
        ref = "  (paper, GPU: 412/689 = 0.60)" if k.startswith("EDP-TD3 / TD3") else ""
        print(f"  {k:<24} {v:.2f}{ref}")
    if unrolls:
        un = report["unroll"]
        print(f"lax.scan unroll, {un['agent']}, one seed (ratio to unroll 1):")
        for u, its in un["it_per_s"].items():
            print(
                f"  unroll {u:>2}: {its:>9.1f} it/s  {its / un['it_per_s']['1']:.2f}x  "
                f"(compile {un['compile_s'][u]:.1f} s)"
            )
    if args.out:
        with open(args.out, "w") as f:
            json.dump(report, f, indent=2)
        print(f"wrote {args.out}")
    return report


if __name__ == "__main__":
    main()
