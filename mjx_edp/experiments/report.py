"""`docs/RESULTS.md` from the committed summaries only (`results/metrics/<table>/*.json`).

Every table cell without a summary shows "—" (not run), and the header says how many cells are
measured. The output depends on the summaries alone (no clock, no run directories), so it is
reproducible: regenerate it after committing new summaries. The behaviour data's score comes
from the summaries (measured when the cell ran), else from the committed `docs/datasets.md`.
"""

from __future__ import annotations

import dataclasses
import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mjx_edp.diffusion.samplers import SamplingConfig
from mjx_edp.experiments import paper
from mjx_edp.experiments.figures import RECORD_EPISODES, TRAJECTORY_ALGOS
from mjx_edp.experiments.tables import (
    ALGO_LABELS,
    ANTMAZE_ALGOS,
    ANTMAZE_DATASETS,
    EAS_ALGO,
    INIT_NOISE_SCALES,
    LOCOMOTION_ALGOS,
    LOCOMOTION_DATASETS,
    POLICY_SAMPLERS,
    POLICY_SCALES,
    SAMPLER_CANDIDATES,
    SAMPLER_DATASETS,
    SAMPLER_LABELS,
    SAMPLER_NFE,
    TABLES,
    cells_of,
    noise_name,
    sampler_name,
    tau_name,
)

# Summaries written before a sampler field existed hold its default.
_DEFAULT_SAMPLING = dataclasses.asdict(SamplingConfig())

DASH = "—"
OTHER_SAMPLE = "†"  # marks a cell trained on another sample of its dataset
Summaries = dict[str, dict[str, dict]]  # table -> cell key -> summary


def load_summaries(metrics_root: str | Path) -> Summaries:
    out: Summaries = {}
    root = Path(metrics_root)
    for table in TABLES:
        d = root / table
        files = sorted(d.glob("*.json")) if d.is_dir() else []
        out[table] = {f.stem: json.loads(f.read_text()) for f in files}
    return out


def _get(sums: Summaries, table: str, dataset: str, algo: str) -> dict | None:
    return sums.get(table, {}).get(f"{dataset}__{algo}")


def ms(stat: dict | None) -> str:
    """'mean ± std' over seeds of a summary statistic, or — when not run."""
    if stat is None:
        return DASH
    return f"{stat['mean']:.1f} ± {stat['std']:.1f}"


def _num(x: float | None) -> str:
    return DASH if x is None else f"{x:.1f}"


def documented_datasets(datasets_md: str | Path | None) -> dict[str, dict]:
    """The committed dataset table's rows: name -> transitions, episodes, normalized score."""
    out: dict[str, dict] = {}
    if datasets_md is None or not Path(datasets_md).is_file():
        return out
    for line in Path(datasets_md).read_text().splitlines():
        cols = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cols) >= 5 and cols[1].isdigit() and re.fullmatch(r"-?\d+(\.\d+)?", cols[4]):
            out[cols[0]] = {
                "transitions": int(cols[1]),
                "episodes": int(cols[2]) if cols[2].isdigit() else None,
                "normalized": float(cols[4]),
            }
    return out


def behaviour_scores(sums: Summaries, datasets_md: str | Path | None) -> dict[str, float]:
    """Normalized score of each dataset's own episodes: the committed dataset table's
    `normalized` column, else (a dataset it lacks) the summaries'. The table's sample is the one
    the cells use but for those `dataset_deviations` lists, which give their own sample's score."""
    out: dict[str, float] = {}
    for table in sums.values():
        for s in table.values():
            info = s.get("dataset_info") or {}
            if info.get("normalized_score") is not None:
                out[s["dataset"]] = float(info["normalized_score"])
    out.update({k: v["normalized"] for k, v in documented_datasets(datasets_md).items()})
    return out


def sample_id(info: dict[str, Any]) -> tuple:
    """What tells two samples of one dataset recipe apart, from a summary's `dataset_info` or a
    docs/datasets.md row: size, episode count and the behaviour score at the docs' precision.
    Ant-maze episodes all end at their 1000-step timeout, so only the score separates them
    (antmaze-umaze: 58.9 in docs/datasets.md, 61.7 generated on an AVX2 CPU)."""
    score = info.get("normalized_score", info.get("normalized"))
    return (
        info.get("transitions"),
        info.get("episodes"),
        None if score is None else round(float(score), 1),
    )


def _other_sample(s: dict, documented: dict[str, dict]) -> bool:
    """Whether a training cell used another sample of its dataset than docs/datasets.md's."""
    info, doc = s.get("dataset_info") or {}, documented.get(s["dataset"])
    if doc is None or not info:
        return False
    return sample_id(info) != sample_id(doc)


def other_sample_cells(sums: Summaries, documented: dict[str, dict]) -> set[tuple[str, str]]:
    """(dataset, training algo) of the training cells on another sample: the tables mark them,
    and the evaluation cells of their checkpoints (Table 6's EAS, the ablations)."""
    return {
        (s["dataset"], s["algo"])
        for table in ("locomotion", "antmaze")
        for s in _own(sums, table)
        if _other_sample(s, documented)
    }


def dataset_deviations(sums: Summaries, documented: dict[str, dict]) -> list[str]:
    """One line per dataset sample, other than the documented one, that training cells used.
    Generation is deterministic per recipe, seed and floating point: a sample made where the
    behaviour policy's arithmetic differs (another device) is another draw of the same recipe,
    and its episode count or behaviour score tells it apart (`sample_id`)."""
    samples: dict[tuple, list[str]] = {}
    for table in ("locomotion", "antmaze"):
        for s in _own(sums, table):
            if not _other_sample(s, documented):
                continue
            info = s["dataset_info"]
            key = (s["dataset"], info.get("transitions"), info.get("episodes"))
            key += (info.get("normalized_score"), (s.get("cost") or {}).get("device_kind"))
            samples.setdefault(key, []).append(ALGO_LABELS.get(s["algo"], s["algo"]))
    out = []
    for (name, n, episodes, score, device), algos in sorted(samples.items()):
        doc = documented[name]
        out.append(
            f"- {name}: {n} transitions, {episodes} episodes, behaviour {_num(score)} "
            f"(docs/datasets.md: {doc['transitions']}, {doc['episodes']}, "
            f"{_num(doc['normalized'])}); cells {', '.join(sorted(set(algos)))}, run on {device}"
        )
    return out


# --------------------------------------------------------------------------- sections


def _own(sums: Summaries, table: str) -> list[dict]:
    """The summaries of a table's own cells (files of cells not in the plan are ignored)."""
    keys = [c.key for c in TABLES[table] if c.table == table]
    return [sums[table][k] for k in keys if k in sums.get(table, {})]


def _count(sums: Summaries, table: str) -> tuple[int, int]:
    return len(_own(sums, table)), sum(c.table == table for c in TABLES[table])


def _values(sums: Summaries, table: str, field: str) -> str:
    return _distinct(s.get(field) for s in _own(sums, table))


def _distinct(values) -> str:
    """The values once each ("mixed" in bold where they differ; a dash where there are none)."""
    vals = sorted({json.dumps(v, sort_keys=True) for v in values})
    if not vals:
        return DASH
    shown = ", ".join(f"{json.loads(v):,}" if v.isdigit() else v for v in vals)
    return shown if len(vals) == 1 else f"**mixed: {shown}**"


