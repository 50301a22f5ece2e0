"""Dataset readers: D4RL and Minari files written here, the q-learning convention, locations,
the `info` CLI, and every bad-input case (each must name the file and the key)."""

from __future__ import annotations

import json
import logging
import os
import re
import subprocess
import sys
import types

import h5py
import numpy as np
import pytest

from mjx_edp.data import catalog, d4rl, minari, registry, scores
from mjx_edp.data.__main__ import info
from mjx_edp.data.errors import DatasetError

ENV_VARS = ("D4RL_DATASET_DIR", "MINARI_DATASETS_PATH", "MJX_EDP_DATA_DIR")


@pytest.fixture(autouse=True)
def _isolated_locations(tmp_path, monkeypatch):
    """Never look at the real ~/.d4rl, ~/.minari or ~/.cache of whoever runs the tests."""
    for var, sub in zip(ENV_VARS, ("d4rl", "minari", "cache"), strict=True):
        monkeypatch.setenv(var, str(tmp_path / "locations" / sub))


def episodes_arrays(lengths, ends, obs_dim=11, act_dim=3, seed=0):
    """Flat D4RL arrays for episodes of `lengths`, ending by 'terminal', 'timeout' or None (cut).

    Observation row i is filled with the value i, so next-observation bookkeeping is checkable;
    next_observations[i] is i + 0.5 (the true successor, distinct from row i + 1).
    """
    rng = np.random.default_rng(seed)
    n = sum(lengths)
    terminals = np.zeros(n, bool)
    timeouts = np.zeros(n, bool)
    stop = 0
    for length, end in zip(lengths, ends, strict=True):
        stop += length
        if end == "terminal":
            terminals[stop - 1] = True
        elif end == "timeout":
            timeouts[stop - 1] = True
    rows = np.arange(n, dtype=np.float32)[:, None]
    return {
        "observations": np.repeat(rows, obs_dim, axis=1),
        "next_observations": np.repeat(rows + 0.5, obs_dim, axis=1),
        "actions": rng.uniform(-1, 1, (n, act_dim)).astype(np.float32),
        "rewards": rng.normal(size=n).astype(np.float32),
        "terminals": terminals,
        "timeouts": timeouts,
    }


def write_raw(path, arrays):
    """Write arrays with plain h5py (no checks), so broken files can be made."""
    with h5py.File(path, "w") as f:
        for key, value in arrays.items():
            f.create_dataset(key, data=value)
    return path


def write_minari(root, episodes, metadata=None):
    """A Minari hdf5 dataset dir; `episodes` is a list of dicts with Minari's per-episode keys."""
    data_dir = root / "data"
    data_dir.mkdir(parents=True)
    with h5py.File(data_dir / "main_data.hdf5", "w") as f:
        for i, ep in enumerate(episodes):
            g = f.create_group(f"episode_{i}")
            g.attrs["id"] = i
            g.create_group("infos")
            for key, value in ep.items():
                if isinstance(value, dict):
                    sub = g.create_group(key)
                    for k, v in value.items():
                        sub.create_dataset(k, data=v)
                else:
                    g.create_dataset(key, data=value)
    meta = {
        "dataset_id": "mujoco/hopper/medium-v0",
        "data_format": "hdf5",
        "total_episodes": len(episodes),
    }
    (data_dir / "metadata.json").write_text(json.dumps(metadata or meta))
    return root


def minari_episode(first, steps, end, obs_dim=11, act_dim=3):
    obs = np.repeat(np.arange(first, first + steps + 1, dtype=np.float64)[:, None], obs_dim, axis=1)
    term = np.zeros(steps, bool)
    trunc = np.zeros(steps, bool)
    (term if end == "terminal" else trunc)[-1] = True
    return {
        "observations": obs,
        "actions": np.full((steps, act_dim), 0.5, np.float32),
        "rewards": np.full(steps, float(first), np.float64),
        "terminations": term,
        "truncations": trunc,
    }


# --------------------------------------------------------------------------- D4RL layout


