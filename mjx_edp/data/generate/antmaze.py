"""Ant-maze data collection pieces (D4RL's recipe, Fu et al. 2020): the BFS waypoint planner,
the goal-reaching controller's input, the noisy collection policy, reward relabelling, and the
goal-reaching env the controller is trained in.

Planner: breadth-first search over free cells from the goal cell (`mazes.next_cell_table`, one
table for every goal so the goal can be drawn inside the compiled program). From the ant's cell
the waypoint is the next cell's centre + U(0, 1) per axis, or the goal itself once the ant is in
the goal's cell. The U(0, 1) offset is drawn once per (episode, waypoint cell), from a key folded
from the episode's goal, so the planner is a pure function of (xy, goal) and a waypoint does not
jitter from step to step.

Controller input (27 + 2): the ant state without x, y (`obs[2:]`) and the waypoint relative to
the torso, rescaled to norm 10. Collection adds `clip(a + 0.2 N(0, 1), -1, 1)` noise.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from mjx_edp.envs import mazes
from mjx_edp.envs.ant_maze import AntMaze, AntMazeConfig
from mjx_edp.envs.base import State

WAYPOINT_NORM = 10.0
ACTION_NOISE = 0.2
CONTROLLER_INPUT_DIM = 29
_PLANNER_SEED = 0x5EED


@dataclasses.dataclass(frozen=True)
class Planner:
    """Jittable waypoint planner for one maze (arrays captured as constants)."""

    maze: mazes.Maze
    table: jax.Array  # (R, C, R, C, 2)

    @classmethod
    def for_maze(cls, name: str) -> Planner:
        maze = mazes.get_maze(name)
        return cls(maze, jnp.asarray(mazes.next_cell_table(maze)))

    def cell(self, xy: jax.Array) -> jax.Array:
        col = jnp.floor((xy[..., 0] + 4.0 + mazes.CELL_SIZE / 2) / mazes.CELL_SIZE)
        row = jnp.floor((xy[..., 1] + 4.0 + mazes.CELL_SIZE / 2) / mazes.CELL_SIZE)
        n_rows, n_cols = self.maze.shape
        return jnp.stack(
            [jnp.clip(row, 0, n_rows - 1), jnp.clip(col, 0, n_cols - 1)], axis=-1
        ).astype(jnp.int32)

    def waypoint(self, xy: jax.Array, goal: jax.Array) -> jax.Array:
        here, goal_cell = self.cell(xy), self.cell(goal)
        nxt = self.table[goal_cell[0], goal_cell[1], here[0], here[1]]
        centre = jnp.stack([4.0 * nxt[1] - 4.0, 4.0 * nxt[0] - 4.0]).astype(jnp.float32)
        bits = jax.lax.bitcast_convert_type(goal.astype(jnp.float32), jnp.uint32)
        key = jax.random.fold_in(jax.random.PRNGKey(_PLANNER_SEED), bits[0])
        key = jax.random.fold_in(jax.random.fold_in(key, bits[1]), nxt[0] * 1000 + nxt[1])
        point = centre + jax.random.uniform(key, (2,))
        in_goal_cell = jnp.all(here == goal_cell)
        return jnp.where(in_goal_cell, goal.astype(jnp.float32), point)


def controller_input(obs: jax.Array, waypoint: jax.Array) -> jax.Array:
    """obs[2:] (27) + (waypoint - xy) rescaled to norm 10 (2)."""
    rel = waypoint - obs[:2]
    rel = rel * (WAYPOINT_NORM / jnp.maximum(jnp.linalg.norm(rel), 1e-6))
    return jnp.concatenate([obs[2:], rel])


def observe_with_goal(state: State):
    return state.obs, state.info["goal"]


def make_collection_policy(planner: Planner, controller_fn, noise: float = ACTION_NOISE):
    """`(params, (obs, goal), key) -> action`: planner -> controller (sampled) -> + noise."""

    def policy(params, inputs, key):
        obs, goal = inputs
        k_pol, k_noise = jax.random.split(key)
        x = controller_input(obs, planner.waypoint(obs[:2], goal))
        action = controller_fn(params, x, k_pol)
        return jnp.clip(action + noise * jax.random.normal(k_noise, action.shape), -1.0, 1.0)

    return policy


def relabel(next_observations: np.ndarray, goal_xy, radius: float = 0.5):
    """D4RL's sparse reward against the evaluation goal: (rewards, terminals), 1 where
    ||next_obs[:2] - goal|| <= radius. Terminals mark goal hits; only timeouts end episodes."""
    dist = np.linalg.norm(np.asarray(next_observations)[:, :2] - np.asarray(goal_xy), axis=-1)
    hit = dist <= radius
    return hit.astype(np.float32), hit


# --------------------------------------------------------------------------- training env


@dataclasses.dataclass(frozen=True)
class GoalReachConfig:
    goal_min: float = 1.0  # goals drawn at U(goal_min, goal_max) m in a uniform direction
    goal_max: float = 6.0
    reach_radius: float = 0.5  # within it the goal is redrawn (the episode goes on)
    reach_bonus: float = 1.0
    min_torso_z: float = 0.3  # below: the ant fell over (terminal)
    max_torso_z: float = 1.0
    ctrl_cost: float = 0.0
    episode_length: int = 500
    backend: str = "mjx"


class GoalReachEnv:
    """The bare ant (no walls, D4RL's ant settings) with goals near it; observation = the
    controller input; reward = progress toward the goal per second (+ a bonus on reaching it,
    after which a new goal is drawn). Built for Brax's PPO via `brax_adapter`."""

    def __init__(self, config: GoalReachConfig | None = None):
        self.config = config or GoalReachConfig()
        self.ant = AntMaze(
            AntMazeConfig(
                maze="umaze",
                with_walls=False,
                terminate_at_goal=False,
                episode_length=self.config.episode_length,
                backend=self.config.backend,
            )
        )
        self.episode_length = self.config.episode_length

    @property
    def unwrapped(self):
        return self

    @property
    def dt(self) -> float:
        return self.ant.dt

    @property
    def action_size(self) -> int:
        return self.ant.action_size

    @property
    def observation_size(self) -> int:
        return CONTROLLER_INPUT_DIM

    def _goal(self, key, xy):
        k_r, k_a = jax.random.split(key)
        c = self.config
        r = jax.random.uniform(k_r, (), minval=c.goal_min, maxval=c.goal_max)
        a = jax.random.uniform(k_a, (), maxval=2 * jnp.pi)
        return xy + r * jnp.stack([jnp.cos(a), jnp.sin(a)])

    def reset(self, rng):
        rng, k_ant, k_goal = jax.random.split(rng, 3)
        s = self.ant.reset(k_ant)
        goal = self._goal(k_goal, s.obs[:2])
        info = dict(s.info, rng=rng, goal=goal)
        return s.replace(obs=controller_input(s.obs, goal), info=info)

    def step(self, state, action):
        c = self.config
        xy0 = state.data.qpos[:2]
        goal = state.info["goal"]
        data = self.ant.pipeline_step(state.data, action)
        xy, z = data.qpos[:2], data.qpos[2]
        d0, d1 = jnp.linalg.norm(xy0 - goal), jnp.linalg.norm(xy - goal)
        reached = d1 <= c.reach_radius
        reward = (d0 - d1) / self.dt + c.reach_bonus * reached
        reward = reward - c.ctrl_cost * jnp.sum(jnp.square(action))
        fell = (z < c.min_torso_z) | (z > c.max_torso_z) | ~jnp.all(jnp.isfinite(data.qpos))
        rng, k_goal = jax.random.split(state.info["rng"])
        goal = jnp.where(reached, self._goal(k_goal, xy), goal)
        obs29 = jnp.concatenate([data.qpos[:15], data.qvel[:14]]).astype(jnp.float32)
        metrics = dict(state.metrics, distance_to_goal=d1, success=reached.astype(jnp.float32))
        return state.replace(
            data=data,
            obs=controller_input(obs29, goal),
            reward=reward.astype(jnp.float32),
            done=fell.astype(jnp.float32),
            metrics=metrics,
            info=dict(state.info, rng=rng, goal=goal),
        )