def protocol_section(sums: Summaries, documented: dict[str, dict] | None = None) -> list[str]:
    lines = [
        "| table | cells measured | steps per run | seeds | episodes per evaluation | "
        "evaluated every (steps) |",
        "|---|---:|---|---|---|---|",
    ]
    for table in TABLES:
        n, total = _count(sums, table)
        lines.append(
            f"| {table} | {n} / {total} | {_values(sums, table, 'steps')} | "
            f"{_values(sums, table, 'seeds')} | {_values(sums, table, 'episodes')} | "
            f"{_values(sums, table, 'eval_every')} |"
        )
    samplers = sorted(
        {
            json.dumps(_DEFAULT_SAMPLING | s["sampling"], sort_keys=True)
            for t in ("locomotion", "antmaze")
            for s in _own(sums, t)
            if s.get("sampling")
        }
    )
    lines += ["", "Evaluation samplers of the diffusion policies (training cells):"]
    lines += [f"- `{v}`" for v in samplers] or [f"- {DASH} (nothing measured yet)"]
    deviations = dataset_deviations(sums, documented or {})
    if deviations:
        lines += [
            "",
            "Datasets: these training cells used another sample of the dataset's recipe than the "
            "one `docs/datasets.md` measures (same recipe, policy and seed; generated where the "
            "behaviour policy's floating point differed - another device or CPU instruction set, "
            "docs/datasets.md's *Samples and CPUs* - so the chaotic episodes diverge); the "
            f"tables mark them and the evaluations of their checkpoints with {OTHER_SAMPLE}, and "
            "the *behaviour data* column is docs/datasets.md's sample:",
            *deviations,
        ]
    return lines