def test_write_read_round_trip(tmp_path):
    arrays = episodes_arrays([4, 3], ["timeout", "terminal"])
    arrays["infos/qpos"] = np.ones((7, 6), np.float32)
    meta = {
        "env": "hopper",
        "dataset_name": "hopper-medium",
        "seed": 3,
        "policy": {"file": "p.msgpack"},
    }
    path = d4rl.write_d4rl_hdf5(tmp_path / "out" / "ours.hdf5", arrays, meta)
    assert not list(path.parent.glob("*.partial"))
    data = d4rl.read_d4rl(path)
    for key in d4rl.REQUIRED_KEYS + ("next_observations",):
        np.testing.assert_array_equal(getattr(data, key), arrays[key])
    np.testing.assert_array_equal(data.infos["infos/qpos"], arrays["infos/qpos"])
    assert data.terminals.dtype == bool and data.timeouts.dtype == bool
    assert data.metadata["env"] == "hopper" and data.metadata["seed"] == 3
    assert data.metadata["policy/file"] == "p.msgpack"
    assert data.metadata["format"] == d4rl.FORMAT_TAG and "mjx_edp_version" in data.metadata


def test_writer_refuses_bad_arrays_and_leaves_no_file(tmp_path):
    arrays = episodes_arrays([3], ["terminal"])
    arrays["rewards"][1] = np.nan
    with pytest.raises(DatasetError, match="rewards"):
        d4rl.write_d4rl_hdf5(tmp_path / "bad.hdf5", arrays, {})
    with pytest.raises(DatasetError, match="observation"):
        d4rl.write_d4rl_hdf5(tmp_path / "bad.hdf5", {"observation": arrays["observations"]}, {})
    assert not list(tmp_path.iterdir())


def test_qlearning_drop_without_next_observations(tmp_path):
    # episode A: 4 steps cut by timeout; B: 3 steps, terminal; C: 2 steps, the file ends mid-episode.
    arrays = episodes_arrays([4, 3, 2], ["timeout", "terminal", None])
    del arrays["next_observations"]
    data = d4rl.read_d4rl(write_raw(tmp_path / "a.hdf5", arrays))
    t = d4rl.qlearning_transitions(data)  # auto -> drop: next state of a timeout row is unknown
    kept = [0, 1, 2, 4, 5, 6, 7]  # row 3 (timeout) and row 8 (no successor) are gone
    np.testing.assert_array_equal(t.obs[:, 0], kept)
    np.testing.assert_array_equal(t.next_obs[:, 0], np.array(kept) + 1)
    np.testing.assert_array_equal(t.terminal, [0, 0, 0, 0, 0, 1, 0])  # the terminal is kept
    assert not t.timeout.any()
    np.testing.assert_allclose(t.reward, arrays["rewards"][kept])
    assert t.obs.dtype == np.float32 and t.terminal.dtype == np.float32
    assert any("dropped 1 rows flagged by 'timeouts'" in n for n in data.notes)
    assert any("final row" in n for n in data.notes)
    with pytest.raises(DatasetError, match="next_observations"):
        d4rl.qlearning_transitions(data, timeouts="keep")


def test_qlearning_keep_and_drop_with_next_observations(tmp_path):
    arrays = episodes_arrays([4, 3], ["timeout", "terminal"])
    path = write_raw(tmp_path / "a.hdf5", arrays)
    t = d4rl.qlearning_transitions(d4rl.read_d4rl(path))  # auto -> keep
    np.testing.assert_array_equal(t.obs[:, 0], np.arange(7))
    np.testing.assert_array_equal(t.next_obs[:, 0], np.arange(7) + 0.5)  # from next_observations
    np.testing.assert_array_equal(t.timeout, [0, 0, 0, 1, 0, 0, 0])
    np.testing.assert_array_equal(t.terminal, [0, 0, 0, 0, 0, 0, 1])  # a timeout is no terminal
    drop = d4rl.qlearning_transitions(d4rl.read_d4rl(path), timeouts="drop")
    np.testing.assert_array_equal(drop.obs[:, 0], [0, 1, 2, 4, 5, 6])  # last row has its s'
    assert not drop.timeout.any()


# --------------------------------------------------------------------------- Minari layout


