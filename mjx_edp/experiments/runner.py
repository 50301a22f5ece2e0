"""Running a table: its cells one after another, each resumable, each leaving a summary.

    report = run(select("locomotion"), Settings(steps=200_000))

A training cell is one `mjx_edp.train.loop.train` run (all seeds under `vmap`) in
`<root>/<dataset>__<algo>`; re-running resumes it from its latest checkpoint (the train API's
run-directory rule). When it has finished, its summary is written to
`<metrics>/<table>/<dataset>__<algo>.json`; a cell whose summary is there, for the same
configuration and length, is skipped. An evaluation cell (`tables` module doc) runs after its
training cell, from that run's checkpoints.

Several datasets of one env in one program (`Settings.group_datasets`, on by default where JAX
runs on an accelerator): the training cells that will train now and can share a compiled program
(one env and maze, update and configuration: `group.program_identity`) and resume from the same
checkpoint step train together (`mjx_edp.experiments.group.train_group`), each in its own run
directory as a solo run writes it; finished cells are not in any group. A cell whose
last checkpoint differs from the others' (a solo run's, or a kill between the group's saves)
trains in a group of its own step. A group whose run diverges drops the diverged cells (reported)
and goes on with the rest from their last checkpoint.

Evaluation cells run right after the group that trains their source (`run_order`), and the
sampler-override cells of one source (the C.4 ablations of one dataset) are one batched
evaluation (`evaluation_groups`, on every backend: one compiled program instead of eight).

Deferred evaluation (`Settings.deferred_eval`, `--deferred-eval`): the training loop only saves
the checkpoints of the evaluation steps, and the runner then evaluates all of them, of every
cell of the program, in one batched program (`eval.batch`) with the loop's own evaluation keys,
so the summaries hold the same numbers. On a GPU the loop's evaluations (a few hundred episodes
each) are latency-bound; one program over every checkpoint replaces ten of them.

Several algorithms of one shape: EDP-TD3 and diffusion BC cells of one env train in
one program too, as diffusion BC is EDP-TD3's update with the loss weight eta = 0 (the runs'
eta is then a traced per-run value: `mjx_edp.experiments.group`), and their checkpoints are one
evaluation program. Other algorithms are not grouped: EDP-CRR / EDP-IQL / TD3+BC are different
update functions, which in one program would share no kernel (what a program gains from more
runs is `vmap` turning the same update into wider kernels: one EDP-TD3 run 2,270 it/s, 32
vmapped 21,123 it/s in total on an H200), and XLA issues a program's kernels on one stream, so
we expect batching them to buy nothing over running their groups in turn (reasoned, not
measured).

One length per table: `Settings.steps` (default the paper's, 2M gym / 1M ant-maze steps, Table 3)
applies to every cell. A summary of the same cell at a shorter length is extended (the run
resumes past its end); one at a longer length, or with other seeds / episodes / config, is a
conflict and nothing runs until it is resolved (move the summary away, or repeat its settings).
"""

from __future__ import annotations

import dataclasses
import datetime
import functools
import json
import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mjx_edp.agents.config import train_steps
from mjx_edp.data import catalog
from mjx_edp.data import registry as data_registry
from mjx_edp.data.errors import DatasetError
from mjx_edp.eval import batch
from mjx_edp.eval import metrics as em
from mjx_edp.experiments import figures, variants
from mjx_edp.experiments import summary as sm
from mjx_edp.experiments.report import SHARED_PROGRAM, documented_datasets, sample_id
from mjx_edp.experiments.tables import EAS_ALGO, Cell, with_sources
from mjx_edp.run import checkpoint as ck
from mjx_edp.run.config import (
    AlgoSection,
    ConfigError,
    EnvSection,
    EvalSection,
    RunConfig,
    TrainSection,
)
from mjx_edp.run.rundir import _diff
from mjx_edp.run.setup import RunSpec

log = logging.getLogger(__name__)


class ExperimentError(ValueError):
    """A plan that cannot run as asked (conflicting summaries, bad --set); one line for the CLI."""


@dataclasses.dataclass(frozen=True)
class Settings:
    steps: int | None = None  # None -> the paper's length of the cell's family
    seeds: int = 3
    episodes: int = 100
    eval_every: int = 10_000
    root: str = "runs/experiments"  # run directories (not committed)
    metrics: str = "results/metrics"  # summaries (committed)
    overrides: tuple[tuple[str, Any], ...] = ()  # RunConfig keys, dotted: ("train.chunk", 10)
    generate: bool = False  # generate missing datasets instead of skipping their cells
    # Physics of that generation: None -> the generator's default (MJX on a GPU); "c" (MuJoCo C,
    # the policy on the CPU) makes the datasets of docs/datasets.md on a CPU machine; elsewhere
    # the sample can differ where floating point does (`scripts/gpu/run_cells.sh` checks it, and
    # `report.dataset_deviations` lists the cells trained on another sample).
    generate_backend: str | None = None
    # The documented samples (`report.sample_id`): training on another one logs a warning.
    datasets_md: str = "docs/datasets.md"
    progress: bool = True  # training progress bars
    # Seconds; past it no cell starts, and a training run stops right after its next checkpoint
    # (so a command with a wall-clock limit ends cleanly and the next one resumes).
    time_budget: float | None = None
    # Stop a training run at the first checkpoint from which its projected end (its pace between
    # checkpoints) passes the time budget, instead of at the budget: for run directories that do
    # not outlive the command (a scratch disk), where a run cut short is worth nothing and the
    # time is better left to the next cell.
    stop_early: bool = False
    # Seconds of the time budget kept for the deferred evaluation after a training group: the
    # training stops (or, with `stop_early`, is projected) against the budget less this.
    eval_reserve: float = 0.0
    # Several datasets of one env in one compiled program; None: where JAX has an accelerator.
    group_datasets: bool | None = None
    # Train with only checkpoints at the evaluation steps, then evaluate every checkpoint of the
    # program's cells in one batched program (`eval.deferred`): the same keys, so the same
    # scores as the loop's evaluations, in fewer, larger programs (GPU work is latency-bound at
    # a few hundred episodes).
    deferred_eval: bool = False
    # The evaluation protocol of a long run (deferred evaluation only): `episodes` per
    # evaluation, but `final_episodes` for each of the last RAT_WINDOW ones, which RAT averages
    # (so RAT is tight while the early evaluations stay cheap); None: `episodes` throughout.
    final_episodes: int | None = None
    # Also evaluate every checkpoint of a diffusion agent with one sample (num_candidates=1, no
    # EAS): the same protocol and keys, one more batched program, so the summary separates the
    # policy from the action selection.
    one_sample: bool = False
    # Compile the deferred evaluation's programs while the training runs (`_CompileAhead`);
    # None: where JAX has an accelerator (on a CPU the compiles would take the training's cores).
    compile_ahead: bool | None = None

    def __post_init__(self):
        if not self.deferred_eval and (self.final_episodes is not None or self.one_sample):
            raise ExperimentError(
                "--final-episodes and --one-sample are evaluations of the saved checkpoints: "
                "add --deferred-eval"
            )


