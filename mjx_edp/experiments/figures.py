"""The report's pictures: learning curves per task family (from the summaries) and ant-maze
trajectories of one checkpoint per maze, either from a committed trajectory record (the
runner's deferred evaluation keeps a few episodes of each ant-maze run's last checkpoint next
to its summary: `<cell>.trajectory.npz`) or by evaluating a run directory."""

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
    """One panel per dataset, one line per algorithm (mean over seeds, ±std band; dashed: the
    same checkpoints with one sample, where the summary has them), from the training summaries of
    a family's table; None when it has none."""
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
            one = s.get("one_sample")
            if one:  # the same checkpoints with one sample (no EAS): dashed
                o = np.asarray(one["eval_per_seed"], np.float64).mean(1)
                ax.plot(
                    one["eval_steps"], o, lw=1.0, ls="--", color=color, label=f"{label}, 1 sample"
                )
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


# Episodes a trajectory record keeps, and its time stride: ~20 KB a cell in the repository.
RECORD_EPISODES = 10
RECORD_STRIDE = 2
# Which run of a maze the report draws: the paper's most stable ant-maze method first.
TRAJECTORY_ALGOS = ("edp_iql", "edp_td3", "edp_crr", "diffusion_bc")


def trajectory_record(
    res: dict,
    dataset: str,
    algo: str,
    maze: str,
    episodes: int = RECORD_EPISODES,
    stride: int = RECORD_STRIDE,
) -> dict[str, np.ndarray]:
    """The first `episodes` episodes of seed 0 at the last checkpoint of one run's evaluation
    result (`eval.batch.evaluate_runs(..., record_xy=True)`), every `stride`-th position in
    float16 (a picture, not a measurement)."""
    last = int(np.argmax(res["steps"]))
    return {
        "xy": np.asarray(res["xy"][last, 0, :episodes, ::stride], np.float16),
        "goal": np.asarray(res["goal"][last, 0, :episodes], np.float32),
        "success": np.asarray(res["success"][last, 0, :episodes], bool),
        **(
            {"flipped": np.asarray(res["flipped"][last, 0, :episodes], bool)}
            if "flipped" in res
            else {}
        ),
        "step": np.asarray(res["steps"][last], np.int64),
        "dataset": np.asarray(dataset),
        "algo": np.asarray(algo),
        "maze": np.asarray(maze),
    }


def trajectory_path(summary_path: str | Path) -> Path:
    """Where a cell's trajectory record lives: beside its summary."""
    p = Path(summary_path)
    return p.with_name(p.stem + ".trajectory.npz")


def write_trajectory(path: str | Path, record: dict[str, np.ndarray]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **record)
    tmp.replace(path)  # a kill never leaves half a file under the real name
    return path


LONG_SUFFIX = "_long"  # figures of the long runs (`results/metrics_long`): `<name>_long.png`


def plot_trajectory_record(path: str | Path, out_dir: str | Path, suffix: str = "") -> Path:
    """Draw a trajectory record file over its maze: `trajectories_<dataset><suffix>.png` in
    `out_dir`."""
    with np.load(path) as f:
        return draw_trajectories({k: f[k] for k in f.files}, out_dir, suffix)


def trajectory_figures(fig_dir: str | Path) -> tuple[list[Path], list[Path]]:
    """The trajectory figures in `fig_dir`: (the tables' runs', the long runs')."""
    found = sorted(Path(fig_dir).glob("trajectories_*.png"))
    long = [p for p in found if p.stem.endswith(LONG_SUFFIX)]
    return [p for p in found if p not in long], long


def draw_trajectories(r: dict[str, np.ndarray], out_dir: str | Path, suffix: str = "") -> Path:
    """Draw a trajectory record (`trajectory_record`) over its maze."""
    from mjx_edp.envs import mazes
    from mjx_edp.envs.plotting import plot_trajectories

    dataset, algo = str(r["dataset"]), str(r["algo"])
    out = Path(out_dir) / f"trajectories_{dataset}{suffix}.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    plot_trajectories(
        mazes.get_maze(str(r["maze"])),
        r["xy"].astype(np.float32),
        r["goal"],
        str(out),
        # two lines: one did not fit the umaze figure's width
        title=f"{dataset} {ALGO_LABELS.get(algo, algo)}\nstep {int(r['step'])}, seed 0",
        success=r["success"],
        flipped=r["flipped"] if "flipped" in r else None,  # records from before flips counted
    )
    return out


def committed_trajectories(metrics_root: str | Path) -> dict[str, Path]:
    """{dataset: trajectory record} for each maze dataset with one under
    `metrics_root/antmaze`, the first algorithm of `TRAJECTORY_ALGOS` that has one."""
    root = Path(metrics_root) / "antmaze"
    out = {}
    for d in ANTMAZE_DATASETS:
        for algo in TRAJECTORY_ALGOS:
            p = root / f"{d}__{algo}.trajectory.npz"
            if p.is_file():
                out[d] = p
                break
    return out


def summary_of_run(metrics_root: str | Path, run_dir: str | Path) -> Path | None:
    """The table cell summary under `metrics_root/antmaze` that a run directory produced, or None:
    the runner names a cell's run directory by its key, and the summary's last step and per-seed
    scores must agree with the run's checkpoint (a deferred evaluation's scores are in the
    summary only, so only the steps the checkpoint has are compared)."""
    import json

    from mjx_edp.experiments import summary as sm

    run_dir = Path(run_dir).resolve()
    path = Path(metrics_root) / "antmaze" / f"{run_dir.name}.json"
    if not path.is_file():
        return None
    summ = json.loads(path.read_text())
    steps, history, _, last = sm.recorded_evals(run_dir)
    known = dict(zip(summ.get("eval_steps", []), summ.get("eval_per_seed", []), strict=False))
    same = last == summ.get("steps") and all(
        x in known and np.allclose(known[x], row) for x, row in zip(steps, history, strict=True)
    )
    return path if same else None


def trajectories(
    run_dir: str | Path,
    out_dir: str | Path,
    episodes: int = 10,
    metrics_root: str | Path | None = None,
) -> tuple[Path, Path | None]:
    """Roll out seed 0 of a run's last checkpoint (its training sampler) for `episodes`
    episodes and draw the torso paths over the maze: `trajectories_<dataset>.png`. With
    `metrics_root`, a table cell's run (`summary_of_run`) also gets its trajectory record
    written beside its summary, so that `report` redraws the picture from committed files.
    (png, record path or None)."""
    import jax

    from mjx_edp.eval import batch
    from mjx_edp.run.config import ConfigError

    run = batch.load_run(run_dir, "last")
    cfg = run.config
    if not cfg.env_spec.has_maze:
        raise ConfigError(f"{run_dir}: trajectories are for ant-maze runs, not {cfg.env.name}")
    backend = "c" if jax.default_backend() == "cpu" else "mjx"
    res, _ = batch.evaluate_runs([run], episodes, None, backend, record_xy=True)
    record = trajectory_record(res[0], cfg.dataset, cfg.algo.name, cfg.maze, episodes, stride=1)
    kept = None
    summary = None if metrics_root is None else summary_of_run(metrics_root, run_dir)
    if summary is not None:
        small = trajectory_record(res[0], cfg.dataset, cfg.algo.name, cfg.maze)
        kept = write_trajectory(trajectory_path(summary), small)
    return draw_trajectories(record, out_dir), kept