def test_minari_episodes_sorted_by_number_and_flattened(tmp_path):
    lengths = [3 + (i % 4) for i in range(12)]  # 12 groups: h5py lists episode_10 before _2
    firsts = np.concatenate([[0], np.cumsum(np.array(lengths) + 1)[:-1]]) * 10
    eps = [
        minari_episode(int(first), steps, "terminal" if i % 3 == 0 else "truncation")
        for i, (first, steps) in enumerate(zip(firsts, lengths, strict=True))
    ]
    root = write_minari(tmp_path / "mujoco" / "hopper" / "medium-v0", eps)
    with h5py.File(root / "data" / "main_data.hdf5") as f:
        assert list(f.keys())[2] == "episode_10"  # the trap the reader must avoid
    data = minari.read_minari(root)
    assert data.size == sum(lengths) and data.format == "minari"
    starts = np.flatnonzero(np.concatenate([[True], data.episode_ends[:-1]]))
    np.testing.assert_array_equal(data.observations[starts, 0], firsts)  # episode order 0..11
    np.testing.assert_array_equal(data.next_observations[:, 0], data.observations[:, 0] + 1)
    assert data.rewards.dtype == np.float64
    t = d4rl.qlearning_transitions(data)
    assert t.size == sum(lengths)  # truncated steps are kept: their s' is stored
    assert int(t.timeout.sum()) == 8 and int(t.terminal.sum()) == 4
    np.testing.assert_array_equal(t.timeout, data.timeouts)
    returns, lens, tail = scores.episode_returns(data.rewards, data.episode_ends)
    np.testing.assert_array_equal(lens, lengths)
    np.testing.assert_allclose(returns, firsts * np.array(lengths))
    assert tail == 0
    # The main file given directly reads the same.
    assert registry.load_flat(root / "data" / "main_data.hdf5").data.size == data.size


def test_minari_antmaze_dict_observations(tmp_path):
    steps = 5
    ep = minari_episode(0, steps, "truncation", obs_dim=27, act_dim=8)
    xy = np.stack([np.arange(steps + 1), -np.arange(steps + 1)], 1).astype(np.float64)
    ep["observations"] = {
        "observation": ep["observations"],
        "achieved_goal": xy,
        "desired_goal": xy * 0,
    }
    meta = {"dataset_id": "D4RL/antmaze/umaze-v1", "data_format": "hdf5"}
    root = write_minari(tmp_path / "D4RL" / "antmaze" / "umaze-v1", [ep], meta)
    loaded = registry.load_flat(root)
    assert loaded.env == "ant_maze" and loaded.maze == "umaze"
    assert loaded.data.obs_dim == 29
    np.testing.assert_array_equal(loaded.data.observations[:, :2], xy[:-1])
    assert any("desired_goal" in n for n in loaded.data.notes)


# --------------------------------------------------------------------------- locations, names


def test_names_and_locations_from_env_vars(tmp_path, monkeypatch):
    spec = catalog.dataset_spec("hopper_medium_replay-v2")
    assert spec.name == "hopper-medium-replay" and spec.env == "hopper"
    assert spec.d4rl_files[0] == "hopper_medium_replay-v2.hdf5"
    assert catalog.dataset_spec("antmaze-large-diverse").maze == "large"
    assert (catalog.ENVS["ant_maze"].obs_dim, catalog.ENVS["walker2d"].act_dim) == (29, 6)
    assert len(catalog.datasets()) == 21

    d4rl_dir, minari_dir, cache = (tmp_path / s for s in ("D4", "MI", "CA"))
    for var, d in zip(ENV_VARS, (d4rl_dir, minari_dir, cache), strict=True):
        monkeypatch.setenv(var, str(d))
    d4rl_dir.mkdir()
    write_raw(d4rl_dir / "hopper_medium-v2.hdf5", episodes_arrays([3], ["timeout"]))
    got = registry.locate("hopper-medium-v2")
    assert (got.path, got.source, got.format) == (
        d4rl_dir / "hopper_medium-v2.hdf5",
        "d4rl",
        "d4rl",
    )

    for version in (0, 1):  # the highest Minari version wins
        ep = minari_episode(version * 100, 4, "truncation", obs_dim=17, act_dim=6)
        write_minari(minari_dir / "mujoco" / "walker2d" / f"medium-v{version}", [ep])
    got = registry.locate("walker2d-medium")
    assert (got.path.name, got.source, got.format) == ("medium-v1", "minari", "minari")

    arrays = episodes_arrays([5], ["timeout"], obs_dim=29, act_dim=8)
    d4rl.write_d4rl_hdf5(catalog.cache_path("antmaze-umaze"), arrays, {"env": "ant_maze"})
    got = registry.locate("antmaze-umaze")
    assert (got.path, got.source) == (cache / "antmaze-umaze.hdf5", "generated")

    with pytest.raises(
        DatasetError, match=r"not generated yet.*python -m mjx_edp.data generate halfcheetah-expert"
    ):
        registry.locate("halfcheetah-expert")


