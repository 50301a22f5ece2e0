"""Several devices (`mjx_edp.parallel`): a tiny 4-seed run trained and evaluated on 1 and on 4
XLA host devices in one subprocess (`tests/parallel_run.py`: the device count is fixed when JAX
is imported) gives each seed the same parameters, metrics and per-episode returns (to float
rounding: XLA's kernels for a batch of 1 and of 4 seeds round differently, as they do between
`num_seeds=1` and `num_seeds=4` on one device); the run records its meshes; a
`jax.distributed` cluster of one process starts from the config keys. The device-count tests
are slow (`pytest -m slow`: one subprocess compiles the run for 1 and for 4 devices); so is the
check that two processes of 2 devices each on localhost (gloo) reproduce the one-process 4-device
run bit for bit. The mesh and config-key tests stay in the default run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mjx_edp.parallel import largest_divisor, make_mesh
from mjx_edp.run.config import ConfigError, ParallelSection, RunConfig

SCRIPT = Path(__file__).with_name("parallel_run.py")


def _env() -> dict:
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env.pop("XLA_FLAGS", None)
    env.setdefault(
        "JAX_COMPILATION_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".jax_cache")
    )
    return env


def _load(d: Path):
    return dict(np.load(d / "result.npz")), json.loads((d / "info.json").read_text())


@pytest.fixture(scope="module")
def four(tmp_path_factory):
    out = tmp_path_factory.mktemp("parallel")
    r = subprocess.run(
        [sys.executable, str(SCRIPT), "--devices", "4", "--out", str(out)],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return out, _load(out / "devices_1"), _load(out / "devices_4")


def _params(result):
    return {k: v for k, v in result.items() if k.startswith("param_")}


@pytest.mark.slow  # a subprocess on 1 and 4 XLA devices (about a minute on 2 cores)
def test_training_does_not_depend_on_device_count(four):
    _, (one, info1), (many, info4) = four
    p1, p4 = _params(one), _params(many)
    assert p1.keys() == p4.keys() and len(p1) > 10
    for k in p1:
        assert p1[k].shape[0] == 4  # 4 seeds
        np.testing.assert_allclose(p4[k], p1[k], rtol=1e-5, atol=1e-6, err_msg=k)
    m1, m4 = info1["metrics"], info4["metrics"]
    assert [r["step"] for r in m1] == [r["step"] for r in m4] == [10, 20]
    for r1, r4 in zip(m1, m4, strict=True):
        assert r1.keys() == r4.keys()
        for k in r1:
            assert r4[k] == pytest.approx(r1[k], rel=1e-5, abs=1e-6), k
    assert "eval/return" in m4[-1]  # the training-time evaluation, seeds split 4 ways


@pytest.mark.slow  # a subprocess on 1 and 4 XLA devices (about a minute on 2 cores)
def test_evaluation_does_not_depend_on_device_count(four):
    _, (one, info1), (many, info4) = four
    assert info1["batch_meshes"] == [{"seeds": 1, "episodes": 1}]
    assert info4["batch_meshes"] == [{"seeds": 1, "episodes": 4}]  # episodes split 4 ways
    np.testing.assert_array_equal(many["batch_lengths"], one["batch_lengths"])
    np.testing.assert_allclose(many["batch_returns"], one["batch_returns"], rtol=1e-5, atol=1e-5)
    assert one["batch_returns"].shape == (1, 1, 8)


@pytest.mark.slow  # a subprocess on 1 and 4 XLA devices (about a minute on 2 cores)
def test_meshes_and_run_info(four):
    _, (_, info1), (_, info4) = four
    assert info4["meshes"] == {
        "6x0": {"seeds": 3},  # 6 seeds on 4 devices: 3 used (a warning says so)
        "4x0": {"seeds": 4},
        "4x100": {"seeds": 4, "episodes": 1},
        "1x100": {"seeds": 1, "episodes": 4},
        "2x6": {"seeds": 2, "episodes": 2},
        "3x5": {"seeds": 3, "episodes": 1},
    }
    session = info4["run_info"]["sessions"][0]["parallel"]
    assert session["train"]["mesh"] == {"seeds": 4} and session["train"]["devices"] == 4
    assert session["eval"]["mesh"] == {"seeds": 4, "episodes": 1}
    assert session["train"]["processes"] == 1  # a jax.distributed cluster of one
    assert info4["run_info"]["device"]["count"] == 4
    one = info1["run_info"]["sessions"][0]["parallel"]  # parallel.devices=1 of 4 visible
    assert one["train"]["devices"] == 1 and one["train"]["visible_devices"] == 4


def test_largest_divisor_and_config_keys():
    assert [largest_divisor(n, 4) for n in (1, 2, 3, 4, 6, 8, 100, 7)] == [1, 2, 3, 4, 3, 4, 4, 1]
    assert largest_divisor(100, 8) == 5
    cfg = RunConfig.from_dict({"parallel": {"devices": 2, "num_processes": 2, "process_id": 1}})
    assert cfg.parallel == ParallelSection(devices=2, num_processes=2, process_id=1)
    assert cfg.parallel.wants_distributed and not ParallelSection(devices=8).wants_distributed
    assert "parallel" not in cfg.identity()  # a run resumes on another device count
    with pytest.raises(ConfigError, match="parallel.process_id"):
        RunConfig(parallel=ParallelSection(num_processes=2, process_id=2)).validate_basic()
    with pytest.raises(ConfigError, match="parallel.devices"):
        RunConfig(parallel=ParallelSection(devices=0)).validate_basic()
    with pytest.raises(ValueError, match="devices=2: 1 device"):  # the loop: a ConfigError
        make_mesh(4, devices=2)


@pytest.mark.slow
def test_two_processes_reproduce_one(four, tmp_path):
    """jax.distributed on localhost: 2 processes x 2 CPU devices, one shared run directory."""
    out, _, (many, info4) = four
    from parallel_run import free_port

    address = f"localhost:{free_port()}"
    procs = [
        subprocess.Popen(
            [sys.executable, str(SCRIPT), "--devices", "2", "--out", str(tmp_path)]
            + ["--dataset", str(out / "hopper-tiny.hdf5"), "--coordinator", address]
            + ["--processes", "2", "--process-id", str(i)],
            env=_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for i in range(2)
    ]
    try:
        logs = [p.communicate(timeout=300)[0] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    for p, log in zip(procs, logs, strict=True):
        assert p.returncode == 0, log[-3000:]
    got, info = _load(tmp_path / "devices_all")
    assert info["processes"] == 2 and info["device_count"] == 4
    for k, v in _params(many).items():
        np.testing.assert_array_equal(got[k], v, err_msg=k)
    assert info["metrics"] == info4["metrics"]
    assert info["run_info"]["sessions"][0]["parallel"]["train"]["processes"] == 2
