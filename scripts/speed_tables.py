"""Write `docs/benchmarks.md`, the speed tables, from the benchmark JSON in benchmarks/results/.

    python scripts/speed_tables.py                # -> docs/benchmarks.md
    python scripts/speed_tables.py --out -        # print instead

One table per committed result file (`TABLES`: the file name's pattern, its title, its table),
CPU tables first, then GPU ones. Each result records the date, the device and the command that
produced it (`date`, `command`: the benchmarks write them), and each table shows them. After a
benchmark run, copy its JSON into benchmarks/results/ and rerun this script.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
RESULTS = os.path.join(ROOT, "benchmarks", "results")
DOC = os.path.join(ROOT, "docs", "benchmarks.md")


def _load(name):
    path = os.path.join(RESULTS, name)
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def env_table(r) -> list[str]:
    out = [
        "Env-steps/s at the best batch size, and the ratio to native MuJoCo C on the same compiled "
        "model, measured side by side in one run (`mj_step` on one thread, `mujoco.rollout` on "
        "all cores); compile time is not part of the rates.",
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
            "Ant-maze large vs the bare ant in the same run (MJX, cost per step): "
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
        f"Gradient updates per second, batch {r['batch']}, locomotion shapes, {r['chunk']} updates "
        f"fused in one `lax.scan` per timed round (the best of {r['chunks']}; the JSON also holds "
        "the median)"
        + (
            "; every agent in one run, so their ratios are side by side"
            if len(r["agents"]) > 1
            else ""
        )
        + "; compile time apart. The matmul roofline, measured in the same run: "
        f"{r['roofline_gflops_mlp_chain']:.0f} GFLOP/s"
        + (
            f"; {r['num_seeds']} seeds vmapped in one program: it/s summed over the seeds"
            if seeds
            else ""
        )
        + ".",
        "",
        "| agent | it/s | compile s | GFLOP/update | GFLOP/s | of roofline |"
        + "".join(
            f" {s.removeprefix('it_per_s_').removesuffix('seeds')} seeds, it/s |" for s in seeds
        ),
        "|---|---:|---:|---:|---:|---:|" + "---:|" * len(seeds),
    ]
    for label, a in r["agents"].items():
        out.append(
            f"| {label} | {a['it_per_s']:.1f} | {a['compile_s']:.1f} | {a['flops_per_update'] / 1e9:.2f} | "
            f"{a['gflops']:.0f} | {100 * a['roofline_fraction']:.0f}% |"
            + "".join(f" {a[s]:.1f} |" for s in seeds)
        )
    if r["ratios"]:
        out += [
            "",
            "Ratios of it/s, same run: "
            + ", ".join(f"{k} = {v:.2f}" for k, v in r["ratios"].items())
            + " (the EDP paper, Appendix C.5, on the authors' GPU: EDP-TD3 / TD3+BC = "
            "412/689 = 0.60).",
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
        f"(`XLA_FLAGS=--xla_gpu_enable_command_buffer=...,WHILE,CONDITIONAL`): "
        f"{a['it_per_s']:,.0f} it/s (compile {a['compile_s']:.1f} s apart)"
    )
    if base and "EDP-TD3" in base["agents"] and base["device_kind"] == r["device_kind"]:
        b = base["agents"]["EDP-TD3"]["it_per_s"]
        line += (
            f" vs {b:,.0f} it/s without them (`train_step_{r['platform']}.json`): "
            f"{a['it_per_s'] / b:.2f}x. XLA reads its flags once per process, so this ratio is "
            "of two runs one after the other on one machine, not of one run"
        )
    return [line + "."]


def _termination_note(r) -> str:
    if r.get("full_length_episodes") is None:  # older files: episodes ended at a fall
        return ", episodes end when the untrained policy falls"
    return ", every episode runs the whole horizon" if r["full_length_episodes"] else ""


def eval_table(r) -> list[str]:
    seq = r["sequential"]["env_steps_per_s"]
    out = [
        f"Full policy evaluation ({r['env']}, physics backend {r['backend']}, "
        f"EAS-{r['candidates']} over DPM-Solver-{r['nfe']}, {r['horizon']}-step horizon"
        f"{_termination_note(r)}), batched in one compiled program, against the authors' way in "
        f"the same run (one Gymnasium env, a jitted per-step policy call): {seq:,.0f} env-steps/s. "
        "Compile time apart.",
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
        "Transitions/s of dataset generation (policy + physics + recording; compile and the "
        "first chunk timed apart)"
        + (", and a baseline backend timed in the same run" if ratio else "")
        + ":",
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
    return out


def group_table(r) -> list[str]:
    solo, grp = r["solo"], r["grouped"]
    return [
        f"{r['agent']}, chunks of {r['chunk']} updates: one program of several datasets' runs "
        "against one run's program, side by side in one run; compile time apart:",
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
        "EDP-TD3 with eta = 0, traced per run), in the same run:",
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
        "The same policies on the same episodes, the two ways side by side in one run, compile "
        f"time apart ({r['env']} physics {r['backend']}, {r['agent']}"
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
        "Two identical calls of one compiled MJX rollout, then the same in a second process with "
        f"`{r['flag']}` (XLA reads its flags once), one run of the benchmark; compile time apart:",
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
        f"{r['env']}, {r['algo']}: {r['programs']} batched evaluations of one structure, "
        f"{r['policies_per_program']} policies each, physics {r['backend']}; each way a fresh "
        "process, one after the other in one run of the benchmark; compile = tracing, lowering "
        "and XLA, each program in turn (run times apart, in the JSON):",
        "",
        "| way | compile s per program | evaluation programs compiled |",
        "|---|---|---:|",
        *rows,
        "",
        f"Ratio of the later programs' compile, no cache / cache: "
        f"**{r['ratio_later_compile_no_cache_over_cache']:.1f}x**.",
    ]


def compaction_table(r) -> list[str]:
    """`eval_compaction.py`: one batch vs stages of shrinking batches (synthetic lengths, or a
    training run's checkpoint with `--run`)."""
    labels = {
        "one_batch": "one batch",
        "whole_blocks": "stages of whole policy blocks",
        "compacted": "stages (compaction)",
    }
    stages = {"compacted": r.get("stages"), "whole_blocks": r.get("stages_whole_blocks")}
    if "run" in r:
        what = (
            f"`{r['run']}` at step {r['step']}: {r['seeds']} seeds x {r['episodes']} episodes in "
            "one program, as the training loop evaluates"
        )
    else:
        what = (
            f"{r['env']}, {r['episodes']} episodes of lengths drawn from Exp({r['mean_length_drawn']:.0f}) "
            f"(mean {r['lengths_mean']:.0f}, max {r['lengths_max']:.0f}) in a {r['horizon']}-step "
            f"loop, policy blocks of {r['policy_block']}"
        )
    out = [
        f"Evaluation with and without compaction, {what}; the ways side by side in one run, "
        "compile time apart; env-steps count live steps only.",
        "",
        "| way | stages | seconds | env-steps/s | compile s |",
        "|---|---|---:|---:|---:|",
    ]
    for way, w in r["ways"].items():
        st = stages.get(way)
        st = " -> ".join(str(n) for n in st) if st else "—"
        out.append(
            f"| {labels.get(way, way)} | {st} | {w['seconds']:.1f} | {w['env_steps_per_s']:,.1f} | "
            f"{w['compile_s']:.1f} |"
        )
    line = f"Ratio of run times, one batch / compaction: **{r['speedup']:.2f}x**"
    if "speedup_over_whole_blocks" in r:
        line += f" ({r['speedup_over_whole_blocks']:.2f}x over stages of whole blocks)"
    out += ["", line + f"; the same episodes: {'yes' if r['same_episodes'] else 'NO'}."]
    ps = r.get("policy_step")
    if ps:
        t = ps["seconds"]
        out[-1] += (
            f" One policy call on {r['policy_block']} episodes: {1e3 * t['one_key']:.1f} ms with "
            f"one key, {1e3 * t['per_episode']:.1f} ms with a key per episode (what compaction "
            "needs)."
        )
    return out


def scaling_table(r) -> list[str]:
    """`scaling.py`: weak scaling over the devices of one host."""
    st = r["settings"]
    out = [
        f"Weak scaling over {len(r['devices'])} {r['platform']} devices of one process: N devices "
        f"train N x {st['seeds_per_device']} {st['agent']} seeds (chunks of {st['chunk']} "
        f"updates) and evaluate N x {st['episodes_per_device']} {st['env']} episodes of "
        f"{st['horizon']} steps (physics {st['backend']}); efficiency = rate_N / (N x rate_1), "
        "every device count in the same run; compile time apart.",
        "",
        "| devices | train it/s | it/s per seed | efficiency | compile s | eval env-steps/s | "
        "efficiency | compile s |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for n in sorted(set(r.get("train", {})) | set(r.get("eval", {})), key=int):
        t, e = r.get("train", {}).get(n), r.get("eval", {}).get(n)
        cells = (
            [
                f"{t['iterations_per_s']:,.1f}",
                f"{t['iterations_per_s_per_seed']:,.1f}",
                f"{t['efficiency']:.2f}",
                f"{t['compile_s']:.1f}",
            ]
            if t
            else ["—"] * 4
        )
        cells += (
            [f"{e['env_steps_per_s']:,.0f}", f"{e['efficiency']:.2f}", f"{e['compile_s']:.1f}"]
            if e
            else ["—"] * 3
        )
        out.append(f"| {n} | " + " | ".join(cells) + " |")
    if r["platform"] == "cpu":
        out += [
            "",
            "On CPU the XLA host devices share the machine's cores, so this checks the "
            "mechanics of the split, not a speed-up.",
        ]
    return out


def fidelity_table(r) -> list[str]:
    """`sampler_fidelity.py`: each sampler at 15 network evaluations against exact samples of
    Gaussian mixtures (`benchmarks/sampler_fidelity.py` doc), one column pair per target."""
    targets = list(r["targets"])
    nfe = 15 if 15 in r["nfe"] else r["nfe"][len(r["nfe"]) // 2]
    out = [
        f"{r['samples']:,} samples per sampler and target, at {nfe} network evaluations (the JSON "
        f"holds {', '.join(str(n) for n in r['nfe'])}); each cell: the share of samples more than "
        "3 sd from every mode / the sliced Wasserstein-1 distance to exact samples; `exact`: two "
        "draws of exact samples against each other (the measurement's floor). Time per call "
        "after compiling, compile apart.",
        "",
        "| sampler | spacing | " + " | ".join(targets) + " | ms per call (first target) |",
        "|---|---|" + "---:|" * len(targets) + "---:|",
    ]
    rows: dict[tuple[str, str], dict[str, dict]] = {}
    for t in targets:
        for row in r["targets"][t]["rows"]:
            if row["nfe"] == nfe or (row["sampler"] == "ddpm" and row["nfe"] == 1000):
                rows.setdefault((row["sampler"], row["spacing"], row["nfe"]), {})[t] = row

    def cell(x):
        return f"{100 * x['outlier']:.2f}% / {x['sw1']:.4f}" if x else "—"

    for (sampler, spacing, n), by_t in sorted(
        rows.items(), key=lambda kv: kv[1][targets[0]]["sw1"]
    ):
        name = sampler if n == nfe else f"{sampler}, {n} steps"
        first = by_t.get(targets[0])
        ms = f"{first['ms']:.1f}" if first else "—"
        cells = " | ".join(cell(by_t.get(t)) for t in targets)
        out.append(f"| {name} | {spacing} | {cells} | {ms} |")
    out.append(
        "| exact | — | " + " | ".join(cell(r["targets"][t]["exact"]) for t in targets) + " | — |"
    )
    return out


def overlap_table(r) -> list[str]:
    # results from before --agent trained EDP-TD3 and compiled its EAS-50 evaluation
    label = r.get("agent_label", "EDP-TD3")
    program = r.get("evaluation_program", "EAS-50 evaluation")
    how = "through the training loop, " if r.get("through_training_loop") else ""
    return [
        f"{label} training, {r['seeds']} runs in one program, "
        f"{r['chunk']} updates per chunk, {how}timed chunk by chunk: alone (before and after), "
        f"and while a thread compiles hopper's {program} of {r['episodes']} episodes (what "
        "`--compile-ahead` does beside a training); medians over chunks:",
        "",
        "| training | steps/s | chunks |",
        "|---|---:|---:|",
        f"| alone | {r['steps_per_s_alone']:,.1f} | "
        f"{len(r['chunks']['before']) + len(r['chunks']['after'])} |",
        f"| beside the evaluation's compile ({r['eval_compile_s']:.0f} s) | "
        f"{r['steps_per_s_beside_compile']:,.1f} | {len(r['chunks']['during'])} |",
        "",
        f"Ratio beside / alone: **{r['ratio_beside_over_alone']:.2f}x**; the training's compile "
        f"{r['train_compile_s']:.1f} s.",
    ]


def checkpoint_overlap_table(r) -> list[str]:
    return [
        f"EDP-TD3 training, {r['seeds']} runs in one program, {r['chunk']} updates per chunk, "
        f"through the training loop, saving a checkpoint ({r['checkpoint_mb']:.1f} MB) after "
        "every chunk and saving none; the loop copies the state to the host and dispatches "
        "the next chunk before it saves; "
        f"medians over chunks ({r['repeats']} trainings of each, alternated):",
        "",
        "| per chunk | seconds |",
        "|---|---:|",
        f"| a chunk, no save | {r['chunk_s_without_save']:.3f} |",
        f"| a chunk and a save (measured) | {r['chunk_s_with_save']:.3f} |",
        f"| a chunk, then a save alone ({r['save_s_alone']:.3f} s): a loop that saves before "
        f"dispatching | {r['chunk_s_serial_equivalent']:.3f} |",
        f"| a save beside the training (in the loop) | {r['save_s_beside_training']:.3f} |",
        "",
        f"Ratio measured / save-then-dispatch: **{r['ratio_measured_over_serial']:.2f}x** "
        f"({100 * r['share_of_save_hidden']:.0f}% of a save's time hidden); the training's "
        f"compile {r['train_compile_s']:.1f} s.",
    ]


# (file name pattern, title, table); `{}` is the device class, cpu or gpu.
TABLES = (
    ("env_throughput_{}.json", "Env throughput", env_table),
    ("env_throughput_{}_hopper.json", "Env throughput, hopper", env_table),
    ("env_throughput_{}_hopper_h100.json", "Env throughput, hopper, on an H100", env_table),
    ("env_throughput_{}_antmaze.json", "Env throughput, ant-maze large", env_table),
    ("train_step_{}.json", "Training update", train_table),
    ("train_step_{}_slower_host.json", "Training update, a slower machine", train_table),
    ("train_step_{}_seeds.json", "Training update, seeds vmapped", train_table),
    ("train_step_{}_cmdbuf.json", "Training update, XLA command buffers", cmdbuf_table),
    ("train_step_{}_h200.json", "Training update, on an H200", train_table),
    ("eval_throughput_{}.json", "Evaluation", eval_table),
    ("eval_compaction_{}.json", "Evaluation compaction", compaction_table),
    (
        "eval_compaction_{}_substages.json",
        "Evaluation compaction, sub-block stages",
        compaction_table,
    ),
    ("eval_compaction_{}_run.json", "Evaluation compaction, a training run", compaction_table),
    ("generate_throughput_{}.json", "Dataset generation", gen_table),
    ("grouped_training_{}.json", "Grouped training", group_table),
    ("checkpoint_batching_{}.json", "Checkpoint evaluation", batching_table),
    ("determinism_{}.json", "Bitwise reproducibility of MJX rollouts", determinism_table),
    ("compile_cache_{}_hopper.json", "Persistent compilation cache, hopper", cache_table),
    ("compile_cache_{}_antmaze.json", "Persistent compilation cache, ant-maze", cache_table),
    ("compile_cache_{}_walker2d.json", "Persistent compilation cache, walker2d", cache_table),
    ("scaling_{}.json", "Scaling over devices", scaling_table),
    ("sampler_fidelity_{}.json", "Diffusion samplers against exact scores", fidelity_table),
    ("compile_overlap_{}.json", "Training beside a compile", overlap_table),
    ("compile_overlap_loop_{}.json", "The training loop beside a compile", overlap_table),
    (
        "checkpoint_overlap_{}.json",
        "Training beside its checkpoint saves",
        checkpoint_overlap_table,
    ),
)

KINDS = (("cpu", "CPU"), ("gpu", "One GPU"))

INTRO = """# Benchmarks

Generated by `python scripts/speed_tables.py` from the JSON results in `benchmarks/results/`
(edit the script, not this page). Every table names its result file, the date it was measured,
the device and the command that reproduces it.

What each benchmark measures (a script in `benchmarks/`, `--help` for its options):
- `env_throughput.py`: env-steps/s of our MJX envs at several batch sizes, against native MuJoCo
  C on the same compiled model (one thread of `mj_step`, and `mujoco.rollout` on all cores).
- `train_step.py`: gradient updates per second of EDP (TD3 / CRR / IQL), TD3+BC and Diffusion-QL
  at the paper's sizes (batch 256, 3 x 256 networks), updates fused in `lax.scan`; FLOPs per
  update, against a matmul roofline measured in the same run.
- `eval_throughput.py`: env-steps/s of full policy evaluation (EAS over 50 candidates, each
  drawn with the 15-step DPM-Solver of Lu et al. 2022, plus the physics) batched in one compiled
  program, against the authors' way: one Gymnasium env and one jitted policy call per step.
- `eval_compaction.py`: evaluation in one batch, which steps until its longest episode ends,
  against stages of shrinking batches that set ended episodes aside.
- `generate_throughput.py`: transitions/s of D4RL-style dataset generation (policy, physics and
  recording), and the minutes for 1M transitions.
- `grouped_training.py`: several datasets' runs in one compiled program, against one run's
  program.
- `checkpoint_batching.py`: a run's checkpoints evaluated one program each, as the training loop
  does, against all in one program (`--deferred-eval`).
- `determinism.py`: whether two identical calls of one compiled MJX rollout agree to the bit,
  with and without XLA's deterministic GPU ops.
- `compile_cache.py`: what XLA's persistent compilation cache saves on batched evaluations of one
  structure.
- `scaling.py`: training iterations/s and evaluation env-steps/s on 1, 2, 4, ... devices of one
  host.
- `sampler_fidelity.py`: how far each diffusion sampler (DDPM, DPM-Solver orders 1-3 under each
  step spacing, DPM-Solver++ 2M and 3S) is from exact samples of Gaussian mixtures whose score
  is known in closed form, at 5 to 50 network evaluations.
- `compile_overlap.py`: a training's pace while the evaluation's program compiles beside it, as
  `--compile-ahead` does, against its pace alone; `--loop` times it through the training loop,
  with the host's turn between chunks.
- `checkpoint_overlap.py`: the training loop's time per chunk with a checkpoint saved after every
  chunk and with none, against a loop that saved before dispatching the next chunk (a chunk's
  time plus a save's alone, both measured in the same run).

How to read the tables: each ratio compares two ways measured side by side in one run of one
benchmark on one machine (in one process, or in processes the benchmark starts one after the
other where a way needs its own XLA flags or a fresh process), except the command-buffer line,
which compares two runs on one machine. Compile time is timed apart from run time and is not part
of any rate; the compile-cache benchmark is about compile time itself. A figure from another
machine or card is in a table of its own, never in a ratio.
"""

CPU_NOTE = """On CPU the MJX (JAX) physics pays XLA's per-operation overhead on the 16 forward passes of
an RK4 env step and reaches a fraction of one native MuJoCo thread; `backend="c"` runs MuJoCo C
inside the same program, and is what evaluation and generation use on CPU. The EDP update and
the EAS-50 x DPM-Solver-15 policy are compute-bound there (near the matmul roofline), so batching
the evaluation gains about 2x over the sequential loop, not more."""


def _device(r) -> str:
    d = r.get("device") or f"{r['device_kind']} ({r['platform']})"
    cores = r.get("cpu_cores") or r.get("cpu_count")
    if cores and "cores" not in d:
        d += f", {cores} cores"
    return d


def provenance(name: str, r) -> list[str]:
    """The lines under a table's title: result file, date, device, command (and the file's
    note). A result without `date` or `command` is refused: every table says how it was made."""
    missing = [k for k in ("date", "command") if not r.get(k)]
    if missing:
        raise SystemExit(f"{name}: no {' or '.join(missing)} (the benchmarks write both)")
    cmds = r["command"] if isinstance(r["command"], list) else [r["command"]]
    run = "; ".join(f"`{c}`" for c in cmds)
    lines = [
        f"[`{name}`](../benchmarks/results/{name}), measured {r['date']} on {_device(r)}; "
        + ("reproduce: " if len(cmds) == 1 else "reproduce (its runs, merged): ")
        + run
        + "."
    ]
    if r.get("note"):
        lines[0] += " " + r["note"]
    return lines


def tables(kind: str) -> str:
    """Markdown of every table for one device class, `cpu` or `gpu` ('' when none)."""
    parts = []
    for pattern, title, fn in TABLES:
        name = pattern.format(kind)
        r = _load(name)
        if r is not None:
            parts.append("\n".join([f"### {title}", "", *provenance(name, r), "", *fn(r)]))
    return "\n\n".join(parts)


def render() -> str:
    """The whole page: the introduction, then the CPU tables and the GPU tables."""
    parts = [INTRO]
    for kind, heading in KINDS:
        body = tables(kind)
        parts.append(f"## {heading}\n\n" + (body or "Not measured yet."))
        if kind == "cpu" and body:
            parts.append(CPU_NOTE)
    return "\n\n".join(p.strip("\n") for p in parts) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=DOC, help="'-' for stdout (default: docs/benchmarks.md)")
    args = p.parse_args(argv)
    text = render()
    if args.out == "-":
        sys.stdout.write(text)
    else:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            f.write(text)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