def test_generate_hook_is_lazy_and_clear(monkeypatch):
    monkeypatch.setitem(sys.modules, "mjx_edp.data.generate", None)  # as if it were not installed
    with pytest.raises(DatasetError, match="no generator"):
        registry.locate("hopper-expert", generate=True)
    calls = []

    def fake_generate(name, path, **options):
        calls.append((name, options))
        d4rl.write_d4rl_hdf5(path, episodes_arrays([3], ["terminal"]), {"env": "hopper"})
        return path

    fake = types.ModuleType("mjx_edp.data.generate")
    fake.generate_dataset = fake_generate
    monkeypatch.setitem(sys.modules, "mjx_edp.data.generate", fake)
    t = registry.load_transitions("hopper-expert")  # generate=True by default: first use makes it
    assert calls == [("hopper-expert", {})] and t.size == 3
    assert registry.locate("hopper-expert").source == "generated"


def test_env_from_metadata_or_shapes_and_shape_mismatch(tmp_path):
    plain = write_raw(
        tmp_path / "data.hdf5", episodes_arrays([4], ["timeout"], obs_dim=17, act_dim=6)
    )
    assert registry.load_flat(plain).env is None  # 17/6: walker2d or halfcheetah, can't tell
    assert "normalized_score" not in info(str(plain))
    hop = write_raw(tmp_path / "h.hdf5", episodes_arrays([4], ["timeout"]))
    assert registry.load_flat(hop).env == "hopper"  # 11/3 fits hopper only
    arrays = episodes_arrays([4], ["timeout"], obs_dim=17, act_dim=6)
    d4rl.write_d4rl_hdf5(tmp_path / "w.hdf5", arrays, {"env": "walker2d"})
    assert registry.load_flat(tmp_path / "w.hdf5").env == "walker2d"
    d4rl.write_d4rl_hdf5(tmp_path / "x.hdf5", arrays, {"env": "hopper"})
    with pytest.raises(
        DatasetError, match=r"x\.hdf5.*'observations'.*17 columns but env 'hopper' has 11"
    ):
        registry.load_flat(tmp_path / "x.hdf5")


def test_antmaze_terminals_do_not_end_episodes(tmp_path):
    arrays = episodes_arrays([6, 6], ["timeout", "timeout"], obs_dim=29, act_dim=8)
    arrays["rewards"][:] = 0
    arrays["rewards"][[2, 3]] = 1  # episode 1 reaches the goal (twice); episode 2 never
    arrays["terminals"][[2, 3]] = True  # D4RL antmaze: terminals mark goal hits mid-episode
    d4rl.write_d4rl_hdf5(
        tmp_path / "am.hdf5", arrays, {"env": "ant_maze", "dataset_name": "antmaze-umaze"}
    )
    out = info(str(tmp_path / "am.hdf5"))
    assert (out["env"], out["maze"], out["episodes"]) == ("ant_maze", "umaze", 2)
    assert out["success_rate"] == 0.5 and out["normalized_score"] == pytest.approx(50.0)


def test_scores():
    lo, hi = scores.REF_SCORES["hopper"]
    np.testing.assert_allclose(scores.normalized_score("hopper", [lo, hi]), [0.0, 100.0])
    assert scores.normalized_score("walker2d", 4592.3) == pytest.approx(100.0)
    assert scores.normalized_score("halfcheetah", -280.178953) == pytest.approx(0.0)
    assert scores.normalized_score("antmaze", 0.7) == pytest.approx(70.0)
    with pytest.raises(KeyError):
        scores.normalized_score("pendulum", 1.0)
    ends = scores.episode_ends(np.array([0, 1, 0, 0, 0], bool), np.array([0, 0, 0, 1, 0], bool))
    returns, lengths, tail = scores.episode_returns(np.array([1.0, 2, 3, 4, 5]), ends)
    np.testing.assert_array_equal(returns, [3.0, 7.0])
    np.testing.assert_array_equal(lengths, [2, 2])
    assert tail == 1


# --------------------------------------------------------------------------- training prep


