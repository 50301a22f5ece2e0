"""How often an ant-maze dataset's behaviour episodes succeed, against the goal its rewards were
relabelled to and against goals drawn as the evaluation draws them.

    python scripts/antmaze_data_success.py antmaze-umaze [--draws 20] [--out success.json]

The generated datasets' rewards are relabelled against the evaluation cell's centre (radius 0.5,
`mjx_edp.data.generate`), while each evaluation episode draws a new goal, centre + U(0,
goal_noise) per axis (D4RL's antmaze-v2 goals, `envs.ant_maze`). Per behaviour episode (the timeouts split the
1000-step collection episodes) this reports, as one JSON object, the share that comes within the
reward radius of
- `relabel_goal`: the centre (what `docs/datasets.md`'s success column counts), and
- `eval_goals`: `--draws` goals per episode from the evaluation's distribution,
each within the evaluation's episode length (700 steps on umaze, 1000 otherwise) and within the
whole episode; and `flipped`, the share whose torso turned upside down (z axis pointing down:
the ant cannot right itself), before either end.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from mjx_edp.data import registry
from mjx_edp.envs import mazes
from mjx_edp.envs.ant_maze import AntMazeConfig, upside_down


def _hits(xy: np.ndarray, goals: np.ndarray, radius: float) -> np.ndarray:
    """(goals,) first step index within `radius` of each goal, or -1."""
    near = np.linalg.norm(xy[None] - goals[:, None], axis=-1) <= radius
    return np.where(near.any(1), near.argmax(1), -1)


def data_success(dataset: str, draws: int, seed: int = 0) -> dict:
    loaded = registry.load_flat(dataset)
    data = loaded.data
    if loaded.env != "ant_maze":
        raise SystemExit(f"error: {dataset} is a {loaded.env} dataset, not an ant-maze one")
    maze = loaded.maze
    if maze not in mazes.MAZE_NAMES:
        raise SystemExit(f"error: {dataset}: cannot tell its maze (metadata/maze: {maze!r})")
    cfg = AntMazeConfig(maze=maze)
    horizon = cfg.episode_length or (700 if maze == "umaze" else 1000)
    centre = mazes.cell_to_xy(mazes.get_maze(maze).goal_cell)
    next_xy = np.asarray(data.next_observations[:, :2], np.float64)
    down = upside_down(data.next_observations)
    ends = np.flatnonzero(data.timeouts)
    starts = np.r_[0, ends[:-1] + 1]
    rng = np.random.default_rng(seed)
    relabel, evals, flips = [], [], []
    for s, e in zip(starts, ends, strict=True):
        xy = next_xy[s : e + 1]
        flips.append(int(down[s : e + 1].argmax()) if down[s : e + 1].any() else -1)
        relabel.append(_hits(xy, centre[None], cfg.reward_radius)[0])
        goals = centre + rng.uniform(0.0, cfg.goal_noise, (draws, 2))
        evals.append(_hits(xy, goals, cfg.reward_radius))
    relabel, evals, flips = np.asarray(relabel), np.stack(evals), np.asarray(flips)

    def share(first: np.ndarray) -> dict:
        hit = first >= 0
        return {
            f"within_{horizon}": round(100.0 * float((hit & (first < horizon)).mean()), 1),
            "within_episode": round(100.0 * float(hit.mean()), 1),
        }

    return {
        "dataset": dataset,
        "maze": maze,
        "episodes": len(ends),
        "episode_steps": int(np.median(ends - starts + 1)),
        "reward_radius": cfg.reward_radius,
        "goal_noise": cfg.goal_noise,
        "eval_horizon": horizon,
        "draws": draws,
        "relabel_goal": {"xy": centre.tolist(), **share(relabel)},
        "eval_goals": share(evals),
        "flipped": share(flips),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset", help="an ant-maze dataset name or HDF5 path")
    ap.add_argument("--draws", type=int, default=20, help="evaluation goals per episode")
    ap.add_argument("--out", default=None, help="write the JSON here instead of to stdout")
    args = ap.parse_args()
    text = json.dumps(data_success(args.dataset, args.draws), indent=1)
    if args.out:
        Path(args.out).write_text(text + "\n")
    else:
        print(text)


if __name__ == "__main__":
    main()
