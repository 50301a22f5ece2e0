"""Several datasets of one env in one compiled program (`train_group`): each cell's run
directory equals its solo run's (metrics, every checkpoint leaf) to float32 rounding (`group.py`
says why not bit for bit); run_info names the runs that shared the program; a killed group
resumes together (bit for bit), a cell of it resumes alone, and cells that cannot share a program
(other settings, other resume steps) are refused before anything is written."""

from __future__ import annotations

import dataclasses
import json
import shutil

import jax
import numpy as np
import pytest
from test_train_support import tiny_config, without_timing, write_tiny_dataset

from mjx_edp.data.dataset import Transitions, sample_batch
from mjx_edp.experiments import group
from mjx_edp.experiments.group import train_group
from mjx_edp.run import checkpoint as ck
from mjx_edp.run.config import ConfigError
from mjx_edp.run.sinks import read_metrics
from mjx_edp.train.loop import train


class _Kill(Exception):
    pass


def _same_run(a, b, exact: bool) -> None:
    """Two run directories hold the same run: metrics (timing aside) and every checkpoint leaf,
    exactly or to float32 rounding (the tolerances of tests/test_parallel.py)."""
    ma, mb = without_timing(read_metrics(a)), without_timing(read_metrics(b))
    assert [r.keys() for r in ma] == [r.keys() for r in mb] and len(ma) == 4
    if exact:
        assert ma == mb
    for ra, rb in zip(ma, mb, strict=True):
        assert ra == {k: pytest.approx(v, rel=1e-5, abs=1e-6) for k, v in rb.items()}
    sa, sb = ck.Checkpointer(a, read_only=True).steps(), ck.Checkpointer(b, read_only=True).steps()
    assert sa == sb == [20, 40]
    for step in sa:
        pa, pb = ck.load_policy(a, step), ck.load_policy(b, step)
        la, lb = jax.tree.leaves(pa.state), jax.tree.leaves(pb.state)
        assert len(la) == len(lb) > 10
        for x, y in zip(la, lb, strict=True):
            if exact:
                np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(pa.meta["eval_history"], pb.meta["eval_history"], rtol=1e-5)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two hopper datasets of different sizes; TD3+BC (it normalizes by each dataset's stats),
    2 seeds: both solo, then both in one program."""
    root = tmp_path_factory.mktemp("group")
    data = [
        write_tiny_dataset(root / "hopper-a.hdf5", episodes=8, horizon=40, seed=0),
        write_tiny_dataset(root / "hopper-b.hdf5", episodes=5, horizon=30, seed=1),
    ]

    def cfgs(where: str):
        return [
            tiny_config(d, root / where / d.stem, algo={"name": "td3bc"}, num_seeds=2) for d in data
        ]

    solo = [train(c) for c in cfgs("solo")]
    grouped = train_group(cfgs("group"))
    return root, cfgs, solo, grouped


def test_sample_rows_draws_as_sample_batch():
    """The same key gives the same rows of a dataset alone and inside the group's rows."""
    rng = np.random.default_rng(0)

    def data(n):
        x = rng.normal(size=(n, 3)).astype(np.float32)
        z = np.zeros(n, np.float32)
        return Transitions(x, x[:, :2], z, x, z, z)

    parts = [data(7), data(13), data(5)]
    rows = group.concat_datasets(parts)
    assert rows.start.tolist() == [0, 7, 20] and rows.size.tolist() == [7, 13, 5]
    key = jax.random.PRNGKey(3)
    for d, part in enumerate(parts):
        one = group.DatasetRows(rows.rows, rows.start[d], rows.size[d])
        got = jax.jit(group.sample_rows, static_argnums=2)(one, key, 64)
        want = sample_batch(part, key, 64)
        np.testing.assert_array_equal(np.asarray(got.obs), np.asarray(want.obs))


def test_grouped_cells_equal_their_solo_runs(runs):
    _, _, solo, grouped = runs
    assert [p.name for p in grouped] == ["hopper-a", "hopper-b"]
    for s, g in zip(solo, grouped, strict=True):
        _same_run(s, g, exact=False)
        assert (g / "learning_curve.png").is_file()
    # The datasets differ, so the cells trained differently (not one run copied).
    a, b = (ck.load_policy(g).state for g in grouped)
    assert not np.array_equal(np.asarray(a.obs_mean), np.asarray(b.obs_mean))


def test_run_info_names_the_runs_that_shared_the_program(runs):
    _, _, solo, grouped = runs
    for g, other in ((grouped[0], grouped[1]), (grouped[1], grouped[0])):
        s = json.loads((g / "run_info.json").read_text())["sessions"][-1]
        assert s["runs_in_program"] == 4 and s["members_in_program"] == 2
        assert s["shared_with"] == [str(other)]
        assert s["parallel"]["eval"]["mesh"]["seeds"] == 1  # one CPU device
    s = json.loads((solo[0] / "run_info.json").read_text())["sessions"][-1]
    assert (s["runs_in_program"], s["members_in_program"], s["shared_with"]) == (2, 1, [])


def test_group_resumes_together_and_a_cell_resumes_alone(runs):
    root, cfgs, solo, grouped = runs

    def kill_at_30(step):
        if step == 30:  # metrics of step 30 written, the last checkpoint is step 20's
            raise _Kill

    killed = cfgs("killed")
    with pytest.raises(_Kill):
        train_group(killed, on_chunk=kill_at_30)
    for c in killed:
        shutil.copytree(c.run_dir, f"{c.run_dir}-alone")
    for g, again in zip(grouped, train_group(killed), strict=True):  # the same command again
        _same_run(g, again, exact=True)
        info = json.loads((again / "run_info.json").read_text())
        assert [x["from_step"] for x in info["sessions"]] == [0, 20]
    # One cell of the killed group resumes alone: the same run again.
    alone = [tiny_config(c.dataset_path, f"{c.run_dir}-alone", algo={"name": "td3bc"},
                         num_seeds=2) for c in killed]  # fmt: skip
    _same_run(solo[0], train(alone[0]), exact=False)
    # Now the two cells' last checkpoints differ (40 and 20): not one program.
    with pytest.raises(ConfigError, match="resume from one step.*at 40.*at 20"):
        train_group(alone)
    assert ck.Checkpointer(alone[1].run_dir, read_only=True).steps() == [20]  # untouched


def test_cells_that_differ_are_refused(runs):
    root, cfgs, *_ = runs
    a, b = cfgs("refused")
    with pytest.raises(ConfigError, match="cannot share one program.*num_seeds: 2 -> 1"):
        train_group([a, tiny_config(b.dataset_path, b.run_dir, algo={"name": "td3bc"})])
    with pytest.raises(ConfigError, match="own run directories"):
        train_group([a, tiny_config(b.dataset_path, a.run_dir, algo={"name": "td3bc"},
                                    num_seeds=2)])  # fmt: skip
    assert not (root / "refused").exists()  # nothing written


def _td3_and_bc(tmp_path):
    data = [
        write_tiny_dataset(tmp_path / "hopper-a.hdf5", episodes=4, horizon=30, seed=0),
        write_tiny_dataset(tmp_path / "hopper-b.hdf5", episodes=3, horizon=30, seed=1),
    ]
    names = ("edp_td3", "diffusion_bc")
    cfgs = [
        tiny_config(d, tmp_path / n, algo={"name": n}, num_seeds=2, train={"chunk": 5}).resolve()
        for d, n in zip(data, names, strict=True)
    ]
    return data, cfgs


def test_edp_td3_and_diffusion_bc_are_one_program_the_other_edp_algorithms_not(tmp_path):
    """EDP-TD3 and diffusion BC differ only in eta (1 / 0): one training program with eta traced
    per run, and one evaluation program; EDP-CRR computes something else."""
    from mjx_edp.eval import batch

    data, cfgs = _td3_and_bc(tmp_path)
    assert group.program_identity(cfgs[0]) == group.program_identity(cfgs[1])
    assert batch.program_key(cfgs[0]) == batch.program_key(cfgs[1])
    crr = tiny_config(data[0], tmp_path / "crr", algo={"name": "edp_crr"}, num_seeds=2).resolve()
    assert group.program_identity(crr) != group.program_identity(cfgs[0])
    assert batch.program_key(crr) != batch.program_key(cfgs[0])
    with_lr = tiny_config(data[0], tmp_path / "lr", algo={"name": "diffusion_bc",
                          "lr": 1e-4}, num_seeds=2).resolve()  # fmt: skip
    assert group.program_identity(with_lr) != group.program_identity(cfgs[0])
    layout = group.Group(tuple(cfgs))
    assert layout.member_etas == (1.0, 0.0) and layout.etas.tolist() == [1, 1, 0, 0]
    assert group.Group((cfgs[1], cfgs[1])).etas is None  # one eta: the config's constant
    # what the report's "Still to run" gives one selection
    from mjx_edp.experiments.report import SHARED_PROGRAM

    for a, b in SHARED_PROGRAM.items():
        pair = [dataclasses.replace(c, algo=dataclasses.replace(c.algo, name=n))
                for c, n in zip(cfgs, (a, b), strict=True)]  # fmt: skip
        assert group.program_identity(pair[0]) == group.program_identity(pair[1])


@pytest.mark.slow
def test_edp_td3_and_diffusion_bc_share_one_program_run_for_run(tmp_path):
    """Each cell's chunks in the shared program equal its solo program's, diffusion BC's too
    (whose solo program skips the improvement term), and it logs what its solo run logs."""
    from mjx_edp.agents import edp
    from mjx_edp.data import catalog
    from mjx_edp.run import setup
    from mjx_edp.train.program import make_train

    data, cfgs = _td3_and_bc(tmp_path)
    layout = group.Group(tuple(cfgs))
    shapes = catalog.ENVS["hopper"]
    dims = (shapes.obs_dim, shapes.act_dim)
    sets = [setup.load_dataset(c, *dims)[0] for c in cfgs]
    stats = [setup.obs_stats(t) for t in sets]

    def two_chunks(train_fns, init_args, data):
        init, chunk = train_fns
        ts = jax.jit(init)(*init_args)
        chunk = jax.jit(chunk)
        ts, _ = chunk(ts, data)
        return chunk(ts, data)

    whole = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    ts, metrics = two_chunks(
        layout.make_train(setup.build_agent(cfgs[0]), *dims),
        layout.init_args(stats),
        layout.data(sets, whole),
    )
    metrics = jax.device_get(metrics)
    assert metrics.pop("finite")
    for d, c in enumerate(cfgs):
        solo = group.layout((c,))
        solo_ts, solo_metrics = two_chunks(
            make_train(c, setup.build_agent(c), *dims), solo.init_args([stats[d]]),
            solo.data([sets[d]], whole),
        )  # fmt: skip
        mine = layout.member_metrics(metrics, d)
        solo_metrics = jax.device_get(solo_metrics)
        assert solo_metrics.pop("finite")
        assert sorted(mine) == sorted(solo_metrics)
        for k in mine:
            np.testing.assert_allclose(mine[k], solo_metrics[k], rtol=1e-5, atol=1e-6)
        leaves = jax.tree.leaves(layout.member_state(ts, d).agent)
        solo_leaves = jax.tree.leaves(solo_ts.agent)
        assert len(leaves) == len(solo_leaves) > 10
        for x, y in zip(leaves, solo_leaves, strict=True):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-6)
    assert "train/pi_loss" in layout.member_metrics(metrics, 0)
    assert not set(edp.IMPROVEMENT_METRICS) & set(layout.member_metrics(metrics, 1))
