"""Ant-maze: maps, walls, contacts under the shipped culling options, resets, goals, rewards.

A push test drives the torso at a wall with an external force: with walls the torso stops at
the wall face; on the bare floor (control) the same push carries it through, so the test fails
if walls stop colliding (e.g. MJX reading its culling numerics from the wrong slot, which
zeroed the contact slots when ant.xml's own `init_qpos` numeric came first).
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_edp import envs
from mjx_edp.envs import ant_maze, mazes

PUSH = 250.0  # N on the torso, ~6x the ant's weight — far more than its own motors can give


def _pusher(env):
    torso = mujoco.mj_name2id(env.mj_model, mujoco.mjtObj.mjOBJ_BODY, "torso")

    @jax.jit
    def push(state, force, n):
        def body(_, s):
            xfrc = s.data.xfrc_applied.at[torso, :3].set(force)
            return env.step(
                s.replace(data=s.data.replace(xfrc_applied=xfrc)), jnp.zeros(env.action_size)
            )

        return jax.lax.fori_loop(0, n, body, state)

    return push


_PUSHERS = {}


def _env_and_pusher(maze, **overrides):
    key = (maze, tuple(sorted(overrides.items())))
    if key not in _PUSHERS:  # one compiled program per option set, shared by the tests
        env = envs.make("ant_maze", maze=maze, terminate_at_goal=False, **overrides)
        _PUSHERS[key] = (env, _pusher(env))
    return _PUSHERS[key]


def _wall_push(maze, **overrides):
    env, push = _env_and_pusher(maze, **overrides)
    s0 = env.reset(jax.random.PRNGKey(0))
    assert int(s0.data._impl.ncon) > 0, "no contact slots: the ant would fall through everything"
    stand = push(s0, jnp.zeros(3), 30)
    pushed = push(s0, jnp.array([-PUSH, 0.0, 0.0]), 40)  # reset cell's west wall face: x = -2
    return np.asarray(stand.data.qpos), np.asarray(pushed.data.qpos)


@pytest.mark.slow  # 150 s on 2 cores (the MJX ant's compile); the C twin below is in the default run
def test_walls_hold_and_ant_stands_large_maze():
    stand, pushed = _wall_push("large")
    assert stand[2] > 0.3, f"torso fell to z={stand[2]:.2f}: floor contacts missing"
    assert pushed[0] > -2.0, f"torso crossed the wall face x=-2 (x={pushed[0]:.2f})"
    assert pushed[0] < -1.0, f"push did not reach the wall (x={pushed[0]:.2f})"


@pytest.mark.slow  # the control of the MJX wall test above (its own MJX compile: 110 s cold)
def test_push_crosses_where_there_is_no_wall():
    _, pushed = _wall_push("large", with_walls=False)
    assert pushed[0] < -2.5, "control: the same push without walls should pass x=-2"


def test_walls_hold_with_c_backend():
    stand, pushed = _wall_push("large", backend="c")
    assert stand[2] > 0.3 and -2.0 < pushed[0] < -1.0


@pytest.mark.slow
def test_walls_hold_without_culling():
    stand, pushed = _wall_push("large", max_geom_pairs=None, max_contact_points=None)
    assert stand[2] > 0.3 and -2.0 < pushed[0] < -1.0


@pytest.mark.parametrize("maze", mazes.MAZE_NAMES)
def test_wall_geoms_follow_the_map(maze):
    m = ant_maze.build_model(ant_maze.AntMazeConfig(maze=maze))
    layout = mazes.get_maze(maze)
    walls = {}
    for g in range(m.ngeom):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
        if name and name.startswith("wall_"):
            r, c = map(int, name.split("_")[1:])
            walls[(r, c)] = g
    assert set(walls) == set(layout.wall_cells())
    for (r, c), g in walls.items():
        np.testing.assert_allclose(m.geom_pos[g], [4 * c - 4, 4 * r - 4, 1.0])
        np.testing.assert_allclose(m.geom_size[g], [2.0, 2.0, 1.0])
    # D4RL's settings on the ant
    assert m.opt.timestep == 0.02 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    np.testing.assert_allclose(m.actuator_gear[:, 0], 30.0)
    assert m.nnumeric == 2, "only MJX's culling numerics may be present (numeric-lookup trap)"


def test_maze_cells_goals_and_bfs():
    assert mazes.cell_to_xy(mazes.get_maze("umaze").goal_cell).tolist() == [0.0, 8.0]
    assert mazes.cell_to_xy(mazes.get_maze("medium").goal_cell).tolist() == [20.0, 20.0]
    assert mazes.cell_to_xy(mazes.get_maze("large").goal_cell).tolist() == [32.0, 24.0]
    for name in mazes.MAZE_NAMES:
        maze = mazes.get_maze(name)
        assert mazes.cell_to_xy(maze.reset_cell).tolist() == [0.0, 0.0]
        for cell in maze.play_goal_cells:
            assert not maze.walls[tuple(cell)], f"{name} play goal {cell} is a wall"
        table = mazes.next_cell_table(maze)
        goal = maze.goal_cell
        dist = mazes.bfs_distances(maze, goal)
        for r, c in maze.free_cells:  # following the table reaches the goal in dist steps
            cell, n = (int(r), int(c)), 0
            while cell != goal:
                cell = tuple(int(v) for v in table[goal][cell])
                n += 1
                assert n <= dist[r, c]
            assert n == dist[r, c]
    np.testing.assert_array_equal(
        mazes.xy_to_cell(np.array([[0.3, 7.9], [-1.9, 1.9]])), [[3, 1], [1, 1]]
    )


def test_resets_and_goals_follow_d4rl():
    keys = jax.random.split(jax.random.PRNGKey(1), 256)
    # The draws are the env's, not the physics': MuJoCo C gives the same reset states as MJX
    # without MJX's 20 s compile (the MJX ant's physics: the slow wall tests above).
    env = envs.make("ant_maze", maze="medium", backend="c")
    s = jax.jit(jax.vmap(env.reset))(keys)
    xy, goal = np.asarray(s.data.qpos[:, :2]), np.asarray(s.info["goal"])
    assert np.all(np.abs(xy) <= 0.1 + 1e-6)
    assert np.all((goal >= 20.0) & (goal <= 21.5)), "v2 goal: cell centre + U(0, 1.5) per axis"
    assert len(np.unique(goal[:, 0])) > 200, "goal must be re-drawn every episode"
    assert np.all(np.abs(np.asarray(s.data.qvel)).max(axis=1) < 1.0)

    # Start and goal draws are pure functions of the maze: test them without the physics.
    maze = mazes.get_maze("large")
    multi = ant_maze.AntMaze(
        ant_maze.AntMazeConfig(maze="large", start_mode="multi", goal_mode="diverse")
    )
    starts = np.asarray(jax.vmap(multi._start_xy)(keys))
    goals = np.asarray(jax.vmap(multi.sample_goal)(keys))
    start_cells = mazes.xy_to_cell(starts - 0.5)  # the noise is one-sided: centre + U(0, 1)
    goal_cells = mazes.xy_to_cell(goals - 0.75)
    assert not maze.walls[tuple(start_cells.T)].any() and not maze.walls[tuple(goal_cells.T)].any()
    assert len({tuple(c) for c in start_cells}) > 30, "multi-start should cover the free cells"
    assert np.all(starts - mazes.cell_to_xy(start_cells) <= 1.0 + 1e-5)

    play = ant_maze.AntMaze(ant_maze.AntMazeConfig(maze="large", goal_mode="play"))
    cells = {
        tuple(c) for c in mazes.xy_to_cell(np.asarray(jax.vmap(play.sample_goal)(keys)) - 0.75)
    }
    assert cells == {tuple(c) for c in maze.play_goal_cells}


def test_upside_down_metric():
    """The env's `upside_down` metric (the evaluator counts episodes that ever show it): off for
    an ant standing after reset, on for one dropped on its back."""
    env, push = _env_and_pusher("large", backend="c")  # the C wall test's compiled program
    s0 = env.reset(jax.random.PRNGKey(0))
    assert float(push(s0, jnp.zeros(3), 5).metrics["upside_down"]) == 0.0
    qpos = np.asarray(s0.data.qpos).copy()
    qpos[3:7] = [0.0, 1.0, 0.0, 0.0]  # half a turn about x
    flipped = env.reset_to(qpos, np.zeros_like(np.asarray(s0.data.qvel)))
    assert float(flipped.metrics["upside_down"]) == 1.0
    assert float(push(flipped, jnp.zeros(3), 5).metrics["upside_down"]) == 1.0


def test_reward_radius_and_episode_limits():
    assert envs.make("ant_maze", maze="umaze").episode_length == 700
    assert envs.make("ant_maze", maze="medium").episode_length == 1000
    assert envs.make("ant_maze", maze="large").episode_length == 1000
    env, push = _env_and_pusher("large", backend="c")  # the C wall test's compiled program
    base = env.reset(jax.random.PRNGKey(0))
    goal = jnp.asarray(mazes.cell_to_xy(mazes.get_maze("large").goal_cell) + 0.7, jnp.float32)
    qpos = np.asarray(base.data.qpos).copy()
    qvel = np.zeros_like(np.asarray(base.data.qvel))
    rewards = []
    for offset in (0.3, 0.8):  # within / outside the 0.5 radius (the ant barely moves in 0.1 s)
        qpos[:2] = np.asarray(goal) + np.array([offset, 0.0])
        s = push(env.reset_to(qpos, qvel, goal=goal), jnp.zeros(3), 1)
        rewards.append(float(s.reward))
    assert rewards == [1.0, 0.0]
    # evaluation mode ends the episode at the goal (a termination, not a truncation)
    ant = ant_maze.AntMaze(ant_maze.AntMazeConfig(maze="large"))
    g = jnp.array([1.0, 2.0])
    out = [
        tuple(float(v) for v in e.reward_and_done(g + jnp.array([0.49, 0.0]), g)[:2])
        for e in (ant, env.unwrapped)
    ]
    assert out == [(1.0, 1.0), (1.0, 0.0)]
    assert float(ant.reward_and_done(g + jnp.array([0.0, 0.51]), g)[0]) == 0.0