def test_prepare_for_training_and_to_device(tmp_path, caplog):
    import jax

    from mjx_edp.data.dataset import prepare_for_training, sample_batch, to_device

    arrays = episodes_arrays([6], ["terminal"])
    arrays["actions"][0, 0] = 1.0
    arrays["actions"][1, 1] = -1.00001  # within the readers' tolerance of the box
    t = d4rl.load_d4rl(write_raw(tmp_path / "a.hdf5", arrays))
    with caplog.at_level(logging.INFO, logger="mjx_edp.data.dataset"):
        clipped = prepare_for_training(t, clip=0.999)
    assert np.abs(clipped.action).max() == pytest.approx(0.999)
    assert "clipped 2 of 18 action entries" in caplog.text
    dev = to_device(clipped)
    assert isinstance(dev.obs, jax.Array) and dev.obs.dtype == np.float32
    batch = jax.jit(sample_batch, static_argnums=2)(dev, jax.random.key(0), 4)
    assert batch.action.shape == (4, 3)
    with pytest.raises(DatasetError, match="outside"):
        prepare_for_training(t.replace(action=t.action * 2))


def test_episode_returns_and_return_range_scale():
    from mjx_edp.data.dataset import Transitions, episode_returns, reward_scale

    # three episodes: 0-2 ends at a terminal, 3-4 at a timeout, 5-7 at an unflagged restart
    # (row 7's s' is not row 8's s), 8-9 runs to the end of the data
    obs = np.arange(10, dtype=np.float32)[:, None].repeat(2, 1)
    next_obs = obs + 1.0
    next_obs[7] = -1.0
    terminal = np.zeros(10, np.float32)
    terminal[2] = 1.0
    timeout = np.zeros(10, np.float32)
    timeout[4] = 1.0
    reward = np.arange(10, dtype=np.float32)
    t = Transitions(obs, np.zeros((10, 1), np.float32), reward, next_obs, terminal, timeout)
    np.testing.assert_allclose(episode_returns(t), [3.0, 7.0, 18.0, 17.0])
    assert reward_scale(t, "none") == 1.0
    assert reward_scale(t, "return_range") == pytest.approx(1000.0 / 15.0)
    with pytest.raises(ValueError, match="return_range"):
        reward_scale(t, "zscore")
    from mjx_edp.agents.config import edp_preset
    from mjx_edp.run.config import RunConfig
    from mjx_edp.run.setup import scale_rewards

    cfg = RunConfig()
    assert scale_rewards(t, edp_preset("iql", reward_normalization="none"), cfg) is t
    assert scale_rewards(t, edp_preset("td3"), cfg) is t
    assert edp_preset("iql", "antmaze").reward_normalization == "none"
    scaled = scale_rewards(t, edp_preset("iql"), cfg)  # the locomotion preset normalizes
    np.testing.assert_allclose(scaled.reward, reward * 1000.0 / 15.0, rtol=1e-6)
    flat = t.replace(reward=np.zeros(10, np.float32))
    with pytest.raises(DatasetError, match="no range to normalize by.*reward_normalization=none"):
        reward_scale(flat, "return_range", "x.hdf5")


# --------------------------------------------------------------------------- bad input


def _corrupt(path):
    path.write_bytes(b"definitely not HDF5" * 100)


def _truncated(path):
    write_raw(path, episodes_arrays([400], ["timeout"]))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _no_keys(path):
    h5py.File(path, "w").close()


def _edit(**change):
    def make(path):
        arrays = episodes_arrays([4, 4], ["terminal", "timeout"])
        for key, fn in change.items():
            arrays[key] = fn(arrays[key])
        write_raw(path, {k: v for k, v in arrays.items() if v is not None})

    return make


def _set(index, value):
    def fn(a):
        a = a.copy()
        a[index] = value
        return a

    return fn