def _table5_rows(table: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(datasets, algorithms) of a Table 5 family: "locomotion" or "antmaze"."""
    if table == "locomotion":
        return LOCOMOTION_DATASETS, LOCOMOTION_ALGOS
    return ANTMAZE_DATASETS, ANTMAZE_ALGOS


def _mark(value: str, other: bool) -> str:
    return f"{value} {OTHER_SAMPLE}" if other and value != DASH else value


def table5_section(
    sums: Summaries,
    table: str,
    behaviour: dict[str, float],
    other: set[tuple[str, str]] = frozenset(),
) -> list[str]:
    datasets, algos = _table5_rows(table)
    lines = [
        f"| dataset | behaviour data | algorithm | RAT (ours) | OMS (ours) | "
        f"RAT ({paper.D4RL_LABEL}) | OMS ({paper.D4RL_LABEL}) |",
        "|---|---:|---|---:|---:|---:|---:|",
    ]
    for d in datasets:
        for a in algos:
            s = _get(sums, table, d, a)
            ref = paper.table5(d, a) or (None, None)
            rat, oms = (_mark(ms(s and s[k]), (d, a) in other) for k in ("rat", "oms"))
            lines.append(
                f"| {d} | {_num(behaviour.get(d))} | {ALGO_LABELS[a]} | "
                f"{rat} | {oms} | {_num(ref[0])} | {_num(ref[1])} |"
            )
    lines += [
        "",
        "Averages over the datasets (means of the per-dataset means; ours only once every "
        "dataset of the row is measured):",
        "",
        f"| algorithm | RAT (ours) | OMS (ours) | measured | RAT ({paper.D4RL_LABEL}) | "
        f"OMS ({paper.D4RL_LABEL}) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for a in algos:
        found = [_get(sums, table, d, a) for d in datasets]
        got = [s for s in found if s is not None]
        full = len(got) == len(datasets)
        rat = _num(np.mean([s["rat"]["mean"] for s in got])) if full else DASH
        oms = _num(np.mean([s["oms"]["mean"] for s in got])) if full else DASH
        refs = [paper.table5(d, a) for d in datasets]
        p_rat = _num(np.mean([r[0] for r in refs])) if all(refs) else DASH
        p_oms = (
            _num(np.mean([r[1] for r in refs]))
            if all(r and r[1] is not None for r in refs)
            else DASH
        )
        lines.append(
            f"| {ALGO_LABELS[a]} | {rat} | {oms} | {len(got)}/{len(datasets)} | {p_rat} | {p_oms} |"
        )
    return lines


def trend_section(sums: Summaries, table: str, window: int = 3) -> list[str]:
    """Is each row still rising when the runs stop? Per algorithm, the seeds' mean score over the
    last `window` evaluations against the `window` before them, per dataset. Why: our runs are a
    fraction of the paper's length (2M steps locomotion, 1M ant-maze), and RAT averages the last
    10 evaluations, i.e. here the whole curve; rows still rising at the end say the gap to the
    paper is partly length."""
    datasets, algos = _table5_rows(table)
    rows, runs = [], []
    for a in algos:
        late, early, last = [], [], []
        for d in datasets:
            s = _get(sums, table, d, a)
            curve = s and [float(np.mean(v)) for v in s.get("eval_per_seed") or []]
            if not curve or len(curve) < 2 * window:
                continue
            runs.append(s)
            late.append(np.mean(curve[-window:]))
            early.append(np.mean(curve[-2 * window : -window]))
            last.append(curve[-1])
        if not late:
            continue
        gains = np.subtract(late, early)
        rising = int((gains > 0).sum())
        rows.append(
            f"| {ALGO_LABELS[a]} | {len(late)} | {_num(np.mean(early))} | {_num(np.mean(late))} | "
            f"{np.mean(gains):+.1f} | {gains.min():+.1f} .. {gains.max():+.1f} | "
            f"{rising} of {len(late)} | {_num(np.mean(last))} |"
        )
    if not rows:
        return []
    length, every = (_distinct(r.get(k) for r in runs) for k in ("steps", "eval_every"))
    label = "Locomotion" if table == "locomotion" else "Ant-maze"
    return [
        f"### {label}: still improving when the runs stop?",
        "",
        f"Are the runs still improving when they stop ({length} steps, evaluated every "
        f"{every})? Per algorithm, the mean over the measured datasets of the seeds' mean score "
        f"over the last {window} evaluations and over the {window} before them; a dataset is "
        "rising when the later mean is higher.",
        "",
        f"| algorithm | datasets | previous {window} | last {window} | "
        "gain | gain per dataset | rising | last evaluation |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
        *rows,
        "",
    ]


def antmaze_failure_section(sums: Summaries) -> list[str]:
    """The measured ant-maze cells' last evaluation: success and the share of episodes in which
    the ant ever lay upside down (it cannot right itself; the evaluator's `flipped`)."""
    lines = [
        "The last evaluation of each measured cell (all seeds' episodes): how often the ant "
        "reached its goal, and how often it flipped onto its back, from which it cannot recover "
        "(docs/findings.md found this the commonest failure).",
        "",
        "| dataset | algorithm | step | success % | flipped % |",
        "|---|---|---:|---:|---:|",
    ]
    for d in ANTMAZE_DATASETS:
        for a in ANTMAZE_ALGOS:
            s = _get(sums, "antmaze", d, a)
            if s is None or not s.get("eval_steps"):
                continue
            step = s["eval_steps"][-1]
            success = float(np.mean(s["eval_per_seed"][-1]))
            f = s.get("eval_flipped") or {"steps": [], "per_seed": []}
            last = dict(zip(f["steps"], f["per_seed"], strict=True)).get(step)
            flipped = _num(None if last is None else 100 * float(np.mean(last)))
            lines.append(f"| {d} | {ALGO_LABELS[a]} | {step:,} | {success:.1f} | {flipped} |")
    if len(lines) == 4:
        lines.append(f"| {DASH} | | | | |")
    lines += [
        "",
        f"A {DASH} in *flipped*: a summary written before the evaluator counted flips "
        "(`scripts/antmaze_failures.py RUN` measures it from the run's checkpoints).",
    ]
    return lines


def table6_section(sums: Summaries, other: set[tuple[str, str]] = frozenset()) -> list[str]:
    # (table, algo, the training cell whose checkpoints it evaluates)
    cols = (
        ("locomotion", "td3bc", "td3bc"),
        ("table6", EAS_ALGO, "td3bc"),
        ("locomotion", "edp_td3", "edp_td3"),
    )
    head = " | ".join(f"{ALGO_LABELS[a]} (ours)" for _, a, _ in cols)
    ref_head = " | ".join(f"{ALGO_LABELS[a]} ({paper.D4RL_LABEL})" for _, a, _ in cols)
    lines = [f"| dataset | {head} | {ref_head} |", "|---|" + "---:|" * 6]
    ours: dict[str, list[float]] = {a: [] for _, a, _ in cols}
    for d in LOCOMOTION_DATASETS:
        cells = []
        for t, a, source in cols:
            s = _get(sums, t, d, a)
            cells.append(_mark(ms(s and s["rat"]), (d, source) in other))
            if s is not None:
                ours[a].append(s["rat"]["mean"])
        refs = [_num(paper.TABLE6[d][a]) for _, a, _ in cols]
        lines.append(f"| {d} | {' | '.join(cells)} | {' | '.join(refs)} |")
    n = len(LOCOMOTION_DATASETS)
    avg = [_num(np.mean(ours[a])) if len(ours[a]) == n else DASH for _, a, _ in cols]
    ref_avg = [_num(np.mean([paper.TABLE6[d][a] for d in LOCOMOTION_DATASETS])) for _, a, _ in cols]
    lines.append(f"| **average** | {' | '.join(avg)} | {' | '.join(ref_avg)} |")
    return lines


def ablation_section(sums: Summaries, other: set[tuple[str, str]] = frozenset()) -> list[str]:
    lines: list[str] = []
    for title, values, name in (
        ("Policy scaling tau (C.4, Fig. 6)", POLICY_SCALES, tau_name),
        ("Initial-noise scale (C.4, Fig. 7)", INIT_NOISE_SCALES, noise_name),
    ):
        lines += [
            f"### {title}",
            "",
            "| dataset | " + " | ".join(f"{v:g}" for v in values) + " |",
            "|---|" + "---:|" * len(values),
        ]
        for d in LOCOMOTION_DATASETS:
            marked = (d, "edp_td3") in other  # the checkpoints these cells evaluate
            row = [
                _mark(ms((_get(sums, "ablations", d, name(v)) or {}).get("rat")), marked)
                for v in values
            ]
            lines.append(f"| {d} | " + " | ".join(row) + " |")
        lines.append("")
    return lines + same_sampler_check(sums)


def same_sampler_check(sums: Summaries) -> list[str]:
    """tau = 1 and noise 1 are one sampler, evaluated twice with the same keys in one program:
    where their scores differ, the evaluation itself is not reproducible on that device."""
    same, differ = [], []
    for d in LOCOMOTION_DATASETS:
        a, b = (_get(sums, "ablations", d, n) for n in (tau_name(1.0), noise_name(1.0)))
        if a is None or b is None:
            continue
        if a.get("scores_per_seed") == b.get("scores_per_seed"):
            same.append(d)
        else:
            x, y = (np.asarray(s["scores_per_seed"], float) for s in (a, b))
            differ.append(
                f"{d} ({a['cost'].get('device_kind')}: RAT {_num(a['rat']['mean'])} vs "
                f"{_num(b['rat']['mean'])}, per checkpoint and seed up to "
                f"{_num(np.abs(x - y).max())} apart)"
            )
    if not same and not differ:
        return []
    if not differ:
        n = len(same)
        return [
            f"tau = 1 and noise 1 (one sampler, the same keys) agree to the bit on {n} datasets.",
            "",
        ]
    return [
        "tau = 1 and noise 1 are one sampler evaluated twice with the same keys in one program: "
        f"equal to the bit on {', '.join(same) or 'no dataset'}; different on "
        f"{'; '.join(differ)}. There the evaluation is not bitwise reproducible: MJX physics on "
        "the GPU (suspected: its scatter-adds of contact forces), measured by "
        "`benchmarks/determinism.py`; a chaotic env turns the last bit into another episode.",
        "",
    ]


def _candidates_label(n: int) -> str:
    return f"EAS-{n}" if n > 1 else "1 sample"


def samplers_section(sums: Summaries, other: set[tuple[str, str]] = frozenset()) -> list[str]:
    """RAT of EDP-TD3's last checkpoints under each of `POLICY_SAMPLERS`, with and without EAS,
    then what each sampler's evaluation cost (its own compiled program's run time)."""
    cols = [(name, n) for name in POLICY_SAMPLERS for n in SAMPLER_CANDIDATES]
    head = " | ".join(f"{SAMPLER_LABELS[name]}: {_candidates_label(n)}" for name, n in cols)
    lines = [f"| dataset | {head} |", "|---|" + "---:|" * len(cols)]
    means: dict[tuple[str, int], list[float]] = {c: [] for c in cols}
    for d in SAMPLER_DATASETS:
        row = []
        for name, n in cols:
            s = _get(sums, "samplers", d, sampler_name(name, n))
            row.append(_mark(ms(s and s["rat"]), (d, "edp_td3") in other))
            if s is not None:
                means[name, n].append(s["rat"]["mean"])
        lines.append(f"| {d} | " + " | ".join(row) + " |")
    full = len(SAMPLER_DATASETS)
    avg = [_num(np.mean(means[c])) if len(means[c]) == full else DASH for c in cols]
    lines.append("| **average** | " + " | ".join(avg) + " |")
    cost = ["", "| sampler | NFE | candidates | cells | evaluation run time per cell (median) | "
            "device(s) |", "|---|---:|---:|---:|---:|---|"]  # fmt: skip
    for name, n in cols:
        got = [
            s for d in SAMPLER_DATASETS if (s := _get(sums, "samplers", d, sampler_name(name, n)))
        ]
        runs = [s["cost"]["program"]["run_s"] for s in got if "program" in s["cost"]]
        kinds = sorted({f"{s['cost'].get('device_kind')} x{s['cost'].get('device_count')}"
                        for s in got})  # fmt: skip
        cost.append(
            f"| {SAMPLER_LABELS[name]} | {SAMPLER_NFE} | {n} | {len(got)} | "
            f"{f'{np.median(runs):.1f} s' if runs else DASH} | {', '.join(kinds) or DASH} |"
        )
    return lines + cost


def _by_step(steps, scores_per_seed) -> dict[int, float]:
    """Checkpoint step -> score averaged over seeds."""
    return {int(k): float(np.mean(v)) for k, v in zip(steps, scores_per_seed, strict=True)}


def eas_stage_section(sums: Summaries) -> list[str]:
    """EAS (the EDP-TD3 run's own evaluation) beside one sample (tau = 1) and zero initial
    noise, at the run's first and last checkpoints. Why: with 100k steps and an evaluation every
    10k, RAT averages the whole learning curve, so a selection that hurts while the critic is
    young and helps once it has learned shows only as a lower RAT."""
    rows, best_last, best_rat, runs = [], [], [], []
    for d in LOCOMOTION_DATASETS:
        run = _get(sums, "locomotion", d, "edp_td3")
        one, zero = (_get(sums, "ablations", d, n) for n in (tau_name(1.0), noise_name(0.0)))
        if run is None or one is None or zero is None:
            continue
        eas = _by_step(run["eval_steps"], run["eval_per_seed"])
        one_s, zero_s = (_by_step(c["checkpoint_steps"], c["scores_per_seed"]) for c in (one, zero))
        steps = sorted(set(eas) & set(one_s) & set(zero_s))
        if not steps:
            continue
        runs.append(run)
        first, last = steps[0], steps[-1]
        cells = [_num(x[k]) for k in (first, last) for x in (eas, one_s, zero_s)]
        rats = [c["rat"]["mean"] for c in (run, one, zero)]
        if eas[last] >= max(one_s[last], zero_s[last]):
            best_last.append(d)
        if rats[0] >= max(rats[1:]):
            best_rat.append(d)
        rows.append(
            f"| {d} | {first // 1000}k / {last // 1000}k | "
            + " | ".join(cells + [_num(r) for r in rats])
            + " |"
        )
    if not rows:
        return []
    n = len(rows)
    candidates = _distinct((r.get("sampling") or {}).get("num_candidates") for r in runs)
    length, every = (_distinct(r.get(k) for r in runs) for k in ("steps", "eval_every"))
    return [
        "### EAS by training stage",
        "",
        "Mean over seeds of one EDP-TD3 run's checkpoints: EAS (its own evaluation, "
        f"`num_candidates` {candidates}), one sample (tau = 1) and zero initial noise (both EAS "
        "off), at the first and the last checkpoint, and RAT over all of them. With "
        f"{length}-step runs evaluated every {every} steps, RAT is the mean of the whole learning "
        "curve, so a selection by a critic that is still wrong early lowers RAT even where it is "
        "best by the end.",
        "",
        "| dataset | first / last | EAS | one sample | noise 0 | EAS | one sample | noise 0 | "
        "RAT EAS | RAT one sample | RAT noise 0 |",
        "|---|---|" + "---:|" * 9,
        *rows,
        "",
        f"EAS is the best of the three at the last checkpoint on {len(best_last)} of {n} "
        f"datasets ({', '.join(best_last) or 'none'}), by RAT on {len(best_rat)} "
        f"({', '.join(best_rat) or 'none'}).",
        "",
    ]


def cost_section(sums: Summaries) -> list[str]:
    lines = [
        "| table | cells measured | device(s) | device-hours | wall (h) | compile (h) | "
        "median train it/s per algorithm and device |",
        "|---|---:|---|---:|---:|---:|---|",
    ]
    for table in TABLES:
        got = _own(sums, table)
        if not got:
            lines.append(f"| {table} | 0 | {DASH} | {DASH} | {DASH} | {DASH} | {DASH} |")
            continue
        costs = [s["cost"] for s in got]
        kinds = sorted({f"{c.get('device_kind')} x{c.get('device_count')}" for c in costs})
        # Per algorithm and per kind of device: a median over GPU and CPU cells together says
        # nothing about either.
        its: dict[str, dict[str, list[float]]] = {}
        for s in got:
            if s["cost"].get("train_iterations_per_s"):
                on = "CPU" if s["cost"].get("device_kind") == "cpu" else "GPU"
                by_device = its.setdefault(s["algo"], {})
                by_device.setdefault(on, []).append(s["cost"]["train_iterations_per_s"])
        rates = ", ".join(
            f"{ALGO_LABELS.get(a, a)} "
            + " / ".join(f"{np.median(v[on]):.0f} {on}" for on in ("GPU", "CPU") if on in v)
            for a, v in its.items()
        )
        lines.append(
            f"| {table} | {len(got)} | {', '.join(kinds)} | "
            f"{sum(c['device_hours'] for c in costs):.2f} | "
            f"{sum(c.get('wall_share_s', c['wall_s']) for c in costs) / 3600:.2f} | "
            f"{sum(c.get('compile_share_s', c['compile_s']) for c in costs) / 3600:.2f} | "
            f"{rates or DASH} |"
        )
    lines += ["", *cell_cost_rows(sums)]
    lines += [
        "",
        "Device-hours: (wall + compile time) x devices of each run, summed; on CPU the same "
        "product counts CPU-device time, not GPU-hours. Wall time of a training run includes "
        "its evaluations. Evaluation cells (Table 6's EAS, ablations) only evaluate. Cells trained "
        "in one program (several datasets of one env, `--group-datasets`) share its time: a "
        "cell's row shows the program's wall and compile time, the table sums and device-hours "
        "count it once (so do the ablation cells of one run, evaluated in one call); "
        "'runs in program' is how many runs (cells x seeds) shared the device. A session "
        "killed before it recorded its time (only before 2026-12-15) counts the chunks and "
        "evaluations of its metrics up to where the next session resumed.",
        "",
        "Paper (C.5, walker2d-medium-expert, the authors' GPU): TD3+BC 689 it/s, EDP 412 it/s.",
    ]
    return lines


# Training algorithms whose cells train in one program (`run.setup.agent_identity`: diffusion BC
# is EDP-TD3 with eta = 0), so "Still to run" gives them one selection.
SHARED_PROGRAM = {"diffusion_bc": "edp_td3"}


def pending_section(sums: Summaries) -> list[str]:
    """The cells without a summary, as the `scripts/gpu/run_cells.sh` selections that would run
    them: one per env and training program (on a GPU the datasets of one env, ant-maze's of one
    maze, train in one program with one algorithm, or EDP-TD3 with diffusion BC; the evaluation
    cells of their checkpoints follow in the same command)."""
    groups: dict[tuple[str, str], dict] = {}
    for cell in cells_of("all"):  # plan order
        if _get(sums, cell.table, cell.dataset, cell.algo) is not None:
            continue
        train = cell.source or cell
        g = groups.setdefault(
            (train.env, SHARED_PROGRAM.get(train.algo, train.algo)),
            {"datasets": {}, "algos": {}, "train": 0, "evaluate": 0, "retrain": {}},
        )
        g["datasets"][train.dataset] = None
        g["algos"][train.algo] = None
        g[cell.kind] += 1
        if cell.kind == "evaluate" and _get(sums, train.table, train.dataset, train.algo):
            # measured, but its checkpoints died with the machine that trained it
            g["retrain"][f"results/metrics/{train.table}/{train.key}.json"] = None
    if not groups:
        return ["Nothing: every cell has a summary."]
    lengths = sorted({s["steps"] for t in TABLES for s in _own(sums, t)})
    steps = str(lengths[0]) if len(lengths) == 1 else "STEPS"
    pending = sum(g["train"] + g["evaluate"] for g in groups.values())
    lines = [
        f"{pending} cells without a summary, by the command that would run them on one GPU, "
        f"`OUT=DIR bash scripts/gpu/run_cells.sh all SECONDS {steps} SELECTION` (size SECONDS "
        "from the measured walls under Cost; `+` runs two selections side by side):",
        "",
        "| env | algorithm | training cells | evaluation cells | selection |",
        "|---|---|---:|---:|---|",
    ]
    notes = []
    for (env, main), g in groups.items():
        g["algos"] = sorted(g["algos"], key=lambda a: a != main)  # the program's own first
        label = " + ".join(ALGO_LABELS.get(a, a) for a in g["algos"])
        lines.append(
            f"| {env} | {label} | {g['train']} | {g['evaluate']} | "
            f"`{' '.join([*g['datasets'], *g['algos']])}` |"
        )
        if g["retrain"]:
            notes.append(
                f"- {env} {label}: evaluation cells of runs that are "
                "measured but whose checkpoints were not kept; move "
                + ", ".join(f"`{p}`" for p in g["retrain"])
                + " away so that the command trains them again"
            )
    return lines + ([""] + notes if notes else [])


def cell_cost_rows(sums: Summaries) -> list[str]:
    """One row per measured cell, in plan order."""
    rows = []
    for table in TABLES:
        for s in _own(sums, table):
            c = s["cost"]
            its = c.get("train_iterations_per_s")
            rows.append(
                f"| {table} | {s['dataset']} | {ALGO_LABELS.get(s['algo'], s['algo'])} | "
                f"{DASH if its is None else f'{its:.0f}'} | {c['wall_s'] / 60:.1f} | "
                f"{c['compile_s'] / 60:.1f} | {c['device_hours']:.3f} | "
                f"{c.get('runs_in_program') or s['seeds']} | "
                f"{c.get('device_kind')} x{c.get('device_count')} |"
            )
    if not rows:
        return []
    head = [
        "| table | dataset | algorithm | train it/s | wall (min) | compile (min) | "
        "device-hours | runs in program | device |",
        "|---|---|---|---:|---:|---:|---:|---:|---|",
    ]
    return head + rows


def _family_average(sums: Summaries, table: str, algo: str, metric: str) -> float | None:
    datasets, _ = _table5_rows(table)
    got = [_get(sums, table, d, algo) for d in datasets]
    if any(s is None for s in got):
        return None
    return float(np.mean([s[metric]["mean"] for s in got]))


def paired_so_far(sums: Summaries, table: str, a: str, b: str) -> str:
    """While a row is incomplete: `a` against `b` in RAT on the datasets both have, so a reader
    sees the trend before the averages exist ("" when none, or both rows are complete)."""
    datasets, _ = _table5_rows(table)
    pairs = [(_get(sums, table, d, a), _get(sums, table, d, b)) for d in datasets]
    pairs = [(x, y) for x, y in pairs if x and y]
    both = [(x["rat"]["mean"], y["rat"]["mean"]) for x, y in pairs]
    if not both or len(both) == len(datasets):
        return ""
    ra, rb = np.mean(both, axis=0)
    ahead = sum(x > y for x, y in both)
    # Two cells of a dataset may have trained on different samples of its recipe (the tables'
    # daggers): still one recipe, so they are compared, and the reader is told how many.
    infos = [(x.get("dataset_info"), y.get("dataset_info")) for x, y in pairs]
    apart = sum(bool(i and j) and sample_id(i) != sample_id(j) for i, j in infos)
    where = f" ({apart} of them on two samples of the recipe)" if apart else ""
    return (
        f" So far, on the {len(both)} datasets with both{where}: {ALGO_LABELS[a]} {ra:.1f} vs "
        f"{ALGO_LABELS[b]} {rb:.1f}, {ALGO_LABELS[a]} ahead on {ahead} of {len(both)}."
    )


def headline_section(sums: Summaries) -> list[str]:
    """The issue's two expectations, ours beside the paper's (— until a row is complete)."""
    td3 = _family_average(sums, "locomotion", "edp_td3", "rat")
    bc = _family_average(sums, "locomotion", "td3bc", "rat")
    lines = [
        f"- Gym locomotion, RAT averaged over the 9 datasets: EDP-TD3 {_num(td3)} vs TD3+BC "
        f"{_num(bc)} (paper: 85.5 vs 69.7)."
        + paired_so_far(sums, "locomotion", "edp_td3", "td3bc"),
        # Not one of the expectations: what the policy-improvement term adds at this
        # length, the other terms alike (diffusion BC is EDP-TD3 with eta = 0, same critics, EAS).
        "- Policy improvement, RAT averaged over the 9 datasets: EDP-TD3 "
        f"{_num(td3)} vs diffusion BC {_num(_family_average(sums, 'locomotion', 'diffusion_bc', 'rat'))}"
        " (diffusion BC is EDP-TD3 with eta = 0: the same critics and EAS, a policy that only "
        "imitates; no paper row)." + paired_so_far(sums, "locomotion", "edp_td3", "diffusion_bc"),
        "- Ant-maze, RAT (OMS) averaged over the 6 datasets, the paper's most stable being "
        "EDP-IQL at 73.4 (89.2 as printed): "
        + ", ".join(
            f"{ALGO_LABELS[a]} {_num(_family_average(sums, 'antmaze', a, 'rat'))} "
            f"({_num(_family_average(sums, 'antmaze', a, 'oms'))})"
            for a in ANTMAZE_ALGOS
        )
        + ".",
    ]
    return lines


def table4_section() -> list[str]:
    labels = paper.TABLE4_LABELS
    lines = [
        "| dataset | " + " | ".join(labels.values()) + " |",
        "|---|" + "---:|" * len(labels),
    ]
    for d, row in paper.TABLE4.items():
        lines.append(f"| {d} | " + " | ".join(_num(row[k]) for k in labels) + " |")
    return lines


# The long runs' summaries (the table of runs at the paper's length, or the longest that was
# run): the same layout as results/metrics, `--long-metrics`.
LONG_METRICS = "results/metrics_long"
# The long tables' cells: the paper's first claim needs EDP-TD3 and TD3+BC on every locomotion
# dataset, diffusion BC (EDP-TD3 without its Q term) on one medium dataset per env and on
# halfcheetah-medium-expert, where every diffusion row is furthest behind at 100k; its second
# EDP-IQL on every maze, with EDP-CRR and EDP-TD3 beside it on antmaze-umaze.
LONG_CELLS = {
    "locomotion": {
        "edp_td3": LOCOMOTION_DATASETS,
        "td3bc": LOCOMOTION_DATASETS,
        "diffusion_bc": (
            "hopper-medium",
            "walker2d-medium",
            "halfcheetah-medium",
            "halfcheetah-medium-expert",
        ),
    },
    "antmaze": {
        "edp_iql": ANTMAZE_DATASETS,
        "edp_crr": ("antmaze-umaze",),
        "edp_td3": ("antmaze-umaze",),
    },
}
LONG_ALGOS = {table: tuple(cells) for table, cells in LONG_CELLS.items()}
LONG_STEPS = 1_000_000  # the length run so far when a table has no long summary yet


def _one(s: dict | None, key: str) -> str:
    one = (s or {}).get("one_sample")
    return ms(one[key]) if one else DASH


def _minutes(s: dict) -> str:
    c = s["cost"]
    return f"{(c.get('wall_s', 0) + c.get('compile_s', 0)) / 60:.0f} min"


def _length_note(loco: list[dict]) -> str:
    """Why the locomotion rows stop short of the paper's 2M steps: what 2M would cost at the
    training speed the EDP-TD3 rows measured (where one has)."""
    steps = max((s["steps"] for s in loco), default=2_000_000)
    if steps >= 2_000_000:
        return ""
    note = f" Locomotion rows stop at {steps:,} steps, not the paper's 2,000,000"
    rates = [
        (s["cost"]["train_iterations_per_s"], s["cost"].get("device_kind"))
        for s in loco
        if s["algo"] == "edp_td3" and s["cost"].get("train_iterations_per_s")
    ]
    if rates:
        rate, device = rates[0]
        note += (
            f": EDP-TD3 trained {rate:,.0f} steps/s ({device}), so 2M steps take "
            f"{2_000_000 / rate / 60:.0f} min per cell before its evaluation"
        )
    return note + "; every row of a table has the same length."


def _long_cells(long: Summaries):
    """(dataset, algorithm, summary) of each measured long cell, in the tables' row order."""
    for table, datasets in (("locomotion", LOCOMOTION_DATASETS), ("antmaze", ANTMAZE_DATASETS)):
        for d in datasets:
            for a in LONG_ALGOS[table]:
                if (s := _get(long, table, d, a)) is not None:
                    yield d, a, s


# EDP-TD3 cells trained with another sampler for the critic's target action a' (`algo.sampling.*`),
# at the long runs' length and protocol: `--critic-sampler-metrics`.
CRITIC_SAMPLER_METRICS = "results/metrics_long_critic_sampler"


def sampler_label(sampling: dict) -> str:
    """The label of the `POLICY_SAMPLERS` entry these sampler settings are, else method, spacing."""
    for name, settings in POLICY_SAMPLERS.items():
        if all(sampling.get(k) == v for k, v in settings):
            return SAMPLER_LABELS[name]
    return f"{sampling.get('method')}, {sampling.get('spacing')}"


def critic_sampler_section(long: Summaries, critic: Summaries) -> list[str]:
    """EDP-TD3 trained with another sampler for the critic's a', against the long run trained
    with the paper's: the long table's columns, then, where both runs' last checkpoints were
    re-evaluated with every sampler of *Samplers on the policies*, those RATs side by side."""
    cells = {s["dataset"]: s for s in _own(critic, "locomotion") if s["algo"] == "edp_td3"}
    if not cells:
        return []
    first = next(iter(cells.values()))
    sets = " ".join(
        f"--set algo.sampling.{k}={v}"
        for k, v in first["config"]["algo"].get("sampling", {}).items()
    )
    nfe = sorted({s["agent"]["sampling"].get("nfe") for s in cells.values()})
    lines = [
        "EDP-TD3 trained with another sampler for the critic's target action a' (drawn from "
        "the target policy at s' for y = r + gamma min(Q1', Q2')(s', a')), at "
        f"{' or '.join(map(str, nfe))} network evaluations (the paper's: {SAMPLER_NFE}), with "
        "the long table's length and protocol, beside the long "
        "run that trained with the paper's sampler: `python -m mjx_edp.experiments run "
        f"locomotion --only {', '.join(f'{d}__edp_td3' for d in cells)} "
        f"--steps {first['steps']} --episodes {first['episodes']} --final-episodes "
        f"{first.get('final_episodes', first['episodes'])} --one-sample --deferred-eval "
        f"--root runs/long_critic --metrics {CRITIC_SAMPLER_METRICS} {sets}`.",
        "",
        "| dataset | critic's a' sampler | evaluation sampler | steps | RAT (EAS-50) | "
        "OMS (EAS-50) | RAT (1 sample) | OMS (1 sample) | device | wall | train it/s | "
        "runs in its program |",
        "|---|---|---|---:|---:|---:|---:|---:|---|---:|---:|---:|",
    ]
    for d in LOCOMOTION_DATASETS:
        if d not in cells:
            continue
        for s in (_get(long, "locomotion", d, "edp_td3"), cells[d]):
            if s is None:
                continue
            rate = s["cost"].get("train_iterations_per_s")
            lines.append(
                f"| {d} | {sampler_label(s['agent']['sampling'])} | "
                f"{sampler_label(s['sampling'])} | {s['steps']:,} | {ms(s['rat'])} | "
                f"{ms(s['oms'])} | {_one(s, 'rat')} | {_one(s, 'oms')} | "
                f"{s['cost'].get('device_kind')} | {_minutes(s)} | "
                f"{_num(rate) if rate else DASH} | {s['cost'].get('runs_in_program', DASH)} |"
            )
    cols = [(name, n) for name in POLICY_SAMPLERS for n in SAMPLER_CANDIDATES]
    for d, cell in cells.items():
        if not any(_get(critic, "samplers", d, sampler_name(*c)) for c in cols):
            continue
        base = _get(long, "locomotion", d, "edp_td3")
        trained = [
            (sampler_label(s["agent"]["sampling"]), sums)
            for s, sums in ((base, long), (cell, critic))
            if s is not None
        ]
        episodes = sorted(
            {x["episodes"] for _, sums in trained for c in cols
             if (x := _get(sums, "samplers", d, sampler_name(*c)))}
        )  # fmt: skip
        head = " | ".join(
            f"trained with {label}: {_candidates_label(n)}"
            for label, _ in trained
            for n in SAMPLER_CANDIDATES
        )
        lines += [
            "",
            f"{d}: RAT over each run's last 10 checkpoints re-evaluated with each sampler "
            f"({' or '.join(map(str, episodes))} episodes per seed at each, as in *Samplers on "
            "the long runs' policies*):",
            "",
            f"| evaluation sampler | {head} |",
            "|---|" + "---:|" * (len(trained) * len(SAMPLER_CANDIDATES)),
        ]
        for name in POLICY_SAMPLERS:
            row = [
                ms((x := _get(sums, "samplers", d, sampler_name(name, n))) and x["rat"])
                for _, sums in trained
                for n in SAMPLER_CANDIDATES
            ]
            lines.append(f"| {SAMPLER_LABELS[name]} | " + " | ".join(row) + " |")
    return lines


def long_section(
    long: Summaries,
    behaviour: dict[str, float],
    figures: dict[str, str],
    trajectories: Sequence[str] = (),
    critic: Summaries | None = None,
) -> list[str]:
    """The long runs' table: per dataset the behaviour data's score, then RAT and OMS with EAS-50
    and with one sample (mean ± std over seeds), the paper's D4RL numbers, and each cell's cost;
    the per-algorithm averages over the measured datasets, the learning curves and the ant-maze
    cells' trajectories."""
    got = [s for t in ("locomotion", "antmaze") for s in _own(long, t)]
    if not got:
        return [f"{DASH} (no long run yet: `{LONG_METRICS}/` is empty)"]
    steps = sorted({s["steps"] for s in got})
    episodes = sorted({(s["episodes"], s.get("final_episodes", s["episodes"])) for s in got})
    lines = [
        f"Length: {', '.join(f'{x:,}' for x in steps)} steps; every {got[0]['eval_every']:,} "
        "steps an evaluation of "
        + "; ".join(f"{a} episodes per seed ({b} for each of the last 10)" for a, b in episodes)
        + f", {got[0]['seeds']} seeds. *1 sample*: the same checkpoints evaluated again with "
        "num_candidates=1 (no EAS), which separates the policy from the action selection. "
        f"Summaries in `{LONG_METRICS}/`."
        + (
            " TD3+BC's EAS-50 columns hold its deterministic actor's scores (it has no sampler)."
            if any(s["algo"] == "td3bc" for s in got)
            else ""
        )
        + _length_note(_own(long, "locomotion")),
        "",
        f"| dataset | behaviour data | algorithm | steps | RAT (EAS-50) | OMS (EAS-50) | "
        f"RAT (1 sample) | OMS (1 sample) | RAT ({paper.D4RL_LABEL}) | OMS ({paper.D4RL_LABEL}) "
        "| device | wall | train it/s |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|",
    ]
    for d, a, s in _long_cells(long):
        ref = paper.table5(d, a) or (None, None)
        c = s["cost"]
        rate = c.get("train_iterations_per_s")
        lines.append(
            f"| {d} | {_num(behaviour.get(d))} | {ALGO_LABELS[a]} | {s['steps']:,} | "
            f"{ms(s['rat'])} | {ms(s['oms'])} | {_one(s, 'rat')} | {_one(s, 'oms')} | "
            f"{_num(ref[0])} | {_num(ref[1])} | {c.get('device_kind')} | {_minutes(s)} | "
            f"{_num(rate) if rate else DASH} |"
        )
    lines += [
        "",
        "Averages over the datasets measured so far (means of per-dataset means; the paper's over "
        "the same datasets):",
        "",
        f"| table | algorithm | datasets | RAT (EAS-50) | RAT (1 sample) | RAT ({paper.D4RL_LABEL}) |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for table in ("locomotion", "antmaze"):
        for a in LONG_ALGOS[table]:
            rows = [s for s in _own(long, table) if s["algo"] == a]
            if not rows:
                continue
            one = [s["one_sample"]["rat"]["mean"] for s in rows if s.get("one_sample")]
            refs = [paper.table5(s["dataset"], a) for s in rows]
            lines.append(
                f"| {table} | {ALGO_LABELS[a]} | {len(rows)} | "
                f"{_num(np.mean([s['rat']['mean'] for s in rows]))} | "
                f"{_num(np.mean(one)) if len(one) == len(rows) else DASH} | "
                f"{_num(np.mean([r[0] for r in refs])) if all(refs) else DASH} |"
            )
    if paired := long_paired_averages(long):
        lines += ["", *paired]
    if trend := long_trend_section(long):
        lines += ["", *trend]
    for family in ("locomotion", "antmaze"):
        if family in figures:
            lines += ["", f"![learning curves, {family}, long runs]({figures[family]})"]
    if trajectories:
        lines += [
            "",
            "Ant-maze trajectories of the long runs: the last checkpoint of seed 0, its first "
            f"{RECORD_EPISODES} evaluation episodes (as under *Ant-maze trajectories*).",
            "",
            *(f"![{Path(p).stem}]({p})" for p in trajectories),
        ]
    if samplers := _own(long, "samplers"):
        counts = sorted({s["episodes"] for s in samplers})
        each = " or ".join(str(n) for n in counts)
        lines += [
            "",
            "### Samplers on the long runs' policies",
            "",
            "The protocol of *Samplers on the policies* below, on the long EDP-TD3 runs' last "
            f"10 checkpoints, {each} episodes per seed at each:",
            "",
            *samplers_section(long),
        ]
    if section := critic_sampler_section(long, critic or {}):
        lines += ["", "### Training with another sampler for the critic's a'", "", *section]
    return lines + ["", *long_todo(long)]


def _second_half_slopes(s: dict | None) -> list[float] | None:
    """Each seed's least-squares slope of its scores against steps over the second half of
    training, in points per 100,000 steps; None without a curve."""
    curve = np.asarray((s or {}).get("eval_per_seed") or [], float)  # (evaluations, seeds)
    steps = np.asarray((s or {}).get("eval_steps") or [], float)
    if curve.ndim != 2 or len(curve) < 2 or len(steps) != len(curve):
        return None
    half = steps >= steps[-1] / 2
    return [float(np.polyfit(steps[half] / 1e5, c, 1)[0]) for c in curve[half].T]


README_BEGIN = "<!-- long-runs table: written by `python -m mjx_edp.experiments report` -->"
README_END = "<!-- end of the long-runs table -->"


def readme_long_table(long: Summaries, behaviour: dict[str, float]) -> list[str]:
    """The README's table of the long runs: per dataset with a long cell, each algorithm's RAT
    (mean ± std over seeds; EAS-50 for the diffusion policies), the first one (EDP) also with one
    sample, and the paper's RAT on D4RL's files beside."""
    lines = []
    for table, datasets in (("locomotion", LOCOMOTION_DATASETS), ("antmaze", ANTMAZE_DATASETS)):
        first, *others = LONG_ALGOS[table]
        rows = [d for d in datasets if any(_get(long, table, d, a) for a in LONG_ALGOS[table])]
        if not rows:
            continue
        cited = [a for a in LONG_ALGOS[table] if paper.table5(datasets[0], a)]
        steps = max(s["steps"] for s in _own(long, table))
        lines += [
            *([""] if lines else []),
            f"| {table}, RAT at {steps:,} steps | behaviour data | {ALGO_LABELS[first]} | "
            f"{ALGO_LABELS[first]}, 1 sample | "
            + " | ".join(ALGO_LABELS[a] for a in others)
            + f" | {paper.D4RL_LABEL}: "
            + " / ".join(ALGO_LABELS[a] for a in cited)
            + " |",
            "|---|" + "---:|" * (len(others) + 4),
        ]
        for d in rows:
            cells = {a: _get(long, table, d, a) for a in LONG_ALGOS[table]}
            lines.append(
                f"| {d} | {_num(behaviour.get(d))} | {ms((cells[first] or {}).get('rat'))} | "
                f"{_one(cells[first], 'rat')} | "
                + " | ".join(ms((cells[a] or {}).get("rat")) for a in others)
                + " | "
                + " / ".join(_num((paper.table5(d, a) or (None,))[0]) for a in cited)
                + " |"
            )
    planned = [(t, d, a) for t, cells in LONG_CELLS.items() for a, ds in cells.items() for d in ds]
    measured = sum(_get(long, t, d, a) is not None for t, d, a in planned)
    lines += [
        "",
        f"{measured} of the {len(planned)} planned cells measured so far; "
        "[docs/RESULTS.md](docs/RESULTS.md) lists the others with the command that runs them.",
    ]
    pairs = long_pairs(long)
    if pairs:
        lines.append("")
    for p in pairs:
        lines.append(
            f"- {p.table}, on the {len(p.datasets)} datasets with both: {ALGO_LABELS[p.first]} "
            f"against {ALGO_LABELS[p.other]}, mean RAT {_against(p.ours)}"
            + ("" if p.paper is None else f" (the paper: {_against(p.paper)})")
        )
    return lines


def with_readme_table(readme: str, table: list[str]) -> str | None:
    """`readme` with the text between its long-runs markers replaced by `table`; None where it
    has no such markers."""
    start, end = readme.find(README_BEGIN), readme.find(README_END)
    if start < 0 or end < start:
        return None
    return readme[: start + len(README_BEGIN)] + "\n" + "\n".join(table) + "\n" + readme[end:]


@dataclasses.dataclass(frozen=True)
class Paired:
    """Two algorithms' mean RAT over only the datasets both have long cells on."""

    table: str
    first: str
    other: str
    datasets: tuple[str, ...]
    ours: tuple[float, float]
    paper: tuple[float, float] | None  # where the paper reports both on every one


def long_pairs(long: Summaries) -> list[Paired]:
    """Each table's first algorithm against each other one: the per-algorithm averages are over
    different datasets per row, so they do not compare rows; these do."""
    out = []
    for table, datasets in (("locomotion", LOCOMOTION_DATASETS), ("antmaze", ANTMAZE_DATASETS)):
        first, *others = LONG_ALGOS[table]
        for other in others:
            both = [
                (d, a, b)
                for d in datasets
                if (a := _get(long, table, d, first)) and (b := _get(long, table, d, other))
            ]
            if not both:
                continue
            refs = [(paper.table5(d, first), paper.table5(d, other)) for d, _, _ in both]
            ours = (_mean(a["rat"]["mean"] for _, a, _ in both),
                    _mean(b["rat"]["mean"] for _, _, b in both))  # fmt: skip
            cited = None
            if all(r[0] and r[1] for r in refs):
                cited = (_mean(r[0][0] for r in refs), _mean(r[1][0] for r in refs))
            out.append(Paired(table, first, other, tuple(d for d, _, _ in both), ours, cited))
    return out


def _mean(xs) -> float:
    return float(np.mean(list(xs)))


def _against(pair: tuple[float, float] | None) -> str:
    return DASH if pair is None else f"{_num(pair[0])} against {_num(pair[1])}"


def long_paired_averages(long: Summaries) -> list[str]:
    """`long_pairs` as a table under the per-algorithm averages."""
    pairs = long_pairs(long)
    if not pairs:
        return []
    return [
        "The same averages on only the datasets both algorithms have (RAT, EAS-50):",
        "",
        f"| table | algorithms | datasets | which | RAT | RAT ({paper.D4RL_LABEL}) |",
        "|---|---|---:|---|---:|---:|",
        *(
            f"| {p.table} | {ALGO_LABELS[p.first]} against {ALGO_LABELS[p.other]} | "
            f"{len(p.datasets)} | {', '.join(p.datasets)} | {_against(p.ours)} | "
            f"{_against(p.paper)} |"
            for p in pairs
        ),
    ]


def long_trend_section(long: Summaries, window: int = 10) -> list[str]:
    """Are the long runs still improving when they stop? Per cell, the seeds' mean score over
    the last `window` evaluations (RAT's) against the `window` before them, and the seeds'
    slopes over the second half of training, with EAS and with one sample. Why: the locomotion
    rows stop short of the paper's 2M steps, and a row still rising at the end says part of its
    gap (to the paper, or to another row) is length; a flat one says more steps will not close
    it; the one-sample slope tells the policy's progress from the critic's, which EAS adds."""

    def slope(s):
        v = _second_half_slopes(s)
        return DASH if v is None else f"{np.mean(v):+.2f} ± {np.std(v):.2f}"

    rows = []
    for d, a, s in _long_cells(long):
        curve = np.asarray(s.get("eval_per_seed") or [], float)  # (evaluations, seeds)
        if curve.ndim != 2 or len(curve) < 2 * window:
            continue
        prev, last = curve[-2 * window : -window].mean(0), curve[-window:].mean(0)
        rows.append(
            f"| {d} | {ALGO_LABELS[a]} | {_num(prev.mean())} | {_num(last.mean())} | "
            f"{np.mean(last - prev):+.1f} | {int((last > prev).sum())} of {len(last)} | "
            f"{slope(s)} | {slope(s.get('one_sample'))} |"
        )
    if not rows:
        return []
    return [
        "### Long runs: still improving when they stop?",
        "",
        f"Per cell, the seeds' mean score over the {window} evaluations before RAT's window and "
        f"over RAT's last {window} (each evaluation with its episodes as above), and the "
        "least-squares slope of each seed's scores against steps over the second half of "
        "training, in points per 100,000 steps (mean ± std over seeds), with EAS-50 and with one "
        "sample (the policy alone).",
        "",
        f"| dataset | algorithm | previous {window} | last {window} (RAT) | gain | seeds rising "
        "| slope per 100k, second half | slope, 1 sample |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
        *rows,
    ]


def long_todo(long: Summaries) -> list[str]:
    """The cells of `LONG_CELLS` without a long summary, by algorithm, with the command that runs
    them at the protocol of the summaries there."""
    got = [s for t in ("locomotion", "antmaze") for s in _own(long, t)]
    todo = [
        (table, a, [d for d in datasets if _get(long, table, d, a) is None])
        for table, cells in LONG_CELLS.items()
        for a, datasets in cells.items()
    ]
    todo = [t for t in todo if t[2]]
    if not todo:
        return ["Every cell of the long tables is measured."]
    steps = max((s["steps"] for s in got), default=LONG_STEPS)
    episodes = got[0]["episodes"] if got else 10
    final = got[0].get("final_episodes", episodes) if got else 100
    return [
        f"Still to run at this length ({sum(len(d) for *_, d in todo)} cells), each selection by "
        f"`python -m mjx_edp.experiments run TABLE --steps {steps} --episodes {episodes} "
        f"--final-episodes {final} --one-sample --deferred-eval --metrics {LONG_METRICS} --only "
        "SELECTION` on a GPU (`--detach`, then `collect`, where the shell does not outlive the "
        "run):",
        "",
        "| table | algorithm | cells | selection |",
        "|---|---|---:|---|",
        *(f"| {t} | {ALGO_LABELS[a]} | {len(d)} | `{' '.join(d)} {a}` |" for t, a, d in todo),
    ]


def render(
    sums: Summaries,
    behaviour: dict[str, float],
    figures: dict[str, str] | None = None,
    trajectories: list[str] | None = None,
    documented: dict[str, dict] | None = None,
    long: Summaries | None = None,
    long_figures: dict[str, str] | None = None,
    long_trajectories: list[str] | None = None,
    critic: Summaries | None = None,
) -> str:
    figures = figures or {}
    other = other_sample_cells(sums, documented or {})
    measured = sum(_count(sums, t)[0] for t in TABLES)
    total = sum(_count(sums, t)[1] for t in TABLES)
    written = sorted(s.get("written", "") for t in TABLES for s in _own(sums, t))
    out = [
        "# Results: the paper's tables on our regenerated datasets",
        "",
        "Made by `python -m mjx_edp.experiments report` from the committed summaries in "
        f"`results/metrics/` ({measured} of {total} cells measured"
        + (f", latest summary {written[-1]}" if written else "")
        + "); run the tables with `python -m mjx_edp.experiments run TABLE`. "
        f"A {DASH} is a cell not run yet.",
        "",
        "**Ours and the paper's are different datasets.** Our numbers are on the MJX datasets "
        "this repository regenerates (`docs/datasets.md`, column *behaviour data*: the D4RL "
        "normalized score of the dataset's own episodes); the paper's are on D4RL's "
        "(gym `-v2`, ant-maze `-v0`, 10 evaluation episodes), transcribed from its appendix "
        "(`mjx_edp/experiments/paper.py`) for orientation only.",
        "",
        "Scores are D4RL normalized (x100; ant-maze: 100 x success rate). Per seed, RAT is the "
        "mean of the last 10 evaluations and OMS the best evaluation (the paper's Appendix C.2, "
        "Table 5); shown as mean ± std over seeds.",
        "",
        "## What the paper leads us to expect",
        "",
        *headline_section(sums),
        "",
        "## Long runs",
        "",
        *long_section(
            long or {}, behaviour, long_figures or {}, long_trajectories or [], critic or {}
        ),
        "",
        "## Protocol",
        "",
        *protocol_section(sums, documented),
        "",
        "## Table 5: gym locomotion",
        "",
        *table5_section(sums, "locomotion", behaviour, other),
        "",
        "The paper gives no OMS for TD3+BC (its RAT is Table 6's) and no diffusion-BC row.",
        "",
        *trend_section(sums, "locomotion"),
        "## Table 5: ant-maze",
        "",
        *table5_section(sums, "antmaze", behaviour, other),
        "",
        *trend_section(sums, "antmaze"),
        "### Ant-maze: how the episodes end",
        "",
        *antmaze_failure_section(sums),
        "",
        "## Table 6 analogue: TD3+BC, TD3+BC with EAS at evaluation, EDP-TD3 (RAT)",
        "",
        *table6_section(sums, other),
        "",
        "TD3+BC + EAS: the TD3+BC runs' last 10 checkpoints evaluated with EAS over "
        "`sampling.num_candidates` candidates (50 unless the summaries say otherwise): pi(s) "
        "and Gaussian perturbations of it with TD3's smoothing noise (`mjx_edp.agents.td3bc."
        "act`; the paper does not say how it drew them). RAT is their mean.",
        "",
        "## C.4 ablations (EDP-TD3 checkpoints re-evaluated, no EAS)",
        "",
        "RAT over the last 10 checkpoints of each EDP-TD3 run, evaluated with the batched "
        "checkpoint evaluator with one sampler setting changed and EAS off (C.4 compares these "
        "methods with EAS); tau = 1 and noise 1 are both the unchanged sampler without EAS. "
        "The paper shows these only as figures (best at tau = 1; zero initial noise best in "
        "most cases).",
        "",
        *ablation_section(sums, other),
        *eas_stage_section(sums),
        f"## Samplers on the policies (EDP-TD3 checkpoints re-evaluated, {SAMPLER_NFE} network "
        "evaluations)",
        "",
        "RAT over the last 10 checkpoints of each EDP-TD3 run, evaluated with the batched "
        "checkpoint evaluator with the sampler replaced, with EAS over 50 candidates and with one "
        "sample (EAS off). The runs themselves trained with the paper's sampler (the critic's "
        "target action a' is its sample). Why these samplers: on Gaussian mixtures with exact "
        "scores (`python benchmarks/sampler_fidelity.py`), the paper's time-uniform steps put "
        "16.1% of the samples between two narrow modes at 15 evaluations, the other three "
        "0.6-1.3% (`benchmarks/results/sampler_fidelity_cpu.json`).",
        "",
        *(
            samplers_section(sums, other)
            if _own(sums, "samplers") or not (long and _own(long, "samplers"))
            else [
                "Measured on the long runs' checkpoints, not on these: *Samplers on the long "
                "runs' policies*, above."
            ]
        ),
        "",
        "## Learning curves",
        "",
    ]
    if figures:
        out += [f"![{family}]({path})" for family, path in sorted(figures.items())] + [""]
    else:
        out += [f"{DASH} (no training cell measured yet)", ""]
    out += ["## Ant-maze trajectories", ""]
    if trajectories:
        out += [
            "One checkpoint per maze dataset: the last one of seed 0, its first "
            f"{RECORD_EPISODES} evaluation episodes (the first of "
            f"{', '.join(ALGO_LABELS[a] for a in TRAJECTORY_ALGOS)} measured); the "
            "title names the run. Paths end where an episode did (goal reached or time out).",
            "",
        ]
        out += [f"![{Path(p).stem}]({p})" for p in trajectories] + [""]
    else:
        out += [
            f"{DASH} (none yet: the runner keeps an ant-maze cell's last checkpoint's first "
            f"{RECORD_EPISODES} episodes of seed 0 beside its summary "
            "(`<cell>.trajectory.npz`), and `python -m mjx_edp.experiments report --trajectories "
            "RUN_DIR ...` evaluates a run directory)",
            "",
        ]
    out += [
        "## Still to run",
        "",
        *pending_section(sums),
        "",
        "## Cost",
        "",
        *cost_section(sums),
        "",
        f"## Reference: the paper's Table 4 (OMS, {paper.D4RL_LABEL})",
        "",
        *table4_section(),
        "",
    ]
    return "\n".join(out)