def steps_for(cell: Cell, s: Settings) -> int:
    return s.steps if s.steps is not None else train_steps(cell.family)


def train_config(cell: Cell, s: Settings) -> RunConfig:
    """The resolved RunConfig of a training cell (of an evaluation cell: its source's)."""
    cell = cell.source or cell
    steps = steps_for(cell, s)
    # Keep the RAT window's checkpoints: the evaluation cells read exactly those; a deferred
    # evaluation reads every evaluation step's.
    keep = max(em.RAT_WINDOW, steps // s.eval_every) if s.deferred_eval else em.RAT_WINDOW
    cfg = RunConfig(
        env=EnvSection(cell.env),
        algo=AlgoSection(cell.algo),
        train=TrainSection(steps=steps, keep_checkpoints=keep),
        eval=EvalSection(every=s.eval_every, episodes=s.episodes, deferred=s.deferred_eval),
        dataset=cell.dataset,
        num_seeds=s.seeds,
        run_dir=str(Path(s.root) / cell.key),
        progress=s.progress,
    )
    if s.overrides:
        tree = cfg.to_dict()
        for key, value in s.overrides:
            _set(tree, key, value)
        try:
            cfg = RunConfig.from_dict(tree)
        except ConfigError as e:
            raise ExperimentError(f"--set: {e}") from None
    try:
        return cfg.resolve()
    except ConfigError as e:
        raise ExperimentError(f"{cell.key}: {e}") from None


def _set(tree: dict, dotted: str, value: Any) -> None:
    *path, last = dotted.split(".")
    node = tree
    for i, k in enumerate(path):
        if i > 0 and path[0] == "algo":  # algo.sampling.*: the agent's, checked on resolve
            node = node.setdefault(k, {})
            continue
        if not isinstance(node.get(k), dict):
            raise ExperimentError(f"--set {dotted}: {k!r} is not a group of RunConfig")
        node = node[k]
    if last not in node and path[:1] != ["algo"]:  # algo.*: the agent's fields, checked then
        raise ExperimentError(f"--set {dotted}: unknown key; valid here: {sorted(node)}")
    node[last] = value


# --------------------------------------------------------------------------- status


@dataclasses.dataclass(frozen=True)
class Status:
    action: str  # "done" | "new" | "resume" | "extend" | "summarize" | "evaluate" | "blocked"
    detail: str = ""

    @property
    def needs_work(self) -> bool:
        return self.action not in ("done", "blocked")


def _summary_diff(summary: dict, cfg: RunConfig) -> list[str]:
    try:
        old = RunConfig.from_stored(summary["config"])
    except (KeyError, ConfigError, TypeError) as e:
        return [f"unreadable config ({e})"]
    return _diff(old.identity(), cfg.identity())


@functools.lru_cache(maxsize=32)
def _read_dataset_info(name: str, path: str, mtime: float) -> dict | None:
    return sm.dataset_info(name)


def _local_info(name: str) -> dict | None:
    """`summary.dataset_info` of the local file of `name` (read once per file), None if absent."""
    try:
        path = data_registry.locate(name, generate=False).path
    except DatasetError:
        return None
    return _read_dataset_info(name, str(path), path.stat().st_mtime)


def _warn_other_sample(name: str, datasets_md: str) -> None:
    """Say so before training on another sample of `name` than docs/datasets.md's (made where
    the policy's arithmetic differs: docs/datasets.md, *Samples and CPUs*): its cells are then
    marked in docs/RESULTS.md, and another machine's cells on that dataset are not comparable."""
    doc, info = documented_datasets(datasets_md).get(name), _local_info(name)
    if doc is None or info is None or sample_id(info) == sample_id(doc):
        return
    log.warning(
        "%s here is another sample than %s's: %s episodes, behaviour %s, against %s, %s "
        "(made with policy ISA %s); its cells will be marked as on another sample in the report",
        name,
        datasets_md,
        info["episodes"],
        sample_id(info)[2],
        doc["episodes"],
        doc["normalized"],
        info.get("policy_isa") or "?",
    )


def _other_sample_note(cell: Cell, summary: dict) -> str:
    """Where a finished training cell's summary was measured on another sample of its dataset
    than the local file (regenerated elsewhere: another device's floating point), say so: the
    two are not the same data, and a table mixing them is marked (`report.dataset_deviations`).
    """
    info = summary.get("dataset_info") or {}
    if cell.kind != "train" or not info:
        return ""
    local_info = _local_info(cell.dataset)
    local = None if local_info is None else sample_id(local_info)
    theirs = sample_id(info)
    if local is None or local == theirs:
        return ""

    def words(sample):
        return f"{sample[1]} episodes, behaviour {sample[2]}"

    return (
        f"; measured on another sample of {cell.dataset} than the local file ({words(theirs)} "
        f"vs {words(local)}): move its summary away to retrain on this one"
    )


def status(cell: Cell, s: Settings) -> Status:
    """What running this cell now would do. Raises ExperimentError on a conflicting summary."""
    cfg = train_config(cell, s)
    steps = cfg.train.steps
    old = sm.read_summary(sm.summary_path(s.metrics, cell))
    if old is not None:
        diff = _summary_diff(old, cfg)
        if old.get("episodes") != cfg.eval.episodes:
            diff.append(f"eval.episodes: {old.get('episodes')} -> {cfg.eval.episodes}")
        final = None if s.final_episodes == cfg.eval.episodes else s.final_episodes
        if old.get("final_episodes") != final:
            diff.append(f"final episodes: {old.get('final_episodes')} -> {final}")
        if diff or old["steps"] > steps:
            if old["steps"] > steps:
                diff.append(f"train.steps: {old['steps']} -> {steps} (would shorten it)")
            path = sm.summary_path(s.metrics, cell)
            raise ExperimentError(
                f"{path} was measured with other settings ({'; '.join(diff[:4])}); repeat them "
                "(--steps/--seeds/--episodes/--final-episodes/--eval-every/--set) or move that "
                "file away"
            )
        if old["steps"] == steps:
            return Status("done", f"{steps} steps" + _other_sample_note(cell, old))
    if cell.kind == "evaluate":
        return Status("evaluate", f"{cell.source.key} checkpoints")
    try:
        data_registry.locate(cell.dataset, generate=False)
    except DatasetError:
        if not s.generate:
            return Status(
                "blocked",
                f"dataset {cell.dataset} not found (python -m mjx_edp.data generate "
                f"{cell.dataset}, or --generate)",
            )
    run_dir = Path(cfg.run_dir)
    latest = ck.latest_step(run_dir)
    if latest is not None and latest >= steps:
        return Status("summarize", f"run finished at step {latest}")
    if latest is not None:
        verb = "extend" if old is not None else "resume"
        return Status(verb, f"from step {latest} to {steps}")
    return Status("new", f"{steps} steps x {cfg.num_seeds} seeds")


def plan(cells: tuple[Cell, ...], s: Settings) -> list[tuple[Cell, Status]]:
    """Every cell to consider, in run order (evaluation cells after their sources), with its
    status; checks every configuration and summary before anything runs."""
    out: list[tuple[Cell, Status]] = []
    seen: dict[Cell, Status] = {}
    for c in with_sources(cells):
        st = status(c, s)
        src = seen.get(c.source) if c.source is not None else None
        if st.needs_work and src is not None and src.action == "blocked":
            st = Status("blocked", f"its training cell {c.source.key} is blocked")
        elif st.action == "evaluate" and src is not None and src.action == "done":
            st = _source_checkpoints(c, s) or st
        seen[c] = st
        out.append((c, st))
    return out


def _source_checkpoints(cell: Cell, s: Settings) -> Status | None:
    """Blocked where an evaluation cell's source run is summarised but its run directory lacks
    the last checkpoint (trained on another machine, or the directory was removed): the plan says
    so up front instead of failing when the cell's turn comes."""
    why = _missing_source_checkpoints(cell, train_config(cell, s))
    return None if why is None else Status("blocked", why)


def _missing_source_checkpoints(cell: Cell, cfg: RunConfig) -> str | None:
    """Why `cfg.run_dir` cannot be evaluated for `cell` (its last checkpoint is not the finished
    run's), None if it can: the one check of the plan and of `_evaluate_cells`."""
    steps = variants.last_checkpoints(Path(cfg.run_dir), window=None)
    if not steps or steps[-1] != cfg.train.steps:
        return (
            f"{cell.source.key} is done but {cfg.run_dir} holds "
            f"{f'checkpoints to step {steps[-1]}' if steps else 'no checkpoints'}, not its final "
            f"step {cfg.train.steps}: run it where those checkpoints are, or move its summary "
            "away to retrain it"
        )
    # RAT is over the last evaluations' checkpoints: a run brought back with its last one alone
    # would give a RAT of one checkpoint under RAT's name
    window = rat_steps(cfg)
    missing = [x for x in window if x not in steps]
    if missing:
        return (
            f"{cell.source.key} is done but {cfg.run_dir} lacks {len(missing)} of the "
            f"{len(window)} checkpoints RAT averages (steps {missing[0]}-{missing[-1]}): run it "
            "where those checkpoints are, or move its summary away to retrain it"
        )
    return None


TRAINS = ("new", "resume", "extend")  # statuses of a cell that trains now


def grouping(s: Settings) -> bool:
    if s.group_datasets is not None:
        return s.group_datasets
    import jax

    return jax.default_backend() != "cpu"


def program_groups(steps: list[tuple[Cell, Status]], s: Settings) -> dict[Cell, tuple[Cell, ...]]:
    """{cell: the cells it trains with in one program}, for groups of two or more: training cells
    that train now, by what one program needs them to share and by their resume step."""
    from mjx_edp.experiments.group import program_identity

    by_key: dict[str, list[Cell]] = {}
    for cell, st in steps:
        if cell.kind != "train" or st.action not in TRAINS:
            continue
        cfg = train_config(cell, s)
        key = [program_identity(cfg), ck.latest_step(cfg.run_dir)]
        by_key.setdefault(json.dumps(key, sort_keys=True), []).append(cell)
    return {c: tuple(g) for g in by_key.values() if len(g) > 1 for c in g}


def evaluation_groups(steps: list[tuple[Cell, Status]]) -> dict[Cell, tuple[Cell, ...]]:
    """{cell: the evaluation cells it is evaluated with}: the pending sampler-override cells of
    one source run (the C.4 ablations of one dataset) are one batched evaluation, one compiled
    program where they differ only in the C.4 scales (`variants.evaluate_overridden_many`)."""
    by_source: dict[Cell, list[Cell]] = {}
    for cell, st in steps:
        if cell.kind == "evaluate" and cell.algo != EAS_ALGO and st.action == "evaluate":
            by_source.setdefault(cell.source, []).append(cell)
    return {c: tuple(g) for g in by_source.values() if len(g) > 1 for c in g}


def all_groups(steps: list[tuple[Cell, Status]], s: Settings) -> dict[Cell, tuple[Cell, ...]]:
    """Training groups where `grouping(s)`; evaluation groups always (they save compiles)."""
    return {**(program_groups(steps, s) if grouping(s) else {}), **evaluation_groups(steps)}


# --------------------------------------------------------------------------- running


@dataclasses.dataclass
class RunReport:
    done: list[str] = dataclasses.field(default_factory=list)  # cells finished now
    skipped: list[str] = dataclasses.field(default_factory=list)  # already done
    failed: list[tuple[str, str]] = dataclasses.field(default_factory=list)
    stopped: str | None = None  # the time budget ran out: where (rerun to continue)


class _OutOfTime(Exception):
    """Raised after a checkpoint once the time budget is spent (args: step, why); step None: the
    training's share of the budget was spent before it started."""


def _budget_hook(
    cfg: RunConfig,
    deadline: float | None,
    on_chunk,
    stop_early: bool = False,
    busy: Callable[[], bool] | None = None,
):
    """The training loop's per-chunk hook: stops after a checkpoint past `deadline` or, with
    `stop_early`, once the pace projects the end past it. `busy()` says whether other work shares
    the host now (the evaluation compiling ahead): on CPU the training then runs at half its pace,
    on an H100 at its own (benchmarks/compile_overlap.py), so the pace is measured from the first
    checkpoint after."""
    every = cfg.train.checkpoint_every or cfg.eval.every
    first: list[tuple[int, float]] = []  # the first checkpoint seen: after compile and warm-up

    def hook(step: int) -> None:
        if on_chunk is not None:
            on_chunk(step)
        # stop only right after a checkpoint, and never at the last step: that run is finished
        # (its summary is only a write)
        can_stop = step % every == 0 and step < cfg.train.steps
        if deadline is None or not can_stop:
            return
        now = time.perf_counter()
        if now > deadline:
            raise _OutOfTime(step, "time budget spent")
        if not stop_early:
            return
        if busy is not None and busy():
            first.clear()
            return
        if not first:
            first.append((step, now))
            return
        step0, t0 = first[0]
        if step - step0 < cfg.train.steps // 10:
            return  # a pace over a few checkpoints is noise: the first saves, a compile beside it
        end = now + (now - t0) / (step - step0) * (cfg.train.steps - step)
        if end > deadline:
            raise _OutOfTime(
                step, f"would end {end - deadline:.0f} s past the time budget (projected)"
            )

    return hook


def run(
    cells: tuple[Cell, ...],
    s: Settings,
    *,
    on_chunk: Callable[[int], None] | None = None,
    echo: Callable[[str], None] = print,
) -> RunReport:
    """Run every cell that is not done; a cell that fails (missing dataset, diverged run, ...)
    is reported and the next one runs."""
    from mjx_edp.train.loop import TrainingDiverged

    steps = plan(cells, s)
    todo = sum(st.needs_work for _, st in steps)
    groups = all_groups(steps, s)
    steps = run_order(steps, groups)
    echo(f"{len(steps)} cells, {todo} to run; runs in {s.root}, summaries in {s.metrics}")
    report = RunReport()
    finished: set[Cell] = set()
    handled: set[Cell] = set()  # trained with an earlier cell's group
    spent: list[float] = []
    t_all = time.perf_counter()
    deadline = None if s.time_budget is None else t_all + s.time_budget
    worked = 0
    for i, (cell, st) in enumerate(steps, 1):
        head = f"[{i}/{len(steps)}] {cell.table}/{cell.key}"
        if cell in handled:
            continue
        if st.needs_work and deadline is not None and time.perf_counter() > deadline:
            report.stopped = f"before {cell.key}"
            echo(f"{head}: time budget spent; not started (run the command again to go on)")
            break
        if not st.needs_work:
            echo(f"{head}: {st.action} ({st.detail})")
            if st.action == "done":
                report.skipped.append(cell.key)
                finished.add(cell)
            else:
                report.failed.append((cell.key, st.detail))
            continue
        if cell.source is not None and cell.source not in finished:
            why = f"its training cell {cell.source.key} did not finish"
            report.failed.append((cell.key, why))
            echo(f"{head}: blocked ({why})")
            continue
        members = groups.get(cell, (cell,))
        handled.update(members)
        echo(f"{head}: {st.action} ({st.detail}){_with(members, s)}")
        t = time.perf_counter()
        try:
            done, failed = _run_cells(members, s, on_chunk, deadline)
        except _OutOfTime as e:
            if e.args[0] is None:
                report.stopped = f"before {cell.key}"
                echo(f"{head}: {e.args[1]}; not started (run the command again to go on)")
                break
            report.stopped = f"{', '.join(c.key for c in members)} at step {e.args[0]}"
            echo(
                f"{head}: {e.args[1]}; stopped after the checkpoint at step {e.args[0]} "
                "(run the command again to resume)"
            )
            break
        except (
            ConfigError,
            DatasetError,
            ck.CheckpointError,
            TrainingDiverged,
            sm.SummaryExists,
        ) as e:
            done, failed = [], [(c, str(e)) for c in members]
        for c, why in failed:
            report.failed.append((c.key, why))
            echo(f"{head}: FAILED{'' if c is cell else f' {c.key}'}: {why}")
        if not done:
            continue
        spent.append(time.perf_counter() - t)
        worked += len(done)
        finished.update(c for c, _ in done)
        report.done += [c.key for c, _ in done]
        left = todo - worked
        eta = sum(spent) / worked * left
        echo(
            f"{head}: done in {_hms(spent[-1])} -> {', '.join(str(p) for _, p in done)}; "
            f"{left} to run, ETA {_hms(eta)} (elapsed {_hms(time.perf_counter() - t_all)})"
        )
    echo(
        f"finished {len(report.done)}, already done {len(report.skipped)}, "
        f"not run {len(report.failed)}"
        + (f"; stopped by the time budget {report.stopped}" if report.stopped else "")
    )
    for key, why in report.failed:
        echo(f"  not run: {key}: {why}")
    return report


def _with(members: tuple[Cell, ...], s: Settings) -> str:
    if len(members) == 1:
        return ""
    others = ", ".join(c.key for c in members[1:])
    if members[0].kind == "evaluate":
        return f", in one evaluation with {others} ({len(members)} samplers)"
    return f", in one program with {others} ({len(members) * s.seeds} runs)"


def _run_cells(cells: tuple[Cell, ...], s: Settings, on_chunk, deadline: float | None):
    """([(cell, summary path)] done, [(cell, why)] failed) of one cell or one program's group.
    A diverged run of a group fails alone: the others go on from their last checkpoint."""
    from mjx_edp.train.loop import TrainingDiverged

    if cells[0].kind == "evaluate":
        return list(zip(cells, _evaluate_cells(cells, s), strict=True)), []
    todo, failed = list(cells), []
    while todo:
        try:
            return list(zip(todo, _train_cells(todo, s, on_chunk, deadline), strict=True)), failed
        except TrainingDiverged as e:
            if len(todo) == 1:
                raise
            bad = {Path(d).resolve() for d in e.run_dirs}
            lost = [c for c in todo if Path(train_config(c, s).run_dir).resolve() in bad] or todo
            failed += [(c, str(e)) for c in lost]
            todo = [c for c in todo if c not in lost]
    return [], failed


def _train_cells(cells: list[Cell], s: Settings, on_chunk, deadline: float | None) -> list[Path]:
    """Train the cells (one program) unless finished, then write each one's summary."""
    from mjx_edp.experiments.group import train_group

    cfgs = [train_config(c, s) for c in cells]
    # A finished run is not compiled again.
    pending = [
        i for i, cfg in enumerate(cfgs) if (ck.latest_step(cfg.run_dir) or 0) < cfg.train.steps
    ]
    # the deferred evaluation runs after the training: keep its reserve out of the budget
    reserve = s.eval_reserve if s.deferred_eval else 0.0
    train_deadline = None if deadline is None else deadline - reserve
    if pending and train_deadline is not None and time.perf_counter() > train_deadline:
        # started now, it would stop at its first checkpoint (its run lost on a scratch disk)
        left = f"under the evaluation's reserve ({reserve:.0f} s) of the time budget left"
        raise _OutOfTime(None, left if reserve else "time budget spent")
    if pending:
        if s.generate:
            options = {"backend": s.generate_backend} if s.generate_backend else {}
            for i in pending:
                data_registry.locate(cells[i].dataset, generate=True, generate_options=options)
        for name in sorted({cells[i].dataset for i in pending}):
            _warn_other_sample(name, s.datasets_md)
        group = [cfgs[i] for i in pending]
        ahead = None
        if s.deferred_eval and compile_ahead(s):
            ahead = _CompileAhead(cfgs, s.final_episodes, s.one_sample)
            ahead.start()
        busy = None if ahead is None else ahead.is_alive
        hook = _budget_hook(group[0], train_deadline, on_chunk, s.stop_early, busy=busy)
        try:
            train_group(group, on_chunk=hook)
        except BaseException:
            if ahead is not None:
                # a compile in flight cannot be cut short, and the process must not exit under
                # it (XLA aborts): the stop waits for it (the unused evaluation reserve)
                ahead.stopped.set()
                ahead.join()
            raise
        if ahead is not None:
            ahead.join()  # its programs are the evaluation's next
    deferred = _deferred_evaluation(cfgs, s.final_episodes, s.one_sample)
    trajectories = {i: d["trajectory"] for i, d in deferred.items() if "trajectory" in d}
    trajectories |= _last_trajectories(cfgs, skip=set(trajectories))
    sampling = RunSpec(cfgs[0]).sampling
    record = None if sampling is None else dataclasses.asdict(sampling)
    out = []
    for i, (cell, cfg) in enumerate(zip(cells, cfgs, strict=True)):
        summary = sm.train_summary(
            cell, cfg, Path(cfg.run_dir), record, sm.dataset_info(cell.dataset), deferred.get(i)
        )
        path = sm.write_summary(sm.summary_path(s.metrics, cell), summary)
        traj = trajectories.get(i)
        if traj is not None:  # after the summary: never over another command's record
            figures.write_trajectory(figures.trajectory_path(path), traj)
        out.append(path)
    return out


def eval_steps(cfg: RunConfig) -> list[int]:
    """The steps the training loop evaluates at (every `eval.every`, and the last)."""
    every, steps = cfg.eval.every, cfg.train.steps
    return sorted({*range(every, steps + 1, every), steps})


def rat_steps(cfg: RunConfig) -> list[int]:
    """The last RAT_WINDOW evaluation steps: the checkpoints RAT averages."""
    return eval_steps(cfg)[-em.RAT_WINDOW :]


def episode_plan(
    cfg: RunConfig, steps: list[int], final_episodes: int | None = None
) -> list[tuple[int, list[int]]]:
    """[(episodes, evaluation steps)]: `steps` by the episodes each is evaluated with, the last
    RAT_WINDOW evaluation steps with `final_episodes` (None: `cfg.eval.episodes` for all)."""
    if final_episodes is None or final_episodes == cfg.eval.episodes:
        return [(cfg.eval.episodes, list(steps))] if steps else []
    final = set(rat_steps(cfg))
    head = [x for x in steps if x not in final]
    tail = [x for x in steps if x in final]
    return [(n, xs) for n, xs in ((cfg.eval.episodes, head), (final_episodes, tail)) if xs]


def _scores_by_step(out: dict, part, results, n: int, record_xy: bool, cfgs) -> None:
    for (i, xs), res in zip(part, results, strict=True):
        per_seed = np.asarray(res["scores"], np.float64).mean(-1)  # (checkpoints, seeds)
        rates = np.asarray(res["flipped"], np.float64).mean(-1) if "flipped" in res else None
        for j, x in enumerate(xs):
            out.setdefault(i, {})[x] = {
                "per_seed": per_seed[j].tolist(),
                "flipped": None if rates is None else rates[j].tolist(),
                "episodes": n,
            }
        if record_xy and cfgs[i].train.steps in xs:
            out[i][cfgs[i].train.steps]["res"] = res


def _programs_of_plan(
    cfgs: list[RunConfig],
    todo: list[tuple[int, list[int]]],
    final_episodes: int | None,
    record_xy: bool,
) -> list[tuple[int, list[tuple[int, list[int]]], bool, list[int]]]:
    """The deferred evaluation's programs, in order: (episodes, [(index in cfgs, steps)], whether
    it records the ant-maze torso paths, the positions in that list of the runs that sample
    actions, for the one-sample pass)."""
    by_episodes: dict[int, list[tuple[int, list[int]]]] = {}
    for i, missing in todo:
        for n, xs in episode_plan(cfgs[i], missing, final_episodes):
            by_episodes.setdefault(n, []).append((i, xs))
    out = []
    for n, part in sorted(by_episodes.items()):
        # ant-maze torso paths only where a run's last step is evaluated (the report's picture)
        xy = record_xy and any(cfgs[i].train.steps in xs for i, xs in part)
        sampled = [k for k, (i, _) in enumerate(part) if RunSpec(cfgs[i]).sampling is not None]
        out.append((n, part, xy, sampled))
    return out


ONE_SAMPLE = {"num_candidates": 1}


def _evaluate_plan(
    cfgs: list[RunConfig],
    todo: list[tuple[int, list[int]]],
    final_episodes: int | None,
    one_sample: bool = False,
    record_xy: bool = False,
) -> tuple[dict[int, dict[int, dict]], dict[int, dict[int, dict]], dict]:
    """Evaluate each (index in cfgs, steps) of `todo` by `episode_plan`: one batched program per
    episode count (and `batch.program_key`), with the training runs' own evaluation keys; with
    `one_sample`, the same loaded checkpoints of the runs that sample actions once more with
    num_candidates=1. ({index: {step: {"per_seed", "flipped", "episodes", "res"}}} for the
    runs' own sampler and for one sample, the timing summed over the programs)."""
    evals: dict[int, dict[int, dict]] = {i: {} for i, _ in todo}
    single: dict[int, dict[int, dict]] = {}
    timing = {
        "compile_s": 0.0, "run_s": 0.0, "env_steps": 0.0, "programs": 0, "precompiled": 0,
        "load_s": 0.0,
    }  # fmt: skip
    backend = cfgs[0].eval.backend

    def evaluate(runs, part, n, xy, what):
        results, t = batch.evaluate_runs(runs, n, None, backend, record_xy=xy)
        for k in ("compile_s", "run_s", "env_steps", "programs", "precompiled"):
            timing[k] += t.get(k, 0)
        policies = sum(len(xs) * cfgs[i].num_seeds for i, xs in part)
        log.info(
            "evaluated %d checkpoints x seeds x %d episodes (%s): compile %.1f s%s, run %.1f s",
            policies, n, what, t.get("compile_s", 0.0),
            " (compiled ahead)" if t.get("precompiled") else "", t.get("run_s", 0.0),
        )  # fmt: skip
        return results

    for n, part, xy, sampled in _programs_of_plan(cfgs, todo, final_episodes, record_xy):
        t = time.perf_counter()
        runs = [batch.load_run(cfgs[i].run_dir, xs) for i, xs in part]
        load_s = time.perf_counter() - t
        timing["load_s"] += load_s
        log.info("loaded %d checkpoints in %.1f s", sum(len(xs) for _, xs in part), load_s)
        _scores_by_step(evals, part, evaluate(runs, part, n, xy, "their sampler"), n, xy, cfgs)
        if one_sample and sampled:
            ones = [batch.with_sampling(runs[k], ONE_SAMPLE) for k in sampled]
            results = evaluate(ones, [part[k] for k in sampled], n, False, "one sample")
            _scores_by_step(single, [part[k] for k in sampled], results, n, False, cfgs)
        del runs
    return evals, single, timing


def _deferred_todo(cfgs: list[RunConfig]) -> tuple[list[tuple[int, list[int]]], dict]:
    """([(index in cfgs, the evaluation steps its history lacks)], {index: recorded evals})."""
    todo, recorded = [], {}
    for i, cfg in enumerate(cfgs):
        rec = sm.recorded_evals(Path(cfg.run_dir))
        missing = [x for x in eval_steps(cfg) if x not in rec.steps]
        if missing:
            todo.append((i, missing))
            recorded[i] = rec
    return todo, recorded


def compile_ahead(s: Settings) -> bool:
    if s.compile_ahead is not None:
        return s.compile_ahead
    import jax

    return jax.default_backend() != "cpu"


class _CompileAhead(threading.Thread):
    """Compiles the deferred evaluation's programs while the runs train, so the evaluation after
    the training only runs them (`batch.precompile`): each program's shapes come from a run's
    first checkpoint, repeated for the steps it will evaluate. On an accelerator the training
    leaves the host's cores idle; the compiles (tens of seconds each at a 1000-step horizon)
    then cost EDP-TD3's training nothing on an H100 (`benchmarks/compile_overlap.py`). A failure
    here only logs: the evaluation compiles as it would anyway."""

    def __init__(self, cfgs: list[RunConfig], final_episodes: int | None, one_sample: bool):
        super().__init__(name="compile-ahead", daemon=True)
        self.cfgs, self.final_episodes, self.one_sample = cfgs, final_episodes, one_sample
        self.stopped = threading.Event()
        self.seconds = 0.0

    def _first_checkpoints(self) -> list[int] | None:
        while not self.stopped.is_set():
            saved = [ck.saved_steps(cfg.run_dir) for cfg in self.cfgs]
            if all(saved):
                return [steps[0] for steps in saved]
            self.stopped.wait(1.0)
        return None

    def run(self) -> None:
        try:
            firsts = self._first_checkpoints()
            if firsts is None:
                return
            cfgs = self.cfgs
            todo, _ = _deferred_todo(cfgs)
            record_xy = cfgs[0].env_spec.has_maze
            backend = cfgs[0].eval.backend
            first = {i: batch.load_run(cfgs[i].run_dir, [firsts[i]]) for i, _ in todo}
            for n, part, xy, sampled in _programs_of_plan(
                cfgs, todo, self.final_episodes, record_xy
            ):
                if self.stopped.is_set():
                    return
                runs = [_standing_in(first[i], xs) for i, xs in part]
                self.seconds += batch.precompile(runs, n, None, backend, record_xy=xy)
                if self.one_sample and sampled and not self.stopped.is_set():
                    ones = [batch.with_sampling(runs[k], ONE_SAMPLE) for k in sampled]
                    self.seconds += batch.precompile(ones, n, None, backend)
                log.info("compiled ahead the evaluation at %d episodes (%.1f s so far)", n,
                         self.seconds)  # fmt: skip
        except Exception as e:  # noqa: BLE001 - the evaluation compiles by itself then
            log.warning("compiling the evaluation ahead failed (%s); it compiles later", e)


def _standing_in(first: batch.RunCheckpoints, steps: list[int]) -> batch.RunCheckpoints:
    """A run's first checkpoint repeated once per step of `steps`: the shapes of those steps."""
    import jax
    import jax.numpy as jnp

    states = jax.tree.map(lambda x: jnp.repeat(x, len(steps), axis=0), first.states)
    return dataclasses.replace(first, steps=list(steps), states=states)


def _deferred_evaluation(
    cfgs: list[RunConfig], final_episodes: int | None = None, one_sample: bool = False
) -> dict[int, dict]:
    """Finished runs whose evaluation history lacks some of `eval_steps` (trained with
    `eval.deferred`, or a kill between training and this): those checkpoints of every such run,
    in one batched evaluation per episode count (`episode_plan`), with the training run's own
    evaluation keys; with `one_sample`, the checkpoints of the runs that sample actions again
    with num_candidates=1. {index in cfgs: {"steps", "history", "timing", "share",
    "evaluated_steps", "episodes", "one_sample"}}; the history is the run's complete one,
    (evaluations, seeds); `timing` is the whole call's, `share` this run's part of it."""
    todo, recorded = _deferred_todo(cfgs)
    if not todo:
        return {}
    # Ant-maze: the torso paths too, for the report's trajectory pictures (an extra output of
    # the same program, not another compile; the scores are unchanged).
    record_xy = cfgs[0].env_spec.has_maze
    evals, single, timing = _evaluate_plan(cfgs, todo, final_episodes, one_sample, record_xy)
    out = {}
    for i, missing in todo:
        rec, got, cfg = recorded[i], evals[i], cfgs[i]
        known = dict(zip(rec.steps, rec.history, strict=True))
        merged = known | {x: got[x]["per_seed"] for x in missing}
        steps = sorted(merged)
        flipped = dict(rec.flipped)
        flipped |= {x: got[x]["flipped"] for x in missing if got[x]["flipped"] is not None}
        out[i] = {
            "steps": steps,
            "history": [merged[x] for x in steps],
            "flipped": flipped,
            "timing": timing,
            "share": 1.0 / len(todo),
            "evaluated_steps": missing,
            "episodes": {x: got[x]["episodes"] for x in missing},
        }
        if i in single:
            xs = sorted(single[i])
            out[i]["one_sample"] = {
                "steps": xs,
                "history": [single[i][x]["per_seed"] for x in xs],
                "episodes": {x: single[i][x]["episodes"] for x in xs},
            }
        last = got.get(cfg.train.steps, {})
        if "res" in last:
            out[i]["trajectory"] = figures.trajectory_record(
                last["res"], cfg.dataset, cfg.algo.name, cfg.maze
            )
    return out


def _last_trajectories(cfgs: list[RunConfig], skip: set[int]) -> dict[int, dict]:
    """{index in cfgs: trajectory record} for the ant-maze runs not in `skip`: their last
    checkpoint rolled out again for `figures.RECORD_EPISODES` episodes with the torso paths
    kept. The training loop's own evaluations keep no paths, so a run evaluated in the loop
    (the CPU path) needs this short extra rollout (about a minute on CPU; not in the summary's
    cost, and the scores come from the loop's evaluations alone)."""
    todo = [i for i, cfg in enumerate(cfgs) if i not in skip and cfg.env_spec.has_maze]
    if not todo:
        return {}
    runs = [batch.load_run(cfgs[i].run_dir, [cfgs[i].train.steps]) for i in todo]
    results, _ = batch.evaluate_runs(
        runs, figures.RECORD_EPISODES, None, cfgs[todo[0]].eval.backend, record_xy=True
    )
    return {
        i: figures.trajectory_record(res, cfgs[i].dataset, cfgs[i].algo.name, cfgs[i].maze)
        for i, res in zip(todo, results, strict=True)
    }


def _evaluate_cells(cells: tuple[Cell, ...], s: Settings) -> list[Path]:
    """Evaluation cells of one source run (one cell, or an `evaluation_groups` group), each
    summary with the shared program's cost and its share of it."""
    cell = cells[0]
    cfg = train_config(cell, s)
    source_dir = Path(cfg.run_dir)
    why = _missing_source_checkpoints(cell, cfg)
    if why is not None:
        raise ck.CheckpointError(why)
    steps = rat_steps(cfg)  # there: the check above
    run = batch.load_run(source_dir, steps)
    if cell.algo == EAS_ALGO:
        score, timing = variants.evaluate_with_sampling(
            run, variants.eas_sampling(run.config), s.episodes
        )
        scores, samplings = [score], [variants.eas_record(run.config)]
    else:
        overrides = [dict(c.sampling) for c in cells]
        (scores, samplings), timing = variants.evaluate_overridden_many(run, overrides, s.episodes)
    programs = timing.get("by_run") or [None] * len(cells)
    out = []
    for c, score, sampling, program in zip(cells, scores, samplings, programs, strict=True):
        others = [o.key for o in cells if o is not c]
        summary = sm.eval_summary(
            c, cfg, source_dir, steps, score, sampling, timing, s.episodes, others, program
        )
        out.append(sm.write_summary(sm.summary_path(s.metrics, c), summary))
    return out


def _hms(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}"


def run_order(
    steps: list[tuple[Cell, Status]], groups: dict[Cell, tuple[Cell, ...]]
) -> list[tuple[Cell, Status]]:
    """The plan in the order `run` takes it: a program's group together, then the evaluation
    cells of its members, so that they run while those checkpoints are surely on the machine (a
    later group cut by the time budget on a scratch disk would otherwise take them along)."""
    evals: dict[Cell, list[tuple[Cell, Status]]] = {}
    for cell, st in steps:
        if cell.source is not None:
            evals.setdefault(cell.source, []).append((cell, st))
    status_of = dict(steps)
    out: list[tuple[Cell, Status]] = []
    placed: set[Cell] = set()
    for cell, _ in steps:
        if cell in placed:
            continue
        for member in groups.get(cell, (cell,)):
            for item in [(member, status_of[member]), *evals.get(member, [])]:
                if item[0] not in placed:
                    placed.add(item[0])
                    out.append(item)
    return out


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A training program's wall time, scaled from a measured program of the same algorithms."""

    seconds: float
    ref: str  # the measured cell whose program it is scaled from
    ref_runs: int
    ref_steps: int
    device: str


def _program_algos(algos) -> tuple[str, ...]:
    """The training programs of `algos`: one program trains diffusion BC as EDP-TD3, at its cost."""
    return tuple(sorted({SHARED_PROGRAM.get(a, a) for a in algos}))


def _measured_algos(summary: dict) -> tuple[str, ...]:
    """The programs a measured cell's program trained (its own and those it shared with)."""
    shared = summary.get("cost", {}).get("shared_with") or []
    return _program_algos([summary["algo"], *(Path(p).name.split("__")[-1] for p in shared)])


def estimate_program(
    members: tuple[Cell, ...], s: Settings, measured: list[dict]
) -> Estimate | None:
    """The wall time of the training program of `members` (compile, training, its evaluations),
    scaled linearly in steps and in runs (more runs in one program cost at most that) from a
    finished program of the same algorithms and evaluation protocol on an accelerator: the one
    with the nearest run count, then of the same env (its episodes' lengths set the evaluation's
    cost), then the last measured. Rough: another env or card can be a third off. None where
    nothing compares."""
    runs = len(members) * s.seeds
    algos = _program_algos(c.algo for c in members)
    steps = train_config(members[0], s).train.steps
    fits = []
    for m in measured:
        cost = m.get("cost", {})
        if (
            cost.get("backend") in (None, "cpu")
            or not cost.get("wall_s")
            or _measured_algos(m) != algos
            or m.get("episodes") != s.episodes
            or m.get("final_episodes") != (s.final_episodes if s.deferred_eval else None)
            or (
                m.get("sampling")
                and bool(m.get("one_sample")) != (s.one_sample and s.deferred_eval)
            )
        ):
            continue
        ref_runs = int(cost.get("runs_in_program") or m["seeds"])
        other_env = catalog.dataset_spec(m["dataset"]).env != members[0].env
        fits.append((abs(ref_runs - runs), other_env, -_written(m), m, ref_runs))
    if not fits:
        return None
    *_, m, ref_runs = min(fits, key=lambda f: f[:3])
    wall = m["cost"]["wall_s"] + m["cost"].get("compile_s", 0.0)
    scale = steps / m["steps"] * max(1.0, runs / ref_runs)
    return Estimate(wall * scale, f"{m['dataset']}__{m['algo']}", ref_runs, m["steps"],
                    m["cost"].get("device_kind") or "?")  # fmt: skip


def _written(summary: dict) -> float:
    try:
        return datetime.datetime.fromisoformat(summary.get("written", "")).timestamp()
    except (TypeError, ValueError):
        return 0.0


def _measured(s: Settings, table: str) -> list[dict]:
    return [
        m
        for p in sorted((Path(s.metrics) / table).glob("*.json"))
        if (m := sm.read_summary(p)) is not None and m.get("kind", "train") == "train"
    ]


def describe_plan(steps: list[tuple[Cell, Status]], s: Settings | None = None) -> str:
    """The plan, one line per cell, in run order; with `s`, which cells train in one program
    and about how long each program takes (`estimate_program`, from the summaries under
    `s.metrics`), their sum, and whether it fits `s.time_budget`."""
    groups = all_groups(steps, s) if s is not None else {}
    steps = run_order(steps, groups)
    lines = [f"{len(steps)} cells ({sum(st.needs_work for _, st in steps)} to run):"]
    measured: dict[str, list[dict]] = {}
    total, unknown = 0.0, 0
    for i, (cell, st) in enumerate(steps, 1):
        members = groups.get(cell, (cell,))
        what = "evaluation" if cell.kind == "evaluate" else "program"
        shared = _with(members, s) if members[0] == cell else f", in {members[0].key}'s {what}"
        line = f"  [{i}/{len(steps)}] {cell.table}/{cell.key}: {st.action} ({st.detail})"
        if s is not None and cell.kind == "train" and st.action in TRAINS and members[0] == cell:
            if cell.table not in measured:
                measured[cell.table] = _measured(s, cell.table)
            est = estimate_program(members, s, measured[cell.table])
            if est is None:
                unknown += 1
            else:
                total += est.seconds
                line += (
                    f"; about {est.seconds / 60:.0f} min on {est.device} (from {est.ref}'s "
                    f"program: {est.ref_runs} runs, {est.ref_steps:,} steps)"
                )
        lines.append(line + shared)
    if total:
        end = f"estimated training programs: about {total / 60:.0f} min"
        if unknown:
            end += f" and {unknown} with no measured program to compare"
        if s.time_budget is not None:
            verdict = "fits" if total <= s.time_budget else "does not fit"
            end += f"; {verdict} the time budget of {s.time_budget / 60:.0f} min"
        lines.append(end + " (datasets to generate not counted)")
    return "\n".join(lines)