ALL_KEYS = (*d4rl.REQUIRED_KEYS, "next_observations")
BAD_FILES = {
    "missing": (lambda p: None, None, "file not found"),
    "empty_bytes": (lambda p: p.write_bytes(b""), None, "empty"),
    "corrupt": (_corrupt, None, "not a readable HDF5"),
    "truncated": (_truncated, None, "HDF5|corrupt"),
    "no_keys": (_no_keys, None, "no datasets"),
    "missing_key": (_edit(rewards=lambda a: None), "rewards", "missing"),
    "nan_obs": (_edit(observations=_set((5, 2), np.nan)), "observations", r"NaN or inf .*row 5"),
    "inf_reward": (_edit(rewards=_set(3, np.inf)), "rewards", "NaN or inf"),
    "nan_next_obs": (_edit(next_observations=_set((1, 0), np.nan)), "next_observations", "NaN"),
    "action_range": (_edit(actions=_set((2, 1), 1.5)), "actions", r"outside \[-1, 1\].*row 2"),
    "short_actions": (_edit(actions=lambda a: a[:-1]), "actions", "shape"),
    "flat_obs": (_edit(observations=lambda a: a[:, 0]), "observations", "shape"),
    "bad_flag": (_edit(terminals=lambda a: a.astype(np.int8) * 2), "terminals", "neither 0 nor 1"),
    "zero_rows": (
        _edit(
            **{
                k: (lambda a: a[:0])
                for k in (
                    "observations",
                    "next_observations",
                    "actions",
                    "rewards",
                    "terminals",
                    "timeouts",
                )
            }
        ),
        "observations",
        "no rows",
    ),  # fmt: skip
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_d4rl_input_names_file_and_key(tmp_path, case):
    make, key, problem = BAD_FILES[case]
    path = tmp_path / f"{case}.hdf5"
    make(path)
    with pytest.raises(DatasetError) as err:
        registry.load_flat(path)
    message = str(err.value)
    assert str(path) in message
    if key:
        assert f"[key '{key}']" in message
    assert re.search(problem, message), message
    assert "fix:" in message  # every message says what to do


def test_bad_minari_input(tmp_path):
    ep = minari_episode(0, 4, "truncation")
    bad = dict(ep, observations=ep["observations"][:-1])  # T rows instead of T+1
    root = write_minari(tmp_path / "m1", [ep, ep, bad])
    with pytest.raises(
        DatasetError, match=r"main_data\.hdf5 \[key 'episode_2/observations'\].*expected 5"
    ):
        minari.read_minari(root)
    nan = dict(ep, actions=_set((1, 0), np.nan)(ep["actions"]))
    root = write_minari(tmp_path / "m2", [ep, nan])
    with pytest.raises(DatasetError, match=r"'episode_1/actions'.*row 1"):
        minari.read_minari(root)
    goal = dict(ep, observations={"pos": ep["observations"]})
    with pytest.raises(DatasetError, match=r"'episode_0/observations'.*without an 'observation'"):
        minari.read_minari(write_minari(tmp_path / "m3", [goal]))
    with pytest.raises(DatasetError, match="no data/main_data.hdf5"):
        registry.load_flat(tmp_path)
    root = write_minari(tmp_path / "m4", [ep])
    (root / "data" / "metadata.json").write_text("{not json")
    with pytest.raises(DatasetError, match=r"metadata\.json.*not valid JSON"):
        minari.read_minari(root)


# --------------------------------------------------------------------------- CLI


def _cli(*args):
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run(
        [sys.executable, "-m", "mjx_edp.data", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )


def test_info_cli(tmp_path):
    arrays = episodes_arrays([5, 4, 2], ["timeout", "terminal", None])
    arrays["rewards"][:] = 100.0
    good = d4rl.write_d4rl_hdf5(
        tmp_path / "good.hdf5", arrays, {"env": "hopper", "dataset_name": "hopper-medium"}
    )
    bad_arrays = dict(arrays, actions=_set((2, 0), 7.0)(arrays["actions"]))
    bad = write_raw(tmp_path / "bad.hdf5", bad_arrays)
    ok = _cli("info", str(good))
    assert ok.returncode == 0, ok.stderr
    out = json.loads(ok.stdout)  # exactly one JSON object on stdout
    assert out["name"] == "hopper-medium" and out["env"] == "hopper"
    assert (out["rows"], out["transitions"], out["episodes"], out["unfinished_tail_steps"]) == (
        11,
        11,
        2,
        2,
    )
    assert (out["obs_dim"], out["act_dim"], out["terminals"], out["timeouts"]) == (11, 3, 1, 1)
    assert out["reward_sum"] == pytest.approx(1100.0)
    assert out["mean_episode_return"] == pytest.approx(450.0)
    assert out["normalized_score"] == pytest.approx(100 * (450 + 20.272305) / (3234.3 + 20.272305))
    assert out["metadata"]["env"] == "hopper"
    err = _cli("info", str(bad))
    assert err.returncode == 1 and err.stdout == ""
    lines = err.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err.stderr, err.stderr
    assert str(bad) in lines[0] and "'actions'" in lines[0] and "outside [-1, 1]" in lines[0]
