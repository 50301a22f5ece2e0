"""How often the controller + waypoint planner reaches the evaluation goal (target >= 80%).

    python -m mjx_edp.data.generate.antmaze_success large [--episodes 200] [--no-noise]

Runs the evaluation task of the maze (`make("ant_maze", maze=...)`: start at the reset cell, the
noisy evaluation goal, the episode ends at the goal or after 700 / 1000 steps) with the policy
that collects the datasets (planner -> controller, sampled actions, + 0.2 N(0, 1) action noise;
`--no-noise` drops the extra noise), one episode per lane in one compiled fixed-length scan, and
prints the fraction of episodes that reached the goal. `--start multi` starts from random cells.
`--record` writes the rate into the controller's sidecar (when training skipped the measurement,
e.g. a GPU run that leaves it to the CPU: `train_antmaze --success-mazes` with no maze).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mjx_edp.data.generate import antmaze, policy


def measure(
    maze: str,
    params,
    *,
    episodes: int = 200,
    backend: str | None = None,
    seed: int = 0,
    noise: float = antmaze.ACTION_NOISE,
    start_mode: str = "fixed",
) -> float:
    from mjx_edp import envs
    from mjx_edp.data.generate import default_backend

    env = envs.make(
        "ant_maze", maze=maze, backend=backend or default_backend(), start_mode=start_mode
    )
    planner = antmaze.Planner.for_maze(maze)
    act = antmaze.make_collection_policy(planner, policy.sample_action, noise=noise)
    length = env.episode_length

    @jax.jit
    def run(params, key):
        k_reset, k_act = jax.random.split(key)
        state = jax.vmap(env.reset)(jax.random.split(k_reset, episodes))
        keys = jax.random.split(k_act, episodes)

        def body(carry, _):
            state, reached, alive, keys = carry
            split = jax.vmap(jax.random.split)(keys)
            keys, k = split[:, 0], split[:, 1]
            a = jax.vmap(lambda o, g, kk: act(params, (o, g), kk))(state.obs, state.info["goal"], k)
            state = jax.vmap(env.step)(state, a)
            reached = reached | (alive & (state.reward > 0))
            alive = alive & (state.done == 0) & (state.truncation == 0)
            return (state, reached, alive, keys), None

        init = (state, jnp.zeros(episodes, bool), jnp.ones(episodes, bool), keys)
        (_, reached, _, _), _ = jax.lax.scan(body, init, None, length=length)
        return reached

    reached = np.asarray(run(params, jax.random.PRNGKey(seed)))
    return float(reached.mean())


def main(argv=None) -> int:
    from mjx_edp.data.errors import DatasetError
    from mjx_edp.data.generate import CONTROLLER_STEM, train_controller_command

    p = argparse.ArgumentParser(prog="python -m mjx_edp.data.generate.antmaze_success")
    p.add_argument("maze", choices=["umaze", "medium", "large"])
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-noise", action="store_true")
    p.add_argument("--start", choices=["fixed", "multi"], default="fixed")
    p.add_argument("--policy", default=None, help="controller .npz (default: the committed one)")
    p.add_argument("--backend", choices=["mjx", "c"], default=None)
    p.add_argument(
        "--record",
        action="store_true",
        help="store the rate in the controller's provenance sidecar (success_rate[maze]); for a "
        "controller trained with --success-mazes left empty (e.g. measured later on CPU)",
    )
    args = p.parse_args(argv)
    path = args.policy or policy.policy_path(CONTROLLER_STEM)
    try:
        params, _ = policy.load_policy(path, train_command=train_controller_command())
    except DatasetError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    rate = measure(
        args.maze,
        params,
        episodes=args.episodes,
        backend=args.backend,
        seed=args.seed,
        noise=0.0 if args.no_noise else antmaze.ACTION_NOISE,
        start_mode=args.start,
    )
    print(json.dumps({"maze": args.maze, "episodes": args.episodes, "success_rate": rate}))
    if args.record:
        if args.no_noise or args.start != "fixed":  # the target is about the evaluation task
            print(
                "error: --record stores the rate of the noisy policy from the fixed start: "
                "drop --no-noise / --start multi",
                file=sys.stderr,
            )
            return 1
        _record(Path(path).with_suffix(".json"), args.maze, rate, args.episodes)
    return 0


def _record(sidecar: Path, maze: str, rate: float, episodes: int) -> None:
    """Add one maze's measured rate to the sidecar; the npz (and its sha256) is untouched."""
    from mjx_edp.data.generate import device_name

    meta = json.loads(sidecar.read_text())
    meta.setdefault("success_rate", {})[maze] = rate
    meta.setdefault("success_measured", {})[maze] = {"episodes": episodes, "device": device_name()}
    sidecar.write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")


if __name__ == "__main__":
    sys.exit(main())
