"""The ant-maze diagnostic scripts' arithmetic: discounted returns to go, the upside-down test,
and behaviour success against the relabel goal versus evaluation-drawn goals."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from mjx_edp.data.d4rl import write_d4rl_hdf5

ROOT = Path(__file__).resolve().parents[1]


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_returns_to_go_stop_at_terminals_and_timeouts():
    vm = _script("antmaze_value_map")
    r = np.array([-1.0, -1.0, 0.0, -1.0, -1.0])
    ends = np.array([False, False, True, False, True])
    np.testing.assert_allclose(vm.returns_to_go(r, ends, 0.5), [-1.5, -1.0, 0.0, -1.5, -1.0])


def test_upside_down_from_the_quaternion():
    from mjx_edp.envs.ant_maze import upside_down

    obs = np.zeros((3, 29))
    obs[0, 3] = 1.0  # identity: upright
    obs[1, 4] = 1.0  # half a turn about x: on its back
    obs[2, 3:7] = [np.cos(np.pi / 8), np.sin(np.pi / 8), 0.0, 0.0]  # tilted 45 degrees
    assert upside_down(obs).tolist() == [False, True, False]


def test_data_success_against_relabel_and_evaluation_goals(tmp_path):
    """Episode 1 sweeps the whole patch the evaluation draws goals from (the goal cell's centre
    + [0, 1.5]^2), episode 2 never leaves the start: 50% either way. Episode 3 stops at the
    centre: a relabel success, but only some evaluation goals lie within 0.5 of it; it ends
    upside down."""
    ds = _script("antmaze_data_success")
    centre = np.array([0.0, 8.0])
    grid = np.stack(np.meshgrid(np.arange(0, 1.75, 0.25), np.arange(0, 1.75, 0.25)), -1)
    sweep = centre + grid.reshape(-1, 2)
    paths = [sweep, np.zeros((len(sweep), 2)), np.repeat(centre[None], len(sweep), 0)]
    xy = np.concatenate(paths)
    n = len(xy)
    obs = np.zeros((n, 29), np.float32)
    obs[:, 3] = 1.0
    nobs = obs.copy()
    nobs[:, :2] = xy
    nobs[-1, 3:5] = [0.0, 1.0]  # episode 3 ends on its back
    obs[:, :2] = np.roll(xy, 1, 0)
    timeouts = np.zeros(n, bool)
    timeouts[np.cumsum([len(p) for p in paths]) - 1] = True
    arrays = {
        "observations": obs,
        "next_observations": nobs,
        "actions": np.zeros((n, 8), np.float32),
        "rewards": (np.linalg.norm(xy - centre, axis=1) <= 0.5).astype(np.float32),
        "terminals": np.zeros(n, bool),
        "timeouts": timeouts,
    }
    path = write_d4rl_hdf5(tmp_path / "tiny.hdf5", arrays, {"env": "ant_maze", "maze": "umaze"})
    out = ds.data_success(str(path), draws=200)
    assert out["episodes"] == 3 and out["maze"] == "umaze" and out["eval_horizon"] == 700
    assert out["relabel_goal"]["within_episode"] == 66.7
    assert out["relabel_goal"]["within_700"] == 66.7
    share = out["eval_goals"]["within_episode"]
    # episode 1 always, episode 2 never, episode 3 with P(|U(0,1.5)^2| <= 0.5) = pi/36 ~ 8.7%
    assert 33.3 + 100 / 3 * 0.04 < share < 33.3 + 100 / 3 * 0.14
    assert out["flipped"] == {"within_700": 33.3, "within_episode": 33.3}


def test_failure_classes_take_the_first_that_applies():
    fl = _script("antmaze_failures")
    success = np.array([True, True, False, False, False])
    flip_t = np.array([-1, 30, 12, -1, -1])
    end_xy = np.array([[0.2, 8.1], [0.0, 8.0], [4.0, 1.0], [0.6, 8.7], [6.5, 1.5]])
    kinds = fl.classify(success, end_xy, flip_t, np.array([0.0, 8.0]))
    assert kinds.tolist() == ["success", "success", "flipped", "near_relabel_goal", "stuck"]
