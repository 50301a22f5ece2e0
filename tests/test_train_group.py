"""Several datasets of one env in one compiled program (`train_cells`, issue 6): each cell's run
directory equals its solo run's (metrics, every checkpoint leaf) to float32 rounding (`group.py`
says why not bit for bit); run_info names the runs that shared the program; a killed group
resumes together (bit for bit), a cell of it resumes alone, and cells that cannot share a program
(other settings, other resume steps) are refused before anything is written."""

from __future__ import annotations

import json
import shutil

import jax
import numpy as np
import pytest
from test_train_support import tiny_config, without_timing, write_tiny_dataset

from mjx_edp.data.dataset import Transitions, sample_batch
from mjx_edp.train import checkpoint as ck
from mjx_edp.train import group
from mjx_edp.train.config import ConfigError
from mjx_edp.train.loop import train, train_cells
from mjx_edp.train.sinks import read_metrics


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
    grouped = train_cells(cfgs("group"))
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
        assert s["runs_in_program"] == 4 and s["cells_in_program"] == 2
        assert s["shared_with"] == [str(other)]
        assert s["parallel"]["eval"]["mesh"]["seeds"] == 1  # one CPU device
    s = json.loads((solo[0] / "run_info.json").read_text())["sessions"][-1]
    assert (s["runs_in_program"], s["cells_in_program"], s["shared_with"]) == (2, 1, [])


def test_group_resumes_together_and_a_cell_resumes_alone(runs):
    root, cfgs, solo, grouped = runs

    def kill_at_30(step):
        if step == 30:  # metrics of step 30 written, the last checkpoint is step 20's
            raise _Kill

    killed = cfgs("killed")
    with pytest.raises(_Kill):
        train_cells(killed, on_chunk=kill_at_30)
    for c in killed:
        shutil.copytree(c.run_dir, f"{c.run_dir}-alone")
    for g, again in zip(grouped, train_cells(killed), strict=True):  # the same command again
        _same_run(g, again, exact=True)
        info = json.loads((again / "run_info.json").read_text())
        assert [x["from_step"] for x in info["sessions"]] == [0, 20]
    # One cell of the killed group resumes alone: the same run again.
    alone = [tiny_config(c.dataset_path, f"{c.run_dir}-alone", algo={"name": "td3bc"},
                         num_seeds=2) for c in killed]  # fmt: skip
    _same_run(solo[0], train(alone[0]), exact=False)
    # Now the two cells' last checkpoints differ (40 and 20): not one program.
    with pytest.raises(ConfigError, match="resume from one step.*at 40.*at 20"):
        train_cells(alone)
    assert ck.Checkpointer(alone[1].run_dir, read_only=True).steps() == [20]  # untouched


def test_cells_that_differ_are_refused(runs):
    root, cfgs, *_ = runs
    a, b = cfgs("refused")
    with pytest.raises(ConfigError, match="cannot share one program.*num_seeds: 2 -> 1"):
        train_cells([a, tiny_config(b.dataset_path, b.run_dir, algo={"name": "td3bc"})])
    with pytest.raises(ConfigError, match="own run directories"):
        train_cells([a, tiny_config(b.dataset_path, a.run_dir, algo={"name": "td3bc"},
                                    num_seeds=2)])  # fmt: skip
    assert not (root / "refused").exists()  # nothing written
