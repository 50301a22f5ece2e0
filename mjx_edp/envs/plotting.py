"""Top-down ant-maze pictures: the map, start and goal, and (x, y) trajectories."""

from __future__ import annotations

import numpy as np

from mjx_edp.envs import mazes


def plot_trajectories(
    maze: mazes.Maze,
    xy: np.ndarray,
    goals: np.ndarray | None,
    path: str,
    title: str = "",
    success: np.ndarray | None = None,
    flipped: np.ndarray | None = None,
) -> str:
    """xy: (episodes, T, 2) torso positions; goals: (episodes, 2). Writes a PNG to `path`.
    Failed episodes (`success` False) are dotted; those whose ant flipped onto its back
    (`flipped`) end in a triangle instead of a dot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    n_rows, n_cols = maze.shape
    fig, ax = plt.subplots(figsize=(1.0 + 0.6 * n_cols, 1.0 + 0.6 * n_rows))
    for r, c in maze.wall_cells():
        x, y = mazes.cell_to_xy((r, c))
        ax.add_patch(Rectangle((x - 2, y - 2), 4, 4, color="0.35"))
    colors = matplotlib.colormaps["viridis"](np.linspace(0, 1, max(len(xy), 1)))
    for i, traj in enumerate(xy):
        style = "-" if success is None or success[i] else ":"
        ax.plot(traj[:, 0], traj[:, 1], style, color=colors[i], lw=0.8, alpha=0.8)
        down = flipped is not None and bool(flipped[i])
        ax.plot(
            traj[-1, 0], traj[-1, 1], "v" if down else "o", color=colors[i], ms=5 if down else 2
        )
    if flipped is not None and np.any(flipped):
        ax.plot([], [], "v", color="0.3", ms=5, ls="none", label="flipped (on its back)")
    start = mazes.cell_to_xy(maze.reset_cell)
    ax.plot(*start, "s", color="tab:blue", ms=8, label="start (R)")
    goal = mazes.cell_to_xy(maze.goal_cell)
    ax.plot(*goal, "*", color="tab:red", ms=14, label="goal cell (G)")
    if goals is not None and len(goals):
        ax.scatter(
            goals[:, 0], goals[:, 1], marker="x", color="tab:red", s=12, label="episode goals"
        )
    ax.set_xlim(-6, 4 * n_cols - 6)
    ax.set_ylim(-6, 4 * n_rows - 6)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=7)
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
