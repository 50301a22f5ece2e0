"""The report's pictures: learning curves per task family (from the summaries) and ant-maze
trajectories of one checkpoint per maze (this one evaluates: it needs the run directory)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mjx_edp.experiments.tables import ALGO_LABELS, ANTMAZE_DATASETS, LOCOMOTION_DATASETS


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _rank(algo: str) -> int:
    order = list(ALGO_LABELS)
    return order.index(algo) if algo in order else len(order)


def learning_curves(table: dict[str, dict], family: str, path: str | Path) -> Path | None:
    """One panel per dataset, one line per algorithm (mean over seeds, ±std band), from the
    training summaries of a family's table; None when it has none."""
    datasets = LOCOMOTION_DATASETS if family == "locomotion" else ANTMAZE_DATASETS
    got = [d for d in datasets if any(s["dataset"] == d for s in table.values())]
    if not got:
        return None
    plt = _pyplot()
    cols = 3
    rows = -(-len(got) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.9 * rows), squeeze=False)
    for ax, d in zip(axes.flat, got, strict=False):
        for s in sorted(table.values(), key=lambda s: _rank(s["algo"])):
            if s["dataset"] != d or not s.get("eval_steps"):
                continue
            h = np.asarray(s["eval_per_seed"], np.float64)
            mean, std = h.mean(1), h.std(1)
            color = f"C{_rank(s['algo'])}"  # one colour per algorithm in every panel
            label = ALGO_LABELS.get(s["algo"], s["algo"])
            ax.plot(s["eval_steps"], mean, lw=1.2, color=color, label=label)
            ax.fill_between(s["eval_steps"], mean - std, mean + std, color=color, alpha=0.2)
        ax.set_title(d, fontsize=9)
        ax.set_xlabel("gradient steps", fontsize=8)
        ax.set_ylabel("normalized score", fontsize=8)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(got) :]:
        ax.axis("off")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def trajectories(run_dir: str | Path, out_dir: str | Path, episodes: int = 10) -> Path:
    """Roll out seed 0 of a run's last checkpoint (its training sampler) for `episodes`
    episodes and draw the torso paths over the maze: `trajectories_<dataset>.png`."""
    import jax

    from mjx_edp.envs import mazes
    from mjx_edp.envs.plotting import plot_trajectories
    from mjx_edp.eval import batch
    from mjx_edp.train.config import ConfigError

    run = batch.load_run(run_dir, "last")
    if run.config.env.name != "ant_maze":
        raise ConfigError(
            f"{run_dir}: trajectories are for ant-maze runs, not {run.config.env.name}"
        )
    backend = "c" if jax.default_backend() == "cpu" else "mjx"
    res, _ = batch.evaluate_runs([run], episodes, None, backend, record_xy=True)
    r = res[0]
    out = Path(out_dir) / f"trajectories_{run.config.dataset}.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    plot_trajectories(
        mazes.get_maze(run.config.maze),
        r["xy"][-1, 0],
        r["goal"][-1, 0] if "goal" in r else None,
        str(out),
        title=f"{run.config.dataset} {run.config.algo.name} step {run.steps[-1]} (seed 0)",
        success=r["success"][-1, 0] if "success" in r else None,
    )
    return out
