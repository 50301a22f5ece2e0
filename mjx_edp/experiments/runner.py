"""Running a table: its cells one after another, each resumable, each leaving a summary.

    report = run(select("locomotion"), Settings(steps=200_000))

A training cell is one `mjx_edp.train.loop.train` run (all seeds under `vmap`) in
`<root>/<dataset>__<algo>`; re-running resumes it from its latest checkpoint (the train API's
run-directory rule). When it has finished, its summary is written to
`<metrics>/<table>/<dataset>__<algo>.json`; a cell whose summary is there, for the same
configuration and length, is skipped. An evaluation cell (`tables` module doc) runs after its
training cell, from that run's checkpoints.

One length per table: `Settings.steps` (default the paper's, 2M gym / 1M ant-maze steps, Table 3)
applies to every cell. A summary of the same cell at a shorter length is extended (the run
resumes past its end); one at a longer length, or with other seeds / episodes / config, is a
conflict and nothing runs until it is resolved (move the summary away, or repeat its settings).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mjx_edp.agents.config import train_steps
from mjx_edp.data import registry as data_registry
from mjx_edp.data.errors import DatasetError
from mjx_edp.eval import batch
from mjx_edp.eval import metrics as em
from mjx_edp.experiments import summary as sm
from mjx_edp.experiments import variants
from mjx_edp.experiments.tables import EAS_ALGO, Cell, with_sources
from mjx_edp.train import checkpoint as ck
from mjx_edp.train.config import (
    AlgoSection,
    ConfigError,
    EnvSection,
    EvalSection,
    RunConfig,
    TrainSection,
)
from mjx_edp.train.rundir import _diff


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
    progress: bool = True  # training progress bars
    # Seconds; past it no cell starts, and a training run stops right after its next checkpoint
    # (so a command with a wall-clock limit ends cleanly and the next one resumes).
    time_budget: float | None = None


def steps_for(cell: Cell, s: Settings) -> int:
    return s.steps if s.steps is not None else train_steps(cell.family)


def train_config(cell: Cell, s: Settings) -> RunConfig:
    """The resolved RunConfig of a training cell (of an evaluation cell: its source's)."""
    cell = cell.source or cell
    cfg = RunConfig(
        env=EnvSection(cell.env),
        algo=AlgoSection(cell.algo),
        # Keep the RAT window's checkpoints: the evaluation cells read exactly those.
        train=TrainSection(steps=steps_for(cell, s), keep_checkpoints=em.RAT_WINDOW),
        eval=EvalSection(every=s.eval_every, episodes=s.episodes),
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
    for k in path:
        if not isinstance(node.get(k), dict):
            raise ExperimentError(f"--set {dotted}: {k!r} is not a group of RunConfig")
        node = node[k]
    if last not in node:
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
        old = RunConfig.from_dict(summary["config"])
    except (KeyError, ConfigError, TypeError) as e:
        return [f"unreadable config ({e})"]
    return _diff(old.identity(), cfg.identity())


def _latest_step(run_dir: Path) -> int | None:
    if not ck.checkpoint_dir(run_dir).is_dir():
        return None
    mngr = ck.Checkpointer(run_dir, read_only=True)
    try:
        return mngr.latest_step()
    finally:
        mngr.close()


def status(cell: Cell, s: Settings) -> Status:
    """What running this cell now would do. Raises ExperimentError on a conflicting summary."""
    cfg = train_config(cell, s)
    steps = cfg.train.steps
    old = sm.read_summary(sm.summary_path(s.metrics, cell))
    if old is not None:
        diff = _summary_diff(old, cfg)
        if old.get("episodes") != cfg.eval.episodes:
            diff.append(f"eval.episodes: {old.get('episodes')} -> {cfg.eval.episodes}")
        if diff or old["steps"] > steps:
            if old["steps"] > steps:
                diff.append(f"train.steps: {old['steps']} -> {steps} (would shorten it)")
            path = sm.summary_path(s.metrics, cell)
            raise ExperimentError(
                f"{path} was measured with other settings ({'; '.join(diff[:4])}); repeat them "
                "(--steps/--seeds/--episodes/--eval-every/--set) or move that file away"
            )
        if old["steps"] == steps:
            return Status("done", f"{steps} steps")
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
    latest = _latest_step(run_dir)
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
        seen[c] = st
        out.append((c, st))
    return out


# --------------------------------------------------------------------------- running


@dataclasses.dataclass
class RunReport:
    done: list[str] = dataclasses.field(default_factory=list)  # cells finished now
    skipped: list[str] = dataclasses.field(default_factory=list)  # already done
    failed: list[tuple[str, str]] = dataclasses.field(default_factory=list)
    stopped: str | None = None  # the time budget ran out: where (rerun to continue)


class _OutOfTime(Exception):
    """Raised after a checkpoint once the time budget is spent."""


def _budget_hook(cfg: RunConfig, deadline: float | None, on_chunk):
    every = cfg.train.checkpoint_every or cfg.eval.every

    def hook(step: int) -> None:
        if on_chunk is not None:
            on_chunk(step)
        at_checkpoint = step % every == 0 or step == cfg.train.steps
        if deadline is not None and at_checkpoint and time.perf_counter() > deadline:
            raise _OutOfTime(step)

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
    echo(f"{len(steps)} cells, {todo} to run; runs in {s.root}, summaries in {s.metrics}")
    report = RunReport()
    finished: set[Cell] = set()
    spent: list[float] = []
    t_all = time.perf_counter()
    deadline = None if s.time_budget is None else t_all + s.time_budget
    worked = 0
    for i, (cell, st) in enumerate(steps, 1):
        head = f"[{i}/{len(steps)}] {cell.table}/{cell.key}"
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
        echo(f"{head}: {st.action} ({st.detail})")
        t = time.perf_counter()
        try:
            path = _run_cell(cell, s, on_chunk, deadline)
        except _OutOfTime as e:
            report.stopped = f"{cell.key} at step {e.args[0]}"
            echo(
                f"{head}: time budget spent; stopped after the checkpoint at step {e.args[0]} "
                "(run the command again to resume)"
            )
            break
        except (ConfigError, DatasetError, ck.CheckpointError, TrainingDiverged) as e:
            report.failed.append((cell.key, str(e)))
            echo(f"{head}: FAILED: {e}")
            continue
        spent.append(time.perf_counter() - t)
        worked += 1
        finished.add(cell)
        report.done.append(cell.key)
        left = todo - worked
        eta = sum(spent) / len(spent) * left
        echo(
            f"{head}: done in {_hms(spent[-1])} -> {path}; {left} to run, ETA {_hms(eta)} "
            f"(elapsed {_hms(time.perf_counter() - t_all)})"
        )
    echo(
        f"finished {len(report.done)}, already done {len(report.skipped)}, "
        f"not run {len(report.failed)}"
        + (f"; stopped by the time budget {report.stopped}" if report.stopped else "")
    )
    for key, why in report.failed:
        echo(f"  not run: {key}: {why}")
    return report


def _run_cell(cell: Cell, s: Settings, on_chunk, deadline: float | None) -> Path:
    cfg = train_config(cell, s)
    if cell.kind == "train":
        return _train_cell(cell, cfg, s, _budget_hook(cfg, deadline, on_chunk))
    return _evaluate_cell(cell, cfg, s)


def _train_cell(cell: Cell, cfg: RunConfig, s: Settings, on_chunk) -> Path:
    from mjx_edp.train.loop import train

    run_dir = Path(cfg.run_dir)
    latest = _latest_step(run_dir)
    if latest is None or latest < cfg.train.steps:  # a finished run is not compiled again
        if s.generate:
            data_registry.locate(cell.dataset, generate=True)
        run_dir = train(cfg, on_chunk=on_chunk)
    from mjx_edp.train.setup import build_agent, eval_sampling

    sampling = eval_sampling(cfg, build_agent(cfg))
    summary = sm.train_summary(
        cell,
        cfg,
        run_dir,
        None if sampling is None else dataclasses.asdict(sampling),
        sm.dataset_info(cell.dataset),
    )
    return sm.write_summary(sm.summary_path(s.metrics, cell), summary)


def _evaluate_cell(cell: Cell, cfg: RunConfig, s: Settings) -> Path:
    source_dir = Path(cfg.run_dir)
    steps = variants.last_checkpoints(source_dir)
    if not steps or steps[-1] != cfg.train.steps:
        raise ck.CheckpointError(
            f"{source_dir}: needs the checkpoints of the finished run {cell.source.key} "
            f"(have steps {steps or 'none'}); its run directory is not on this machine?"
        )
    run = batch.load_run(source_dir, steps)
    if cell.algo == EAS_ALGO:
        scores, timing = variants.evaluate_with_sampling(
            run, variants.eas_sampling(run.config), s.episodes
        )
        sampling = variants.eas_record(run.config)
    else:
        scores, timing, sampling = variants.evaluate_overridden(
            run, dict(cell.sampling), s.episodes
        )
    summary = sm.eval_summary(cell, cfg, source_dir, steps, scores, sampling, timing, s.episodes)
    return sm.write_summary(sm.summary_path(s.metrics, cell), summary)


def _hms(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}"


def describe_plan(steps: list[tuple[Cell, Status]]) -> str:
    lines = [f"{len(steps)} cells ({sum(st.needs_work for _, st in steps)} to run):"]
    for i, (cell, st) in enumerate(steps, 1):
        lines.append(f"  [{i}/{len(steps)}] {cell.table}/{cell.key}: {st.action} ({st.detail})")
    return "\n".join(lines)


def as_json(value: str) -> Any:
    """A --set value: JSON when it parses (numbers, lists, true/null), else the string."""
    try:
        return json.loads(value)
    except json.JSONDecodeError:
        return value
