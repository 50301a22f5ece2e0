"""D4RL antmaze-v2 in MJX: Gymnasium's ant body with D4RL's settings inside a maze built from the
map by `mujoco.MjSpec` (Fu et al. 2020).

- Ant: timestep 0.02, RK4, frame skip 5 (dt 0.1 s); 8 motors, action in [-1, 1] -> torque +-30;
  geoms margin 0.01, solref (.02 1), solimp (.8 .8 .01), friction (1 .5 .5); ant geoms collide
  with the floor and the walls, never with each other.
- Observation (29) = qpos[:15] + qvel[:14]: absolute x, y included, the goal not observed.
- Reward 1 when ||xy - goal|| <= 0.5. With `terminate_at_goal` (evaluation) the episode ends
  there; otherwise it is cut after 700 (umaze) or 1000 (medium, large) steps.
- Goal (v2): a new noisy goal each episode, cell centre + U(0, goal_noise) per axis, from the
  evaluation cell ("eval"), the hand-picked play cells ("play") or any free cell ("diverse").
- Start: the reset cell ("fixed") or a random free cell + U(0, 1) ("multi"), plus the ant's
  qpos0 + U(+-0.1), qvel 0.1 N(0, 1).

MJX has no broad phase, so every ant-geom x wall pair would be tested each step. We add only the
walls that share an edge with a free cell as colliders and switch on MJX's own culling
(`max_geom_pairs`, `max_contact_points`) so the large maze costs about what the bare ant does
(benchmarks/env_throughput.py measures it; tests check the walls still hold and the ant stands).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_edp.envs import assets, mazes
from mjx_edp.envs.base import MjxEnv, State

GOAL_MODES = ("eval", "play", "diverse")
START_MODES = ("fixed", "multi")


@dataclasses.dataclass(frozen=True)
class AntMazeConfig:
    maze: str = "umaze"
    backend: str = "mjx"  # "mjx" (JAX physics, any device) or "c" (MuJoCo C callback, CPU)
    goal_mode: str = "eval"
    start_mode: str = "fixed"
    goal_noise: float = 1.5
    start_noise: float = 1.0  # multi-start: cell centre + U(0, start_noise) per axis
    reward_radius: float = 0.5
    terminate_at_goal: bool = True
    episode_length: int | None = None  # None -> 700 (umaze) or 1000
    solver_iterations: int | None = 4
    ls_iterations: int | None = 8
    # MJX culling (MJX has no broad phase); None disables it. Only walls next to a free cell
    # collide.
    max_geom_pairs: int | None = 8
    max_contact_points: int | None = 16
    touchable_walls_only: bool = True
    with_walls: bool = True  # False -> the bare ant on a floor (benchmark baseline)

    def validate(self) -> None:
        if self.maze not in mazes.MAZE_NAMES:
            raise ValueError(f"unknown maze {self.maze!r}; valid: {list(mazes.MAZE_NAMES)}")
        if self.goal_mode not in GOAL_MODES:
            raise ValueError(f"unknown goal_mode {self.goal_mode!r}; valid: {list(GOAL_MODES)}")
        if self.start_mode not in START_MODES:
            raise ValueError(f"unknown start_mode {self.start_mode!r}; valid: {list(START_MODES)}")


_GEAR = 30.0


def upside_down(obs):
    """Rows of (…, 29) observations whose torso's z axis points down (the ant lies on its back
    and cannot right itself): from the torso quaternion (w, x, y, z) at obs[3:7]. NumPy in,
    NumPy out; a JAX array in (the env's own metric), a JAX array out."""
    if not isinstance(obs, jax.Array):
        obs = np.asarray(obs)
    return 1.0 - 2.0 * (obs[..., 4] ** 2 + obs[..., 5] ** 2) < 0.0


def build_model(config: AntMazeConfig) -> mujoco.MjModel:
    maze = mazes.get_maze(config.maze)
    spec = assets.load_spec("ant.xml")
    assets.apply_solver_options(
        spec,
        integrator="rk4",
        timestep=0.02,
        iterations=config.solver_iterations,
        ls_iterations=config.ls_iterations,
    )
    for actuator in spec.actuators:
        actuator.gear = [_GEAR, 0, 0, 0, 0, 0]
    for geom in spec.geoms:
        if geom.name == "floor":
            geom.contype, geom.conaffinity = 0, 1
            geom.size = [60.0, 60.0, 0.125]
            continue
        geom.margin = 0.01
        geom.solref = [0.02, 1.0]
        geom.solimp = [0.8, 0.8, 0.01, 0.5, 2.0]
        geom.friction = [1.0, 0.5, 0.5]
        geom.contype, geom.conaffinity = 1, 0  # touches floor/walls, never itself
    if config.with_walls:
        touchable = set(maze.wall_cells(touchable_only=config.touchable_walls_only))
        for r, c in maze.wall_cells():
            x, y = mazes.cell_to_xy((r, c))
            collides = (r, c) in touchable
            spec.worldbody.add_geom(
                name=f"wall_{r}_{c}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[mazes.CELL_SIZE / 2, mazes.CELL_SIZE / 2, mazes.WALL_HALF_HEIGHT],
                pos=[x, y, mazes.WALL_HALF_HEIGHT],
                rgba=[0.7, 0.5, 0.3, 1.0],
                contype=0,
                conaffinity=1 if collides else 0,
                condim=3,
            )
    assets.add_contact_culling(spec, config.max_geom_pairs, config.max_contact_points)
    return assets.compile_spec(spec)


class AntMaze(MjxEnv):
    def __init__(self, config: AntMazeConfig | None = None):
        config = config or AntMazeConfig()
        config.validate()
        self.maze = mazes.get_maze(config.maze)
        length = config.episode_length or (700 if config.maze == "umaze" else 1000)
        super().__init__(build_model(config), n_frames=5, episode_length=length, config=config)
        self.name = "ant_maze"
        self._free_xy = jnp.asarray(mazes.cell_to_xy(self.maze.free_cells), jnp.float32)
        self._play_xy = jnp.asarray(mazes.cell_to_xy(self.maze.play_goal_cells), jnp.float32)
        self._eval_xy = jnp.asarray(mazes.cell_to_xy(self.maze.goal_cell), jnp.float32)
        self._reset_xy = jnp.asarray(mazes.cell_to_xy(self.maze.reset_cell), jnp.float32)

    @property
    def eval_goal_cell_xy(self) -> np.ndarray:
        return np.asarray(self._eval_xy)

    def _get_obs(self, data) -> jax.Array:
        return jnp.concatenate([data.qpos[:15], data.qvel[:14]]).astype(jnp.float32)

    def sample_goal(self, rng: jax.Array) -> jax.Array:
        k_cell, k_noise = jax.random.split(rng)
        mode = self.config.goal_mode
        if mode == "eval":
            centre = self._eval_xy
        else:
            cells = self._play_xy if mode == "play" else self._free_xy
            centre = cells[jax.random.randint(k_cell, (), 0, cells.shape[0])]
        return centre + jax.random.uniform(k_noise, (2,), maxval=self.config.goal_noise)

    def _start_xy(self, rng: jax.Array) -> jax.Array:
        if self.config.start_mode == "fixed":
            return self._reset_xy
        k_cell, k_noise = jax.random.split(rng)
        centre = self._free_xy[jax.random.randint(k_cell, (), 0, self._free_xy.shape[0])]
        return centre + jax.random.uniform(k_noise, (2,), maxval=self.config.start_noise)

    def _state(self, data, goal, rng) -> State:
        obs = self._get_obs(data)
        metrics = {
            "distance_to_goal": jnp.linalg.norm(data.qpos[:2] - goal),
            "success": jnp.zeros(()),
            "upside_down": upside_down(obs).astype(jnp.float32),
        }
        return self.first_state(data, obs, metrics, {"rng": rng, "goal": goal})

    def reset(self, rng: jax.Array) -> State:
        rng, k_goal, k_start, k_q, k_v = jax.random.split(rng, 5)
        nq, nv = self._mj_model.nq, self._mj_model.nv
        qpos = self._init_qpos + jax.random.uniform(k_q, (nq,), minval=-0.1, maxval=0.1)
        qpos = qpos.at[:2].add(self._start_xy(k_start))
        # MuJoCo normalizes the free joint's quaternion internally; do it up front so the
        # observation and the simulated orientation agree from the first step.
        qpos = qpos.at[3:7].set(qpos[3:7] / jnp.linalg.norm(qpos[3:7]))
        qvel = self._init_qvel + 0.1 * jax.random.normal(k_v, (nv,))
        return self._state(self.pipeline_init(qpos, qvel), self.sample_goal(k_goal), rng)

    def reset_to(self, qpos, qvel, rng=None, goal=None) -> State:
        rng = jax.random.PRNGKey(0) if rng is None else rng
        goal = self.sample_goal(rng) if goal is None else jnp.asarray(goal, jnp.float32)
        data = self.pipeline_init(jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32))
        return self._state(data, goal, rng)

    def reward_and_done(self, xy: jax.Array, goal: jax.Array):
        """Sparse reward 1 within `reward_radius` of the goal; in evaluation mode that also ends
        the episode (a termination — time limits are truncations)."""
        dist = jnp.linalg.norm(xy - goal)
        reward = (dist <= self.config.reward_radius).astype(jnp.float32)
        done = reward if self.config.terminate_at_goal else jnp.zeros_like(reward)
        return reward, done, dist

    def step(self, state: State, action: jax.Array) -> State:
        data = self.pipeline_step(state.data, action)
        reward, done, dist = self.reward_and_done(data.qpos[:2], state.info["goal"])
        obs = self._get_obs(data)
        # upside_down: the failure the evaluator counts (docs/findings.md).
        metrics = {
            "distance_to_goal": dist,
            "success": reward,
            "upside_down": upside_down(obs).astype(jnp.float32),
        }
        return state.replace(data=data, obs=obs, reward=reward, done=done, metrics=metrics)
