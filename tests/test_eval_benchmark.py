"""benchmarks/eval_throughput.py runs end to end on a tiny size and reports both ways."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load_script(relpath: str):
    """A benchmark or script of the repo as a module (they are not part of the package)."""
    spec = importlib.util.spec_from_file_location(Path(relpath).stem, ROOT / relpath)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _run_benchmark(relpath: str, args: list[str], tmp_path: Path) -> dict:
    """`main(args --out FILE)` of a benchmark script; what it returns is what it wrote."""
    out = tmp_path / "bench.json"
    result = _load_script(relpath).main([*args, "--out", str(out)])
    assert json.loads(out.read_text()) == json.loads(json.dumps(result))
    return result


@pytest.mark.slow
def test_eval_throughput_benchmark_smoke(tmp_path):
    args = ["--episodes", "3,6", "--horizon", "3", "--candidates", "2", "--nfe", "3"]
    args += ["--sequential-steps", "5", "--repeats", "1"]
    result = _run_benchmark("benchmarks/eval_throughput.py", args, tmp_path)
    assert [r["episodes"] for r in result["batched"]] == [3, 6]
    assert result["sequential"]["env_steps"] == 5 and result["policy_flops"] > 0
    for row in result["batched"]:
        assert 0 < row["env_steps"] <= row["episodes"] * 3
        assert row["env_steps_per_s"] > 0 and row["ratio_vs_sequential"] > 0
    assert result["cpu_ratio_bound_at_roofline"] > 0  # the ceiling of batching on this CPU


@pytest.mark.slow
def test_grouped_training_benchmark_smoke(tmp_path):
    bench = _load_script("benchmarks/grouped_training.py")
    out = tmp_path / "bench.json"
    args = ["--agent", "td3bc", "--seeds", "1", "--datasets", "2", "--chunk", "2", "--chunks", "1"]
    assert bench.main(args + ["--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["solo"]["runs"] == 1 and result["grouped"]["runs"] == 2
    assert result["ratio_total_rate"] > 0 and result["grouped"]["compile_s"] > 0
    assert bench.main(["--datasets", "4"]) == 2  # only three dataset sizes are defined
    assert bench.main(args + ["--with-diffusion-bc"]) == 2  # its pair is EDP-TD3's
    args = ["--seeds", "1", "--datasets", "1", "--chunk", "2", "--chunks", "1"]
    assert bench.main(args + ["--with-diffusion-bc", "--out", str(out)]) == 0
    two = json.loads(out.read_text())["two_algorithms"]
    assert two["one_program"]["runs"] == two["edp_td3"]["runs"] + two["diffusion_bc"]["runs"] == 2
    assert two["ratio_total_rate"] > 0


def test_speed_tables_render_the_committed_results(tmp_path):
    """Every committed benchmark JSON is a table of docs/benchmarks.md with its date and command,
    and the committed page is the script's output."""
    tables = _load_script("scripts/speed_tables.py")
    for kind in ("cpu", "gpu"):
        assert tables.tables(kind)  # each has at least one committed result
    out = tmp_path / "benchmarks.md"
    assert tables.main(["--out", str(out)]) == 0
    text = out.read_text()
    assert text == (ROOT / "docs" / "benchmarks.md").read_text()  # regenerated = committed
    results = ROOT / "benchmarks" / "results"
    assert not list(results.glob("*.log"))  # results only: run logs are not committed
    for path in sorted(results.glob("*.json")):
        result = json.loads(path.read_text())
        assert result["date"] and result["command"], path.name
        assert f"[`{path.name}`]" in text, f"{path.name} has no table (speed_tables.TABLES)"
    assert "Grouped training" in tables.tables("cpu")
    assert "side by side in one run" in text and "Compile time is timed apart" in text


@pytest.mark.slow
def test_checkpoint_batching_benchmark_smoke(tmp_path):
    """Both ways evaluate the same policies on the same episodes: the same env steps."""
    args = ["--agent", "td3bc", "--env", "hopper", "--checkpoints", "3", "--seeds", "2"]
    args += ["--episodes", "4", "--horizon", "3"]
    result = _run_benchmark("benchmarks/checkpoint_batching.py", args, tmp_path)
    assert result["same_env_steps"] and result["env_steps"] == 3 * 2 * 4 * 3
    assert result["policies_per_evaluation"] == 2 and result["ratio_loop_over_batched"] > 0


@pytest.mark.slow
def test_determinism_benchmark_smoke(tmp_path):
    """Both modes run in their own process; on CPU two identical calls agree to the bit."""
    args = ["--envs", "hopper", "--envs-per-call", "4", "--horizon", "3"]
    result = _run_benchmark("benchmarks/determinism.py", args, tmp_path)
    row = result["envs"]["hopper"]
    for mode in ("default", "deterministic"):
        assert row[mode]["episodes"] == 4 and row[mode]["episodes_differing"] == 0
        assert row[mode]["max_qpos_diff"] == 0.0 and row[mode]["steps_per_s"] > 0
    assert row["speed_ratio"] > 0


@pytest.mark.slow
def test_compile_cache_benchmark_smoke(tmp_path, monkeypatch):
    """Four ways, each in its own process, each evaluating the same programs in turn."""
    monkeypatch.setenv("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")  # tiny programs too
    args = ["--algo", "td3bc", "--backend", "c", "--programs", "2", "--checkpoints", "2"]
    args += ["--seeds", "1", "--episodes", "2", "--horizon", "3"]
    result = _run_benchmark("benchmarks/compile_cache.py", args, tmp_path)
    assert set(result["ways"]) == {"no_cache", "cache_no_clear", "cache", "warm_cache"}
    for way in result["ways"].values():
        assert len(way) == 2 and all(p["compile_s"] > 0 and p["run_s"] > 0 for p in way)
    assert set(result["cache_entries"]) == {"cache_no_clear", "cache"}
    assert (
        result["policies_per_program"] == 2
        and result["ratio_later_compile_no_cache_over_cache"] > 0
    )
