"""Why an ant-maze policy's evaluation episodes fail: each episode classified by how it ended.

    python scripts/antmaze_failures.py runs/antmaze-umaze__edp_iql [--step 100000] \
        [--seed-index 0] [--episodes 60] [--key 1] [--num-candidates 1] [--out f.json]

Rolls out `--episodes` evaluation episodes (the run's env and evaluation sampler, MuJoCo C
physics; `--num-candidates` overrides its EAS candidate count, 1 being one diffusion sample
without EAS) of one seed's checkpoint, keeping the torso's orientation that the table's evaluation
does not, and sorts every episode into the first of
- `success`: came within the reward radius of its goal;
- `flipped`: the torso turned upside down (its z axis pointing down) - the ant cannot right itself;
- `near_relabel_goal`: ended within 1 m of the goal cell's centre, the point the dataset's rewards
  were relabelled against (`scripts/antmaze_data_success.py`), but not at its own noisy goal;
- `stuck`: any other time-out; their final positions are listed (walls' corners, corridors).
Also the flips' positions and times.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mjx_edp.envs import mazes
from mjx_edp.envs.ant_maze import upside_down
from mjx_edp.eval import batch
from mjx_edp.run.config import ConfigError
from mjx_edp.run.setup import build_env

NEAR = 1.0  # metres from the relabel goal that count as "got there"


def rollout(
    run_dir: str,
    step: int | None,
    seed_index: int,
    episodes: int,
    key: int,
    num_candidates: int | None = None,
):
    run = batch.load_run(run_dir, "last" if step is None else [step])
    if run.config.env.name != "ant_maze":
        raise SystemExit(f"error: {run_dir} is a {run.config.env.name} run, not an ant-maze one")
    if num_candidates is not None:
        try:  # as `mjx_edp.eval sampling.num_candidates=`
            run = batch.with_sampling(run, {"num_candidates": num_candidates})
        except ConfigError as e:
            raise SystemExit(f"error: {e}") from None
    cfg, agent, sampling = run.config, run.spec.agent, run.spec.sampling
    env = build_env(cfg, backend="c")
    state = jax.tree.map(lambda x: x[0, seed_index], run.states)
    reset, step_fn = jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))
    act = jax.jit(lambda s, o, k: agent.act(s, o, k, sampling))
    s = reset(jax.random.split(jax.random.PRNGKey(key), episodes))
    goals = np.asarray(s.info["goal"])
    k_act = jax.random.fold_in(jax.random.PRNGKey(key), 1)
    alive = np.ones(episodes, bool)
    success = np.zeros(episodes, bool)
    end_obs = np.array(s.obs, np.float32)
    flip_t = -np.ones(episodes, int)
    flip_xy = np.zeros((episodes, 2))
    for t in range(int(env.episode_length)):
        a = act(state, s.obs, jax.random.fold_in(k_act, t))
        s = step_fn(s, jnp.clip(a, -1.0, 1.0))
        obs = np.asarray(s.obs)
        down = upside_down(obs) & alive & (flip_t < 0)
        flip_t[down], flip_xy[down] = t, obs[down, :2]
        end_obs[alive] = obs[alive]
        success |= alive & (np.asarray(s.reward) > 0)
        alive &= ~(np.asarray(s.done) > 0)
        if not alive.any():
            break
    return run, sampling, goals, success, end_obs, flip_t, flip_xy


def classify(success, end_xy, flip_t, relabel_goal) -> np.ndarray:
    """Per episode: success, flipped, near_relabel_goal or stuck (the first that applies)."""
    near = np.linalg.norm(end_xy - relabel_goal, axis=-1) <= NEAR
    return np.where(
        success,
        "success",
        np.where(flip_t >= 0, "flipped", np.where(near, "near_relabel_goal", "stuck")),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir")
    ap.add_argument("--step", type=int, default=None, help="checkpoint step (default: the last)")
    ap.add_argument("--seed-index", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=60)
    ap.add_argument("--key", type=int, default=1, help="PRNG key of the episodes and sampler")
    ap.add_argument(
        "--num-candidates", type=int, default=None, help="EAS candidates (default: the run's)"
    )
    ap.add_argument("--out", default=None, help="write the JSON here instead of to stdout")
    args = ap.parse_args()
    run, sampling, goals, success, end_obs, flip_t, flip_xy = rollout(
        args.run_dir, args.step, args.seed_index, args.episodes, args.key, args.num_candidates
    )
    relabel_goal = mazes.cell_to_xy(mazes.get_maze(run.config.maze).goal_cell)
    kinds = classify(success, end_obs[:, :2], flip_t, relabel_goal)
    n = len(kinds)
    share = {k: round(100.0 * float((kinds == k).mean()), 1) for k in
             ("success", "flipped", "near_relabel_goal", "stuck")}  # fmt: skip
    flipped = flip_t >= 0
    result = {
        "run_dir": str(run.run_dir),
        "step": int(run.steps[0]),
        "seed_index": args.seed_index,
        "episodes": n,
        "key": args.key,
        "sampling": dataclasses.asdict(sampling) if sampling is not None else None,
        "relabel_goal": relabel_goal.tolist(),
        "percent": share,
        "flipped_any": round(100.0 * float(flipped.mean()), 1),
        "flips": [
            {"t": int(t), "xy": np.round(xy, 2).tolist()}
            for t, xy in zip(flip_t[flipped], flip_xy[flipped], strict=True)
        ],  # fmt: skip
        "stuck_final_xy": np.round(end_obs[kinds == "stuck", :2], 1).tolist(),
        "near_goal_offsets": np.round(
            goals[kinds == "near_relabel_goal"] - relabel_goal, 2
        ).tolist(),
    }
    text = json.dumps(result, indent=1)
    if args.out:
        Path(args.out).write_text(text + "\n")
    else:
        print(text)


if __name__ == "__main__":
    main()
