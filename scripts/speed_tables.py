"""Print the README's speed tables (markdown) from the benchmark JSON in benchmarks/results/.

python scripts/speed_tables.py            # CPU tables, after running the benchmarks it reads
python scripts/speed_tables.py --gpu      # GPU tables (benchmarks/run_gpu.sh results)
python scripts/speed_tables.py --readme   # rewrite the README's speed sections in place
"""

from __future__ import annotations

import json
import os
import sys

RESULTS = os.path.join(os.path.dirname(__file__), "..", "benchmarks", "results")


def _load(name):
    path = os.path.join(RESULTS, name)
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def env_table(r) -> list[str]:
    out = [
        f"Env throughput, `python benchmarks/env_throughput.py` ({r['device']}, {r['cpu_cores']} cores): "
        "env-steps/s at the best batch size, and the ratio to native MuJoCo C on the same model.",
        "",
        "| env | backend | best batch | ours | C, 1 thread | ratio | C rollout, all cores | ratio |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for key, row in r["envs"].items():
        backend = "c" if key.endswith("_c") else "mjx"
        roll = next(v for k, v in row.items() if k.startswith("native_rollout"))
        out.append(
            f"| {key.removesuffix('_c')} | {backend} | {row['best_batch']} | {row['best_steps_per_s']:,.0f} | "
            f"{row['native_1thread']:,.0f} | {row['ratio_vs_native_1thread']:.2f} | {roll:,.0f} | "
            f"{row['ratio_vs_rollout']:.2f} |"
        )
    costs = r.get("ant_maze_large_cost_vs_bare")
    if costs:
        out += [
            "",
            "Ant-maze large vs the bare ant (MJX, cost per step): "
            + ", ".join(f"batch {b}: {c:.2f}x" for b, c in costs.items())
            + ".",
        ]
    return out


def train_table(r) -> list[str]:
    seeds = [
        k
        for k in next(iter(r["agents"].values()))
        if k.startswith("it_per_s_") and k.endswith("seeds")
    ]
    out = [
        f"Training update, `python benchmarks/train_step.py` ({r['device_kind']} ({r['platform']}), {r['cpu_count']} cores): batch 256, "
        f"locomotion shapes, updates fused in `lax.scan`; matmul roofline measured in the same run: "
        f"{r['roofline_gflops_mlp_chain']:.0f} GFLOP/s.",
        "",
        "| agent | it/s | compile s | GFLOP/update | GFLOP/s | of roofline |"
        + "".join(f" {s} |" for s in seeds),
        "|---|---:|---:|---:|---:|---:|" + "---:|" * len(seeds),
    ]
    for label, a in r["agents"].items():
        out.append(
            f"| {label} | {a['it_per_s']:.1f} | {a['compile_s']:.1f} | {a['flops_per_update'] / 1e9:.2f} | "
            f"{a['gflops']:.0f} | {100 * a['roofline_fraction']:.0f}% |"
            + "".join(f" {a[s]:.1f} |" for s in seeds)
        )
    out += [
        "",
        "Ratios: "
        + ", ".join(f"{k} = {v:.2f}" for k, v in r["ratios"].items())
        + " (paper, on its GPU: EDP-TD3 / TD3+BC = 412/689 = 0.60).",
    ]
    un = r.get("unroll")
    if un:
        base = un["it_per_s"]["1"]
        out += [
            "",
            f"`lax.scan` unroll ({un['agent']}, one run; `--unroll`): "
            + "; ".join(
                f"unroll {k}: {v:,.0f} it/s ({v / base:.2f}x, compile {un['compile_s'][k]:.1f} s)"
                for k, v in un["it_per_s"].items()
            )
            + ".",
        ]
    return out


def cmdbuf_table(r) -> list[str]:
    """EDP-TD3 with XLA's command buffers extended to while loops (`run_gpu.sh`'s `run_cmdbuf`,
    its own process), beside `train_step_{kind}.json`'s EDP-TD3 from the same machine."""
    a = r["agents"]["EDP-TD3"]
    base = _load(f"train_step_{r['platform']}.json")
    line = (
        f"EDP-TD3 with XLA command buffers over the scan's while loop "
        f"(`XLA_FLAGS=--xla_gpu_enable_command_buffer=...,WHILE,CONDITIONAL`, {r['device_kind']}): "
        f"{a['it_per_s']:,.0f} it/s"
    )
    if base and "EDP-TD3" in base["agents"] and base["device_kind"] == r["device_kind"]:
        b = base["agents"]["EDP-TD3"]["it_per_s"]
        line += f" vs {b:,.0f} it/s without them in the table above: {a['it_per_s'] / b:.2f}x"
    return [line + "."]


def _termination_note(r) -> str:
    if r.get("full_length_episodes") is None:  # older files: episodes ended at a fall
        return ", episodes end when the untrained policy falls"
    return ", every episode runs the whole horizon" if r["full_length_episodes"] else ""


def eval_table(r) -> list[str]:
    seq = r["sequential"]["env_steps_per_s"]
    out = [
        f"Evaluation, `python benchmarks/eval_throughput.py` ({r['device']}, {r['env']}, physics backend "
        f"{r['backend']}, EAS-{r['candidates']} over DPM-Solver-{r['nfe']}, {r['horizon']}-step horizon"
        f"{_termination_note(r)}): "
        f"env-steps/s vs the authors' way (one Gymnasium env, a jitted per-step policy call): {seq:,.0f}.",
        "",
        "| episodes | env-steps/s | vs sequential | compile s |",
        "|---:|---:|---:|---:|",
    ]
    for b in r["batched"]:
        out.append(
            f"| {b['episodes']} | {b['env_steps_per_s']:,.0f} | {b['ratio_vs_sequential']:.2f} | {b['compile_s']:.1f} |"
        )
    if r.get("cpu_ratio_bound_at_roofline"):
        out += [
            "",
            f"Ceiling on this CPU: {r['policy_flops'] / 1e9:.3f} GFLOP of policy per env step either "
            f"way, so at the measured matmul roofline no batching can exceed "
            f"{r['cpu_ratio_bound_at_roofline']:.2f}x the sequential loop.",
        ]
    return out


def gen_table(r) -> list[str]:
    if "runs" in r:  # the CPU file merges two invocations (1M and 100k transitions)
        runs = r["runs"].get("transitions_1M", []) + r["runs"].get("transitions_100k", [])
    else:  # one invocation of the benchmark, as written by --out
        runs = r["results"]
    ratio = any("baseline" in run for run in runs)
    out = [
        f"Dataset generation, `python benchmarks/generate_throughput.py` ({r['device']}, {r['cpu_count']} cores):",
        "",
        "| case | transitions/s | minutes per 1M | measured on |"
        + (" baseline, same machine | ratio |" if ratio else ""),
        "|---|---:|---:|---|" + ("---|---:|" if ratio else ""),
    ]
    seen = set()
    for run in runs:
        key = (run["env"], run["case"])
        if key in seen:
            continue
        seen.add(key)
        how = f"{run['transitions']:,} transitions"
        row = (
            f"| {run['env']} {run['case']} ({run['backend']}) | {run['transitions_per_s']:,.0f} | "
            f"{run['minutes_per_1M_extrapolated']:.1f} | {how} |"
        )
        if ratio and "baseline" in run:
            b = run["baseline"]
            row += (
                f" {b['backend']}, batch {b['num_envs']}: {b['transitions_per_s']:,.0f}/s | "
                f"{run['ratio_vs_baseline']:.2f}x |"
            )
        elif ratio:
            row += " — | — |"
        out.append(row)
    if r.get("note"):
        out += ["", r["note"]]
    return out


def group_table(r) -> list[str]:
    solo, grp = r["solo"], r["grouped"]
    return [
        f"Grouped training (issue 6), `python benchmarks/grouped_training.py` ({r['agent']}, "
        f"{r['device']}, chunks of {r['chunk']} updates):",
        "",
        "| program | runs | updates/s per run | updates/s, all runs | compile s |",
        "|---|---:|---:|---:|---:|",
        f"| solo: 1 dataset | {solo['runs']} | {solo['updates_per_s_per_run']:,.1f} | "
        f"{solo['updates_per_s_total']:,.1f} | {solo['compile_s']:.1f} |",
        f"| grouped: {grp['datasets']} datasets | {grp['runs']} | "
        f"{grp['updates_per_s_per_run']:,.1f} | {grp['updates_per_s_total']:,.1f} | "
        f"{grp['compile_s']:.1f} |",
        "",
        f"Ratio grouped / solo of all runs' updates/s: **{r['ratio_total_rate']:.2f}x**.",
    ] + _two_algorithms_rows(r.get("two_algorithms"))


def _two_algorithms_rows(t) -> list[str]:
    """`--with-diffusion-bc`: EDP-TD3's and diffusion BC's cells, two programs in turn vs one."""
    if not t:
        return []

    def row(label, x):
        return (
            f"| {label} | {x['runs']} | {x['updates_per_s_per_run']:,.1f} | "
            f"{x['updates_per_s_total']:,.1f} | {x['compile_s']:.1f} |"
        )

    return [
        "",
        "Two algorithms of one shape in one program (`--with-diffusion-bc`: diffusion BC is "
        "EDP-TD3 with eta = 0, traced per run):",
        "",
        "| program | runs | updates/s per run | updates/s, all runs | compile s |",
        "|---|---:|---:|---:|---:|",
        row("EDP-TD3 cells", t["edp_td3"]),
        row("diffusion BC cells", t["diffusion_bc"]),
        row("both in one program", t["one_program"]),
        "",
        f"Ratio one program / the two in turn ({t['in_turn_updates_per_s_total']:,.1f} "
        f"updates/s): **{t['ratio_total_rate']:.2f}x**.",
    ]


def batching_table(r) -> list[str]:
    lo, hi = r["loop"], r["batched"]
    return [
        f"Checkpoint evaluation, `python benchmarks/checkpoint_batching.py` ({r['device']}; "
        f"{r['env']} physics {r['backend']}, {r['agent']}"
        + (f" {r['sampling']}" if r.get("sampling") else "")
        + f"; {r['checkpoints']} checkpoints x {r['policies_per_evaluation']} policies x "
        f"{r['episodes']} episodes x {r['horizon']} steps):",
        "",
        "| way | programs | seconds | env-steps/s | compile s |",
        "|---|---:|---:|---:|---:|",
        f"| the training loop's (one checkpoint a program) | {r['checkpoints']} | "
        f"{lo['seconds']:.2f} | {lo['env_steps_per_s']:,.0f} | {lo['compile_s']:.1f} |",
        f"| deferred (`--deferred-eval`, all in one) | 1 | {hi['seconds']:.2f} | "
        f"{hi['env_steps_per_s']:,.0f} | {hi['compile_s']:.1f} |",
        "",
        f"Ratio of run times, loop / deferred: **{r['ratio_loop_over_batched']:.2f}x**.",
    ]


def determinism_table(r) -> list[str]:
    rows = []
    for env, e in r["envs"].items():
        a, b = e["default"], e["deterministic"]
        rows.append(
            f"| {env} | {a['episodes']} x {a['horizon']} | {a['episodes_differing']} | "
            f"{a['max_return_diff']:.3g} | {b['episodes_differing']} | {a['steps_per_s']:,.0f} | "
            f"{b['steps_per_s']:,.0f} | {e['speed_ratio']:.2f}x |"
        )
    return [
        f"Bitwise reproducibility of MJX rollouts, `python benchmarks/determinism.py` "
        f"({r['device']}; two identical calls of one compiled rollout, then the same with "
        f"`{r['flag']}`):",
        "",
        "| env | episodes x steps | episodes differing | max return diff | differing, "
        "deterministic ops | steps/s | steps/s, deterministic ops | deterministic / default |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
        *rows,
    ]


def cache_table(r) -> list[str]:
    labels = {
        "no_cache": "no persistent cache",
        "cache_no_clear": "fresh cache, JAX's tracing caches kept",
        "cache": "fresh cache, `evaluate_runs` as is",
        "warm_cache": "a new process on that cache",
    }
    rows = []
    for way, label in labels.items():
        c = " / ".join(f"{p['compile_s']:.1f}" for p in r["ways"][way])
        n = r["cache_entries"].get(way)
        n = "" if n is None else str(sum(e.startswith("jit_evaluate") for e in n))
        rows.append(f"| {label} | {c} | {n} |")
    return [
        f"Persistent compilation cache, `python benchmarks/compile_cache.py --env {r['env']}"
        + (f" --algo {r['algo']}" if r["algo"] != "edp_td3" else "")
        + f"` ({r['device']}; {r['programs']} batched evaluations of one structure, "
        f"{r['policies_per_program']} policies each, physics {r['backend']}; compile = tracing, "
        "lowering and XLA, each program in turn):",
        "",
        "| way | compile s per program | evaluation programs compiled |",
        "|---|---|---:|",
        *rows,
        "",
        f"Ratio of the later programs' compile, no cache / cache: "
        f"**{r['ratio_later_compile_no_cache_over_cache']:.1f}x**.",
    ]


TABLES = (
    ("env_throughput_{}.json", env_table),
    ("env_throughput_{}_hopper.json", env_table),
    ("env_throughput_{}_antmaze.json", env_table),
    ("train_step_{}.json", train_table),
    ("train_step_{}_seeds.json", train_table),
    ("train_step_{}_cmdbuf.json", cmdbuf_table),
    ("train_step_{}_h200.json", train_table),
    ("eval_throughput_{}.json", eval_table),
    ("generate_throughput_{}.json", gen_table),
    ("grouped_training_{}.json", group_table),
    ("checkpoint_batching_{}.json", batching_table),
    ("determinism_{}.json", determinism_table),
    ("compile_cache_{}_hopper.json", cache_table),
    ("compile_cache_{}_antmaze.json", cache_table),
    ("compile_cache_{}_walker2d.json", cache_table),
)


def tables(kind: str) -> str:
    """Markdown of every table for one device class, `cpu` or `gpu` ('' when none)."""
    parts = []
    for pattern, fn in TABLES:
        r = _load(pattern.format(kind))
        if r is not None:
            parts.append("\n".join(fn(r)))
    return "\n\n".join(parts)


def update_readme(path: str) -> None:
    """Replace the text between `<!-- speed:KIND -->` and `<!-- /speed:KIND -->` markers."""
    with open(path) as f:
        text = f.read()
    for kind in ("cpu", "gpu"):
        begin, end = f"<!-- speed:{kind} -->", f"<!-- /speed:{kind} -->"
        if begin not in text or end not in text:
            raise SystemExit(f"{path}: no {begin} ... {end} markers")
        body = tables(kind)
        if not body:
            continue  # keep what is there (e.g. "not measured yet")
        head, rest = text.split(begin, 1)
        text = head + begin + "\n" + body + "\n" + end + rest.split(end, 1)[1]
    with open(path, "w") as f:
        f.write(text)


def main(argv=None) -> int:
    """Print the tables of one device class (`--gpu`, default cpu), or `--readme [PATH]`
    to rewrite both sections of the README in place."""
    argv = sys.argv[1:] if argv is None else argv
    if "--readme" in argv:
        rest = argv[argv.index("--readme") + 1 :]
        update_readme(rest[0] if rest else os.path.join(RESULTS, "..", "..", "README.md"))
        return 0
    kind = "gpu" if "--gpu" in argv else "cpu"
    body = tables(kind)
    if not body:
        print(f"(no {kind} results in {RESULTS})", file=sys.stderr)
    print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
