"""What an ant-maze run's critic has learned about the maze: its values over the map, beside the
behaviour data's own discounted returns. A diagnostic for a policy that stalls somewhere.

    python scripts/antmaze_value_map.py runs/antmaze-umaze__edp_iql [--step 100000] \
        [--seed-index 0] [--rows 200000] [--bin 2.0] [--png value_map.png] [--out map.json]

For `--rows` dataset transitions it bins the torso position (x, y) into `--bin`-metre squares and
reports per bin, as one JSON object (`bins`: x, y, count and these means):
- `v`: IQL's V(s) (EDP-IQL runs only);
- `q`: min(Q1, Q2)(s, a_data) of the critics;
- `mc`: the data's discounted return-to-go under the run's reward transform (the authors'
  ant-maze rewards, `agents.config.reward_transform`: IQL r - 1, TD3 / CRR (r - 0.5) * 4) and
  discount, summed to the episode's terminal (the goal) or its timeout. An episode cut by its
  timeout is not continued, so far from the goal `mc` is a lower value than a longer episode
  would give; IQL's V (expectile 0.9) should lie at or above it.
- `flipped`: the share of rows whose torso is upside down (their z axis points down).
A value that barely changes along a corridor gives the policy no direction there. `--png` draws
the bins' V (or Q) over the maze's walls.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import numpy as np

from mjx_edp.agents import edp
from mjx_edp.agents.updates import transform_reward
from mjx_edp.data import registry
from mjx_edp.envs.ant_maze import upside_down
from mjx_edp.eval import batch


def returns_to_go(rewards: np.ndarray, ends: np.ndarray, discount: float) -> np.ndarray:
    """Discounted sum of `rewards` from each row to the end of its segment (rows where `ends` is
    set close one: a terminal or a timeout), computed backwards."""
    out = np.zeros(len(rewards), np.float64)
    acc = 0.0
    for i in range(len(rewards) - 1, -1, -1):
        if ends[i]:
            acc = 0.0
        acc = rewards[i] + discount * acc
        out[i] = acc
    return out


def value_map(run_dir: str, step: int | None, seed_index: int, rows: int, size: float) -> dict:
    run = batch.load_run(run_dir, "last" if step is None else [step])
    state = jax.tree.map(lambda x: x[0, seed_index], run.states)
    if not isinstance(state, edp.EDPState):
        raise SystemExit(f"error: {run_dir} is a {run.config.algo.name} run; this looks at EDP")
    cfg = run.config
    if cfg.env.name != "ant_maze":
        raise SystemExit(f"error: {run_dir} is a {cfg.env.name} run, not an ant-maze one")
    data = registry.load_flat(cfg.dataset).data
    n = len(data.rewards)
    reward = np.asarray(
        transform_reward(np.asarray(data.rewards, np.float64), state.config.reward_transform)
    )
    mc = returns_to_go(reward, data.terminals | data.timeouts, state.config.discount)
    pick = np.sort(np.random.default_rng(0).choice(n, min(rows, n), replace=False))
    obs = np.asarray(data.observations[pick], np.float32)
    act = np.asarray(data.actions[pick], np.float32)
    _, critic, value_net = edp._nets(state.config, state.act_dim)
    q = np.asarray(jax.jit(lambda o, a: critic(state.critic, o, a).min(0))(obs, act))
    v = None
    if state.config.algo == "iql":
        v = np.asarray(jax.jit(lambda o: value_net.apply(state.value, o)[..., 0])(obs))
    flipped = upside_down(obs)
    ix = np.floor(obs[:, 0] / size + 0.5).astype(int)
    iy = np.floor(obs[:, 1] / size + 0.5).astype(int)
    bins = []
    for bx, by in sorted(
        set(zip(ix.tolist(), iy.tolist(), strict=True)), key=lambda t: (t[1], t[0])
    ):
        m = (ix == bx) & (iy == by)
        row = {"x": bx * size, "y": by * size, "count": int(m.sum())}
        row |= {"q": float(q[m].mean()), "mc": float(mc[pick][m].mean())}
        if v is not None:
            row["v"] = float(v[m].mean())
        row["flipped"] = float(flipped[m].mean())
        bins.append(row)
    return {
        "run_dir": str(run.run_dir),
        "step": int(run.steps[0]),
        "seed_index": seed_index,
        "dataset": cfg.dataset,
        "maze": cfg.maze,
        "algo": cfg.algo.name,
        "rows": int(len(pick)),
        "bin": size,
        "reward_transform": state.config.reward_transform,
        "discount": state.config.discount,
        "upright": {
            "v" if v is not None else "q": float((v if v is not None else q)[~flipped].mean())
        },
        "flipped": {
            "v" if v is not None else "q": float((v if v is not None else q)[flipped].mean())
        },
        "bins": bins,
    }


def draw(result: dict, path: str, min_count: int = 50) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from mjx_edp.envs import mazes

    maze = mazes.get_maze(result["maze"])
    key = "v" if "v" in result["bins"][0] else "q"
    fig, ax = plt.subplots(figsize=(1.5 + 0.8 * maze.shape[1], 1.0 + 0.8 * maze.shape[0]))
    for r, c in maze.wall_cells():
        x, y = mazes.cell_to_xy((r, c))
        ax.add_patch(Rectangle((x - 2, y - 2), 4, 4, color="0.35"))
    size = result["bin"]
    shown = [b for b in result["bins"] if b["count"] >= min_count]
    vals = np.array([b[key] for b in shown])
    cmap = matplotlib.colormaps["viridis"]
    norm = matplotlib.colors.Normalize(vals.min(), vals.max())
    for b in shown:
        ax.add_patch(
            Rectangle((b["x"] - size / 2, b["y"] - size / 2), size, size, color=cmap(norm(b[key])))
        )
        ax.text(b["x"], b["y"], f"{b[key]:.0f}", ha="center", va="center", fontsize=6, color="w")
    ax.autoscale_view()
    ax.set_aspect("equal")
    fig.colorbar(matplotlib.cm.ScalarMappable(norm, cmap), ax=ax, label=f"mean {key.upper()}")
    title = f"{result['dataset']} {result['algo']} step {result['step']}: mean {key.upper()}"
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir")
    ap.add_argument("--step", type=int, default=None, help="checkpoint step (default: the last)")
    ap.add_argument("--seed-index", type=int, default=0)
    ap.add_argument("--rows", type=int, default=200_000)
    ap.add_argument("--bin", type=float, default=2.0, help="bin side in metres")
    ap.add_argument("--png", default=None)
    ap.add_argument("--out", default=None, help="write the JSON here instead of to stdout")
    args = ap.parse_args()
    result = value_map(args.run_dir, args.step, args.seed_index, args.rows, args.bin)
    if args.png:
        draw(result, args.png)
    text = json.dumps(result, indent=1)
    if args.out:
        Path(args.out).write_text(text + "\n")
    else:
        print(text)


if __name__ == "__main__":
    main()
