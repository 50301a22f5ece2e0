"""Small things a user meets first: a chunk that adapts to eval.every, no optional-backend noise
from mujoco-mjx, Hydra's own output-directory keys refused, and `data info --jsonl`."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mjx_edp.run.config import EvalSection, RunConfig, TrainSection, fitting_chunk

ROOT = Path(__file__).resolve().parents[1]


def _cli(module: str, args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    return subprocess.run(
        [sys.executable, "-m", module, *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def _config(chunk=None, every=None, steps=None, checkpoint_every=None) -> RunConfig:
    train = {"chunk": chunk, "steps": steps, "checkpoint_every": checkpoint_every}
    train = {k: v for k, v in train.items() if v is not None}
    ev = {} if every is None else {"every": every}
    return RunConfig(env=RunConfig().env, train=TrainSection(**train), eval=EvalSection(**ev))


# ------------------------------------------------------------------ train.chunk adapts


def test_eval_every_not_a_multiple_of_the_default_chunk_resolves():
    """`python -m mjx_edp.train env=hopper eval.every=200`: the default chunk (1000) does not
    divide 200, so the resolved chunk is 200 (and it divides train.steps too)."""
    cfg = RunConfig.from_dict({"env": {"name": "hopper"}, "eval": {"every": 200}})
    assert cfg.train.chunk == 1000
    resolved = cfg.resolve()
    chunk = resolved.train.chunk
    assert 200 % chunk == 0 and resolved.train.steps % chunk == 0
    assert chunk == 200
    assert resolved.resolve() == resolved  # idempotent
    assert resolved.eval.every == 200 and resolved.train.steps == cfg.train.steps


@pytest.mark.parametrize(
    "chunk, every, steps, checkpoint_every, expected",
    [
        (1000, 5000, 10_000, None, 1000),  # the defaults: unchanged
        (1000, 200, 10_000, None, 200),
        (64, 200, 10_000, None, 50),  # divisors of 200 up to 64: 50 is the largest
        (1000, 750, 3000, 1500, 750),
        (1000, 5000, 10_000, 1200, 200),  # gcd(5000, 1200, 10000) = 200
        (1000, 5000, 10_500, None, 500),  # the last step, too, falls between chunks
        (7, 5000, 10_000, None, 5),
        (300, 600, 1200, None, 300),  # already a divisor: kept
    ],
)
def test_chunk_is_the_largest_common_divisor_up_to_train_chunk(
    chunk, every, steps, checkpoint_every, expected
):
    cfg = _config(chunk, every, steps, checkpoint_every).resolve()
    assert cfg.train.chunk == expected
    intervals = (every, checkpoint_every or every, steps)
    brute = max(d for d in range(1, chunk + 1) if all(n % d == 0 for n in intervals))
    assert cfg.train.chunk == brute


def test_fitting_chunk_keeps_a_chunk_that_divides_and_matches_brute_force():
    """A chunk that already divides every interval is kept as given: configs valid before give
    the same compiled chunks, so the same keys and metrics for the same seeds."""
    rng = np.random.default_rng(0)
    for _ in range(300):
        chunk = int(rng.integers(1, 400))
        intervals = [int(rng.integers(1, 2000)) for _ in range(3)]
        brute = max(d for d in range(1, chunk + 1) if all(n % d == 0 for n in intervals))
        assert fitting_chunk(chunk, intervals) == brute
        multiples = [chunk * int(rng.integers(1, 20)) for _ in range(3)]
        assert fitting_chunk(chunk, multiples) == chunk


def test_non_positive_chunk_is_still_an_error():
    from mjx_edp.run.config import ConfigError

    with pytest.raises(ConfigError, match="train.chunk=0: must be a positive integer"):
        _config(chunk=0).resolve()
    with pytest.raises(ConfigError, match="eval.every=-5: must be a positive integer"):
        _config(every=-5).resolve()


# ------------------------------------------------------------------ no "Failed to import warp"


def test_cli_prints_nothing_about_the_optional_warp_backend(tmp_path):
    """mujoco-mjx prints "Failed to import warp: ..." when it imports its optional Warp backend;
    the package keeps that off the user's terminal."""
    r = _cli("mjx_edp.envs", ["--help"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "usage" in r.stdout
    assert "warp" not in (r.stdout + r.stderr).lower(), r.stdout + r.stderr


# ------------------------------------------------------------------ hydra.run.dir refused


def test_hydra_run_dir_is_refused_before_anything_runs(tmp_path):
    r = _cli("mjx_edp.train", ["env=hopper", "hydra.run.dir=elsewhere/run"], tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "hydra.run.dir" in lines[0] and "run_dir=" in lines[0]
    assert list(tmp_path.iterdir()) == []  # neither Hydra's directory nor a run was made


def test_hydra_dir_keys_and_what_to_set_instead():
    from mjx_edp.train.__main__ import hydra_dir_error

    assert hydra_dir_error(["env=hopper", "run_dir=runs/a", "train.steps=20"]) is None
    assert "run_dir=DIR" in hydra_dir_error(["hydra.run.dir=x"])
    assert "run_dir=DIR" in hydra_dir_error(["++hydra.run.dir=x"])
    assert "runs_root=DIR" in hydra_dir_error(["-m", "seed=0,1", "hydra.sweep.dir=x"])
    assert "name=" in hydra_dir_error(["hydra.sweep.subdir=${seed}"])


def test_algo_keys_the_agent_has_not_are_named_before_hydra():
    from mjx_edp.train.__main__ import algo_key_error

    assert algo_key_error(["algo=td3bc", "algo.alpha=3", "algo.hidden=[64]"]) is None
    assert algo_key_error(["algo.eta=0.5"]) is None  # auto: EDP's field
    msg = algo_key_error(["env=walker2d", "algo=td3bc", "+algo.eta=1"])
    assert msg.startswith("algo.eta: no field of algo=td3bc's config") and "algo.alpha" in msg
    assert algo_key_error(["-m", "algo=td3bc,edp_td3", "algo.eta=1"]) is None  # a sweep: Hydra's
    assert algo_key_error(["algo=edp_td3", "algo.sampling.method=dpm_solver_pp_2m"]) is None
    msg = algo_key_error(["algo=edp_td3", "algo.sampling.steps=3"])
    assert msg.startswith("algo.sampling.steps: no field") and "algo.sampling.nfe" in msg


# ------------------------------------------------------------------ data info --jsonl


def test_data_info_jsonl_prints_one_line(tmp_path, monkeypatch, capsys):
    from mjx_edp.data import d4rl
    from mjx_edp.data.__main__ import info, main

    for var in ("D4RL_DATASET_DIR", "MINARI_DATASETS_PATH", "MJX_EDP_DATA_DIR"):
        monkeypatch.setenv(var, str(tmp_path / "locations" / var))
    n = 12
    rng = np.random.default_rng(0)
    terminals = np.zeros(n, bool)
    timeouts = np.zeros(n, bool)
    terminals[4], timeouts[9] = True, True
    arrays = {
        "observations": rng.normal(size=(n, 11)).astype(np.float32),
        "actions": rng.uniform(-1, 1, (n, 3)).astype(np.float32),
        "rewards": np.ones(n, np.float32),
        "terminals": terminals,
        "timeouts": timeouts,
    }
    path = d4rl.write_d4rl_hdf5(tmp_path / "tiny.hdf5", arrays, {"env": "hopper"})
    expected = json.loads(json.dumps(info(str(path))))

    assert main(["info", str(path), "--jsonl"]) == 0
    out = capsys.readouterr().out
    assert out.endswith("\n") and out.count("\n") == 1  # one line
    assert json.loads(out) == expected

    assert main(["info", str(path)]) == 0  # the default stays indented
    pretty = capsys.readouterr().out
    assert pretty.count("\n") > 1 and json.loads(pretty) == expected
