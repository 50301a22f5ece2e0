"""`python -m mjx_edp.train` end to end in a subprocess: a Hydra `-m` sweep of two tiny runs, and
bad input ending with one line, a non-zero exit status and no traceback."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from test_train_support import write_tiny_dataset

TINY = [
    "env=hopper",
    "algo=edp_iql",
    "algo.hidden=[32,32]",
    "algo.batch_size=32",
    "env.episode_length=20",
    "train.steps=20",
    "train.chunk=10",
    "eval.every=20",
    "eval.episodes=4",
    "sampling.num_candidates=4",
    "progress=false",
]


def _run(args, cwd, timeout=300):
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env.setdefault(
        "JAX_COMPILATION_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".jax_cache")
    )
    return subprocess.run(
        [sys.executable, "-m", "mjx_edp.train", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_tiny_dataset(tmp_path_factory.mktemp("data") / "hopper-tiny.hdf5")


@pytest.mark.slow  # a Hydra multirun in a subprocess; the CLI's parse errors and the in-process
# train -> checkpoint -> batched evaluation (test_eval.py) stay in the default run
def test_cli_sweep_end_to_end(dataset, tmp_path):
    r = _run(["-m", *TINY, f"dataset_path={dataset}", "runs_root=sweep", "seed=0,1"], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    runs = sorted((tmp_path / "sweep").iterdir())
    assert len(runs) == 2, runs
    seeds = set()
    for run in runs:
        cfg = json.loads((run / "config.json").read_text())["config"]
        seeds.add(cfg["seed"])
        assert cfg["algo"]["name"] == "edp_iql" and cfg["algo"]["hidden"] == [32, 32]
        assert cfg["eval"]["backend"] == "c"  # auto on CPU
        rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
        assert rows[-1]["step"] == 20 and "eval/normalized_score" in rows[-1]
        assert (run / "checkpoints" / "20").is_dir()
    assert seeds == {0, 1}
    assert not (tmp_path / "outputs").exists() and not (tmp_path / "multirun").exists()


@pytest.mark.parametrize(
    "args, message",
    [
        (["train.steps=abc"], "train.steps='abc': expected int"),
        (["eval.episodes=-3"], "eval.episodes=-3: must be a positive integer"),
        (["algo=edp_xyz"], "edp_xyz"),
        (["dataset=hopper-perfect", "dataset_path=null"], "unknown dataset 'hopper-perfect'"),
        (["dataset_path=/no/such/file.hdf5"], "file not found"),
        (["env=walker2d", "dataset=walker2d-medium"], "has observations/actions of width 11/3"),
    ],
)
def test_cli_bad_input_one_line_no_traceback(dataset, tmp_path, args, message):
    r = _run([*TINY, f"dataset_path={dataset}", "run_dir=run", *args], tmp_path, timeout=120)
    assert r.returncode != 0
    assert "Traceback" not in r.stderr + r.stdout
    assert message in r.stderr, r.stderr[-2000:]
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_cli_sigkill_then_same_command_resumes_to_equal_metrics(dataset, tmp_path):
    """A real kill -9 in the middle of a run; the same command again finishes it, and the metrics
    equal an uninterrupted run's (timings aside)."""
    import signal
    import time

    from test_train_support import without_timing

    from mjx_edp.run.sinks import read_metrics

    args = [*TINY, f"dataset_path={dataset}", "train.steps=1000", "eval.every=40"]
    ref = _run([*args, "run_dir=ref"], tmp_path)
    assert ref.returncode == 0, ref.stderr[-2000:]
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    proc = subprocess.Popen(
        [sys.executable, "-m", "mjx_edp.train", *args, "run_dir=killed"],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.time() + 240
        while time.time() < deadline and not (tmp_path / "killed/checkpoints/40").is_dir():
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    steps = sorted(
        int(p.name) for p in (tmp_path / "killed/checkpoints").iterdir() if p.name.isdigit()
    )
    assert steps and steps[-1] < 1000, steps  # killed in the middle
    again = _run([*args, "run_dir=killed"], tmp_path)
    assert again.returncode == 0, again.stderr[-2000:]
    assert without_timing(read_metrics(tmp_path / "killed")) == without_timing(
        read_metrics(tmp_path / "ref")
    )


@pytest.mark.slow  # 18 s; the loop's NaN stop: test_train.py::test_nan_loss_stops_and_keeps_last_good_checkpoint
def test_cli_nan_loss_exit_status_and_message(tmp_path):
    data = write_tiny_dataset(tmp_path / "huge.hdf5", episodes=4, horizon=20, reward_scale=1e37)
    # raw rewards: the IQL preset's return-range normalization would scale the overflow away
    raw = "algo.reward_normalization=none"
    r = _run([*TINY, raw, f"dataset_path={data}", "run_dir=run"], tmp_path)
    assert r.returncode == 3
    assert "Traceback" not in r.stderr + r.stdout
    assert "non-finite loss" in r.stderr and "no checkpoint had been written yet" in r.stderr
    assert not list((tmp_path / "run" / "checkpoints").glob("[0-9]*"))
