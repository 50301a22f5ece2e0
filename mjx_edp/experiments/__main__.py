"""`python -m mjx_edp.experiments run TABLE ...`, `... collect` and `... report`.

    run TABLE [--steps N] [--seeds 3] [--episodes 100] [--eval-every 10000]
              [--only DATASET_OR_ALGO_OR_CELL ...] [--root runs/experiments]
              [--metrics results/metrics]
              [--set KEY=VALUE ...] [--generate] [--generate-backend c|mjx]
              [--time-budget SECONDS [--stop-early] [--eval-reserve SECONDS]]
              [--dry-run] [--no-progress] [--group-datasets | --no-group-datasets]
              [--deferred-eval [--final-episodes N] [--one-sample]] [--detach]
    collect   [--root runs/experiments] [--metrics results/metrics] [--out DIR]
              [--wait SECONDS] [--lines 15] [--checkpoints] [--eval-checkpoints]
              [--max-checkpoint-mb MB]
    report    [--metrics results/metrics] [--long-metrics results/metrics_long]
              [--critic-sampler-metrics results/metrics_long_critic_sampler]
              [--out docs/RESULTS.md] [--figures docs/results]
              [--trajectories RUN_DIR ...] [--trajectory-episodes 10] [--readme README.md]

TABLE: locomotion | antmaze | table6 | ablations | samplers | all (`mjx_edp.experiments.tables`).
`--only` keeps the cells of the named datasets and algorithms, and any cell named as
DATASET__ALGO besides.
`run` trains / evaluates every cell not yet summarised, one after another, resuming an interrupted
run; `--dry-run` only prints what it would do, with each training program's wall time scaled
from a measured program under `--metrics` (`runner.estimate_program`). `--set` overrides any
RunConfig key for every cell (`--set train.chunk=500 --set algo.hidden=[64,64]`; values read as
the training CLI reads them), recorded in the summaries.
`--time-budget` ends a command with a wall-clock limit cleanly: no cell starts after it, and a
training run stops right after its next checkpoint, so the same command resumes there; with
`--stop-early` (run directories on a scratch disk that does not outlive the command) it stops
as soon as its projected end, from its pace over at least a tenth of its steps, passes the
budget (a pace measured after the evaluation's compile ahead has ended: beside it a training
on CPU runs at half its pace, `benchmarks/compile_overlap.py`). A stop waits for an evaluation
compile in flight (`--compile-ahead`). Exit status: 0 all done, 1 some cells not run (missing
data, a diverged run), 2 a bad argument, 3 stopped by the time budget (run it again).

`--group-datasets` trains the pending cells of one env and algorithm (the datasets of a row of the
table) in one compiled program, each in its own run directory (`runner` module doc); on by
default where JAX runs on an accelerator, off on CPU.

`--deferred-eval` trains with checkpoints only and then evaluates all of them in one batched
program; `--eval-reserve` keeps that many seconds of the time budget for it (no training
starts in them). The long-run protocol: `--episodes 10 --final-episodes 100` evaluates every
checkpoint with 10 episodes but the last 10 (the ones RAT averages) with 100, and `--one-sample`
evaluates each diffusion checkpoint once more with one sample (num_candidates=1, no EAS).
`--compile-ahead` (on by default where JAX has an accelerator) compiles those evaluation
programs while the runs train.

`--detach` starts the run in its own process session and returns at once; `collect` then says
which detached runs are still going, shows the end of their logs and, with `--out`, packs the
summaries (`metrics.tar.gz`), the logs and, with `--checkpoints`, each finished cell's last
checkpoint; with `--eval-checkpoints`, evaluation copies of the checkpoints RAT averages (only
what the policy reads to act: evaluation cells can run from them on another machine, training
cannot resume) (`mjx_edp.experiments.detach`). Its exit status is 4 while a run is still going.

`all` runs every table with each evaluation cell right after its training cell, while that
run's checkpoints are surely on the machine.

`report` writes docs/RESULTS.md and its figures from the summaries, and the long runs' table
between its markers in the README.md of the same tree (`--readme`). `report --trajectories
RUN_DIR` rolls out an ant-maze run's last checkpoint and draws its torso paths over the maze; a
table cell's run (its summary under `--metrics`) also gets its trajectory record written beside
the summary (`<cell>.trajectory.npz`, as `run` keeps one for every ant-maze cell), which later
reports draw from.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path

from mjx_edp.envs.spec import FAMILIES
from mjx_edp.experiments.tables import ALL, TABLES, PlanError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m mjx_edp.experiments", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run (or resume) a table's cells")
    r.add_argument("table", help=f"one of {[*TABLES, ALL]}")
    r.add_argument("--steps", type=int, default=None, help="default: the paper's (2M / 1M)")
    r.add_argument("--seeds", type=int, default=3)
    r.add_argument("--episodes", type=int, default=100)
    r.add_argument("--eval-every", type=int, default=10_000)
    r.add_argument("--only", nargs="+", default=[], metavar="DATASET_OR_ALGO_OR_CELL")
    r.add_argument("--root", default="runs/experiments")
    r.add_argument("--metrics", default="results/metrics")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides")
    r.add_argument("--generate", action="store_true", help="generate missing datasets")
    r.add_argument(
        "--generate-backend",
        choices=("c", "mjx"),
        default=None,
        help="their physics (implies --generate; default: the generator's, MJX on a GPU); c "
        "(MuJoCo C, the policy on the CPU) gives the samples docs/datasets.md measures",
    )
    r.add_argument("--dry-run", action="store_true")
    r.add_argument("--no-progress", action="store_true")
    r.add_argument(
        "--time-budget",
        type=float,
        default=None,
        metavar="SECONDS",
        help="start no cell after it; stop a training run at its next checkpoint past it",
    )
    r.add_argument(
        "--stop-early",
        action="store_true",
        help="stop a training run as soon as its projected end passes --time-budget (for run "
        "directories that do not outlive the command)",
    )
    r.add_argument(
        "--eval-reserve",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="with --deferred-eval: seconds of --time-budget kept for the evaluation after training",
    )
    r.add_argument(
        "--group-datasets",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="train the datasets of one env and algorithm in one program (default: on GPU)",
    )
    r.add_argument(
        "--deferred-eval",
        action="store_true",
        help="train with checkpoints only, then evaluate them all in one batched program "
        "(the same scores; fewer, larger programs, for a GPU)",
    )
    r.add_argument(
        "--final-episodes",
        type=int,
        default=None,
        metavar="N",
        help="with --deferred-eval: N episodes for each of the last 10 evaluations (RAT's window)",
    )
    r.add_argument(
        "--one-sample",
        action="store_true",
        help="with --deferred-eval: also evaluate diffusion checkpoints with num_candidates=1",
    )
    r.add_argument(
        "--compile-ahead",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="with --deferred-eval: compile the evaluation while training (default: on GPU)",
    )
    r.add_argument(
        "--detach",
        action="store_true",
        help="run in the background (own process session, output to <root>/jobs/); see collect",
    )
    c = sub.add_parser("collect", help="report detached runs and pack what they wrote")
    c.add_argument("--root", default="runs/experiments")
    c.add_argument("--metrics", default="results/metrics")
    c.add_argument("--out", default=None, metavar="DIR")
    c.add_argument("--wait", type=float, default=0.0, metavar="SECONDS")
    c.add_argument("--lines", type=int, default=15)
    c.add_argument("--checkpoints", action="store_true", help="also each cell's last checkpoint")
    c.add_argument(
        "--eval-checkpoints",
        action="store_true",
        help="also evaluation copies of each cell's checkpoints RAT averages (what act reads)",
    )
    c.add_argument("--max-checkpoint-mb", type=float, default=None, metavar="MB")
    g = sub.add_parser("report", help="write docs/RESULTS.md from the summaries")
    g.add_argument("--metrics", default="results/metrics")
    g.add_argument("--long-metrics", default="results/metrics_long", metavar="DIR")
    g.add_argument(
        "--critic-sampler-metrics",
        default="results/metrics_long_critic_sampler",
        metavar="DIR",
        help="long EDP-TD3 cells trained with another sampler for the critic's a'",
    )
    g.add_argument("--out", default="docs/RESULTS.md")
    g.add_argument("--figures", default="docs/results")
    g.add_argument("--datasets-md", default="docs/datasets.md")
    g.add_argument(
        "--readme",
        default=None,
        help="rewrite the long-runs table between its markers in this file (where it has them); "
        "default: the README.md of the tree --out is in (README.md for docs/RESULTS.md)",
    )
    g.add_argument("--trajectories", nargs="+", default=[], metavar="RUN_DIR")
    g.add_argument("--trajectory-episodes", type=int, default=10)
    return p


def _settings(args):
    from mjx_edp.experiments.runner import ExperimentError, Settings
    from mjx_edp.run.config import parse_override

    overrides = []
    for item in args.overrides:
        if "=" not in item:
            raise ExperimentError(f"--set {item!r}: expected KEY=VALUE")
        overrides.append(parse_override(item))  # the training CLI's value grammar
    for name in ("steps", "seeds", "episodes", "eval_every", "final_episodes"):
        v = getattr(args, name)
        if v is not None and v <= 0:
            raise ExperimentError(f"--{name.replace('_', '-')}={v}: must be positive")
    return Settings(
        steps=args.steps,
        seeds=args.seeds,
        episodes=args.episodes,
        eval_every=args.eval_every,
        root=args.root,
        metrics=args.metrics,
        overrides=tuple(overrides),
        generate=args.generate or args.generate_backend is not None,
        generate_backend=args.generate_backend,
        progress=not args.no_progress,
        time_budget=args.time_budget,
        stop_early=args.stop_early,
        eval_reserve=args.eval_reserve,
        final_episodes=args.final_episodes,
        one_sample=args.one_sample,
        group_datasets=args.group_datasets,
        deferred_eval=args.deferred_eval,
        compile_ahead=args.compile_ahead,
    )


def cmd_run(args) -> int:
    from mjx_edp.experiments import runner
    from mjx_edp.experiments.tables import select

    cells = select(args.table, args.only)
    settings = _settings(args)
    if args.detach and not args.dry_run:
        from mjx_edp.experiments import detach

        argv = [a for a in args.argv if a != "--detach"]
        job = detach.start(argv, args.root)
        print(
            f"started job {job['job']} (pid {job['pid']}), log {job['log']}; see it with: "
            f"python -m mjx_edp.experiments collect --root {args.root} --metrics {args.metrics}"
        )
        return 0
    if args.dry_run:
        print(runner.describe_plan(runner.plan(cells, settings), settings))
        return 0
    report = runner.run(cells, settings)
    if report.stopped:
        return 3
    return 1 if report.failed else 0


def cmd_report(args) -> int:
    from mjx_edp.experiments import figures, report

    sums = report.load_summaries(args.metrics)
    out = Path(args.out)
    fig_dir = Path(args.figures)
    # The committed records first, so a run directory named on the command line is drawn last
    # and wins for its maze dataset.
    for record in figures.committed_trajectories(args.metrics).values():
        print(f"wrote {figures.plot_trajectory_record(record, fig_dir)}")
    for record in figures.committed_trajectories(args.long_metrics).values():
        print(f"wrote {figures.plot_trajectory_record(record, fig_dir, figures.LONG_SUFFIX)}")
    for run_dir in args.trajectories:
        png, kept = figures.trajectories(
            run_dir, fig_dir, args.trajectory_episodes, metrics_root=args.metrics
        )
        print(f"wrote {png}")
        if kept is None:
            print(f"  {run_dir}: no table cell summary of this run; no trajectory record kept")
        else:
            print(f"wrote {kept} (the record the report draws from)")

    def curves(summaries, suffix: str) -> dict[str, str]:
        """{family: the learning-curve figure's path relative to the report} where drawn."""
        made = {}
        for family in FAMILIES:
            path = figures.learning_curves(
                summaries.get(family, {}), family, fig_dir / f"learning_curves_{family}{suffix}.png"
            )
            if path is not None:
                made[family] = os.path.relpath(path, out.parent)
        return made

    made = curves(sums, "")
    trajs, long_trajs = (
        [os.path.relpath(p, out.parent) for p in paths]
        for paths in figures.trajectory_figures(fig_dir)
    )
    behaviour = report.behaviour_scores(sums, args.datasets_md)
    documented = report.documented_datasets(args.datasets_md)
    long = report.load_summaries(args.long_metrics)
    long_curves = curves(long, figures.LONG_SUFFIX)
    critic = report.load_summaries(args.critic_sampler_metrics)
    text = report.render(
        sums, behaviour, made, trajs, documented, long, long_curves, long_trajs, critic
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"wrote {out}")
    # the README beside the report's docs/, so that a report written elsewhere leaves ours alone
    readme = Path(args.readme) if args.readme else out.resolve().parent.parent / "README.md"
    if readme.is_file():
        old = readme.read_text()
        new = report.with_readme_table(old, report.readme_long_table(long, behaviour))
        if new not in (None, old):
            readme.write_text(new)
            print(f"wrote {readme} (its long-runs table)")
    return 0


def cmd_collect(args) -> int:
    from mjx_edp.experiments import detach

    return detach.collect(
        args.root,
        args.metrics,
        args.out,
        lines=args.lines,
        wait=args.wait,
        checkpoints=args.checkpoints,
        max_mb=args.max_checkpoint_mb,
        eval_checkpoints=args.eval_checkpoints,
    )


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    args.argv = argv
    logging.basicConfig(
        level=logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
    )
    for noisy in ("absl", "jax", "orbax"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
    # orbax warns twice at every read-only checkpoint manager the evaluation opens
    logging.getLogger("absl").addFilter(
        lambda r: "read_only=True" not in r.getMessage() and "read only" not in r.getMessage()
    )
    from mjx_edp.data.errors import DatasetError
    from mjx_edp.experiments.runner import ExperimentError
    from mjx_edp.run.checkpoint import CheckpointError
    from mjx_edp.run.config import ConfigError

    try:
        commands = {"run": cmd_run, "collect": cmd_collect, "report": cmd_report}
        return commands[args.command](args)
    except (PlanError, ExperimentError, ConfigError, CheckpointError, DatasetError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
