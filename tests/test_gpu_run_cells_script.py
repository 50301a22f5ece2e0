"""scripts/gpu/run_cells.sh, the GPU machine's results job, run here on CPU: bad selections fail
before anything runs, and two "+"-separated selections run as two runner processes whose
summaries both come back in metrics.tar.gz."""

from __future__ import annotations

import os
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest
from test_train_support import write_tiny_dataset

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "gpu" / "run_cells.sh"


def run_script(tmp_path: Path, *args: str, extra: str = "") -> subprocess.CompletedProcess:
    env = os.environ | {
        "OUT": str(tmp_path / "out"),
        "METRICS": str(tmp_path / "metrics"),
        "RUNS_ROOT": str(tmp_path / "runs"),
        "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "jax_cache"),
        "EXTRA": extra,
        "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}",  # python3 = this venv's
    }
    return subprocess.run(
        ["bash", str(SCRIPT), *args], cwd=ROOT, env=env, capture_output=True, text=True
    )


def test_bad_selections_fail_before_anything_runs(tmp_path):
    r = run_script(tmp_path, "locomotion", "10", "200", "hopper-medium", "td3bc", "+")
    assert r.returncode == 2 and "empty selection" in r.stderr
    r = run_script(tmp_path, "locomotion", "10", "200", "hopper-nope")
    assert r.returncode != 0 and "hopper-nope" in r.stderr and "algorithms" in r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "runs").exists()


def test_a_detached_run_is_waited_for_and_says_how_it_ended(tmp_path):
    """DETACH=1 returns at once; wait_cells.sh returns when the run has ended, with its status
    (here a bad selection's 2), or 4 while it still runs."""
    out = tmp_path / "out"
    env = os.environ | {
        "OUT": str(out),
        "DETACH": "1",
        "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}",  # python3 = this venv's
    }
    r = subprocess.run(["bash", str(SCRIPT), "locomotion", "10", "200", "hopper-nope"], cwd=ROOT,
                       env=env, capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0 and "wait_cells.sh" in r.stdout
    wait = [str(ROOT / "scripts" / "gpu" / "wait_cells.sh"), str(out)]
    w = subprocess.run(["bash", *wait, "120"], capture_output=True, text=True)
    assert w.returncode == 2 and "exit 2" in w.stdout
    assert "hopper-nope" in (out / "run_cells.out").read_text()
    (out / "done").unlink()  # as while a run goes on
    w = subprocess.run(["bash", *wait, "0"], capture_output=True, text=True)
    assert w.returncode == 4 and "still running" in w.stdout


@pytest.mark.slow  # 47 s; test_bad_selections_... checks the selections' parsing in the default run
def test_two_selections_run_side_by_side(tmp_path, monkeypatch):
    data = tmp_path / "data"
    for name in ("hopper-medium", "hopper-medium-replay", "hopper-expert"):
        write_tiny_dataset(data / f"{name}.hdf5", episodes=4, horizon=30)
    monkeypatch.setenv("MJX_EDP_DATA_DIR", str(data))
    monkeypatch.setenv("D4RL_DATASET_DIR", str(tmp_path / "no-d4rl"))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "no-minari"))
    extra = (
        f"--eval-every 20 --episodes 2 --seeds 2 --metrics {tmp_path / 'metrics'} "
        "--set train.chunk=10 --set algo.hidden=[32,32] --set algo.batch_size=32 "
        "--set env.episode_length=20"
    )
    # ALSO_GENERATE skips a dataset already cached (hopper-expert) or in the command's own list
    monkeypatch.setenv("ALSO_GENERATE", "hopper-expert hopper-medium")
    r = run_script(
        tmp_path, "locomotion", "600", "20", "hopper-medium", "td3bc", "+",
        "hopper-medium-replay", "td3bc", extra=extra,
    )  # fmt: skip
    log = r.stdout + r.stderr
    assert r.returncode == 0, log
    assert "runner 1 exit 0" in log and "runner 2 exit 0" in log
    assert "runner 1 starts after" in log and "runner 2 starts after" in log
    assert "260 s of it kept for the evaluation" in log  # EVAL_RESERVE's default for 2 runners
    assert "hopper-expert: already generated" in log
    assert "hopper-medium: already generated" not in log and "background generation" not in log
    assert "[1] [1/1] locomotion/hopper-medium__td3bc: done" in log
    assert "[2] [1/1] locomotion/hopper-medium-replay__td3bc: done" in log
    with tarfile.open(tmp_path / "out" / "metrics.tar.gz") as tar:
        names = {Path(n).name for n in tar.getnames()}
    assert {"hopper-medium__td3bc.json", "hopper-medium-replay__td3bc.json"} <= names
