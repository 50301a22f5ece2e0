"""The experiment tables: the plans cover every cell of the paper's tables, the paper's numbers
are transcribed consistently, a tiny `run` writes summaries, skips finished cells and resumes an
interrupted one, evaluation cells (TD3+BC + EAS, C.4 ablations) re-evaluate saved checkpoints,
the report shows measured cells and "—" for the rest, and bad names fail with the choices."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
from test_train_support import write_tiny_dataset

from mjx_edp.agents import agent_names, td3bc
from mjx_edp.agents import config as agent_config
from mjx_edp.diffusion.samplers import SamplingConfig
from mjx_edp.eval import batch
from mjx_edp.experiments import paper, report, runner, tables, variants
from mjx_edp.experiments import summary as sm
from mjx_edp.experiments.__main__ import main
from mjx_edp.experiments.tables import Cell, PlanError
from mjx_edp.run import checkpoint as ck
from mjx_edp.run.config import ConfigError, parse_override
from mjx_edp.run.setup import build_agent, eval_sampling
from mjx_edp.run.sinks import read_metrics

CONF_ALGOS = set(agent_names())  # every `algo=` choice of the CLI

# A run that compiles and trains in seconds (tests/test_train_support.tiny_config's sizes).
TINY = (
    ("train.chunk", 10),
    ("algo.hidden", [32, 32]),
    ("algo.batch_size", 32),
    ("env.episode_length", 20),
    ("sampling.num_candidates", 4),
    ("sampling.nfe", 3),  # a short DPM-Solver chain compiles faster
)


# --------------------------------------------------------------------------- plans and data


def test_plans_cover_the_issue():
    loco = tables.TABLES["locomotion"]
    assert {(c.dataset, c.algo) for c in loco} == {
        (f"{e}-{q}", a)
        for e in ("hopper", "walker2d", "halfcheetah")
        for q in ("medium", "medium-replay", "medium-expert")
        for a in ("edp_td3", "edp_crr", "edp_iql", "td3bc", "diffusion_bc")
    }
    ant = tables.TABLES["antmaze"]
    assert len(ant) == 24 and {c.algo for c in ant} == {
        "edp_iql",
        "edp_td3",
        "edp_crr",
        "diffusion_bc",
    }
    assert {c.dataset for c in ant} == {
        "antmaze-umaze",
        "antmaze-umaze-diverse",
        "antmaze-medium-play",
        "antmaze-medium-diverse",
        "antmaze-large-play",
        "antmaze-large-diverse",
    }
    for c in loco + ant:  # training cells use algorithms that exist as configs
        assert c.kind == "train" and c.algo in CONF_ALGOS and c.table == c.family
    t6 = tables.TABLES["table6"]
    assert {c.algo for c in t6} == {"td3bc", "td3bc_eas", "edp_td3"}
    assert set(t6) - set(loco) == {c for c in t6 if c.algo == "td3bc_eas"}  # runs shared
    assert all(
        c.source == Cell("locomotion", c.dataset, "td3bc") for c in t6 if c.kind == "evaluate"
    )
    abl = tables.TABLES["ablations"]
    assert len(abl) == 9 * 8 and all(c.source_algo == "edp_td3" for c in abl)
    for d in tables.LOCOMOTION_DATASETS:
        got = [dict(c.sampling) for c in abl if c.dataset == d]
        assert sorted(g.get("policy_scale", -1) for g in got) == [-1] * 4 + [0.5, 1.0, 1.5, 2.0]
        assert sorted(g.get("init_noise_scale", -1) for g in got) == [-1] * 4 + [0, 0.25, 0.5, 1]
        assert all(g["num_candidates"] == 1 for g in got)
    # The samplers at 15 NFE, each with EAS-50 and one sample, on EDP-TD3's checkpoints of three
    # medium-expert datasets, a medium and a medium-replay one.
    smp = tables.TABLES["samplers"]
    assert len(smp) == 5 * 4 * 2 and all(c.source_algo == "edp_td3" for c in smp)
    assert {d.rsplit("-", 1)[-1] for d in tables.SAMPLER_DATASETS} >= {"expert", "medium", "replay"}
    for d in tables.SAMPLER_DATASETS:
        got = [dict(c.sampling) for c in smp if c.dataset == d]
        assert all(g["nfe"] == 15 for g in got)
        assert sorted(g["num_candidates"] for g in got) == [1] * 4 + [50] * 4
        assert {(g["method"], g["spacing"]) for g in got} == {
            ("dpm_solver", "time_uniform"), ("dpm_solver", "time_quadratic"),
            ("dpm_solver_pp_2m", "logsnr"), ("dpm_solver_pp_3s", "time_quadratic"),
        }  # fmt: skip
    # One summary file per cell: (table, key) unique over all tables.
    files = [(c.table, c.key) for c in tables.cells_of("all")]
    assert len(files) == len(set(files)) == 45 + 24 + 9 + 72 + 40
    # Evaluation cells come after their training cell.
    order = tables.with_sources(tables.TABLES["ablations"][:3])
    assert order[0] == Cell("locomotion", "hopper-medium", "edp_td3") and len(order) == 4


def test_paper_numbers_transcribed():
    def avg(rows, pick):
        return float(np.mean([pick(r) for r in rows]))

    loco = [paper.TABLE5[d] for d in tables.LOCOMOTION_DATASETS]
    ant = [paper.TABLE5[d] for d in tables.ANTMAZE_DATASETS]
    # The printed averages the rows reproduce (two ant-maze "Best" averages do not: module doc).
    mismatched = {("antmaze", "edp_td3 oms"), ("antmaze", "edp_iql oms")}
    for (table, family, col), printed in paper.PRINTED_AVERAGES.items():
        if table == "table5":
            algo, metric = col.split()
            rows = loco if family == "locomotion" else ant
            got = avg(rows, lambda r, a=algo, m=metric: r[a][0 if m == "rat" else 1])
        elif table == "table6":
            got = avg(paper.TABLE6.values(), lambda r, c=col: r[c])
        else:
            ds = tables.LOCOMOTION_DATASETS if family == "locomotion" else tables.ANTMAZE_DATASETS
            got = avg([paper.TABLE4[d] for d in ds], lambda r, c=col: r[c])
        if (family, col) in mismatched and table == "table5":
            assert abs(got - printed) > 1
        else:
            assert got == pytest.approx(printed, abs=0.051), (table, family, col)
    assert paper.table5("hopper-medium", "edp_td3") == (81.9, 98.6)
    assert paper.table5("hopper-medium", "td3bc") == (54.0, None)
    assert paper.table5("hopper-medium", "diffusion_bc") is None
    # Table 6's EDP-TD3 column is Table 5's EDP-TD3 RAT.
    assert all(paper.TABLE6[d]["edp_td3"] == paper.TABLE5[d]["edp_td3"][0] for d in paper.TABLE6)


def test_bad_names_fail_with_the_choices(capsys, tmp_path):
    with pytest.raises(PlanError, match=r"choose from \['locomotion', 'antmaze', 'table6'"):
        tables.select("table5x")
    with pytest.raises(PlanError, match="hopper-mediun.*datasets: .*hopper-medium.*edp_td3"):
        tables.select("locomotion", ["hopper-mediun"])
    with pytest.raises(PlanError, match=r"\(did you mean 'walker2d-medium-replay__td3bc'\?\)"):
        tables.select("locomotion", ["walker2d-medium-replay__td3_bc"])
    assert main(["run", "nope", "--dry-run"]) == 2
    assert "unknown table 'nope'" in capsys.readouterr().err
    assert main(["run", "antmaze", "--only", "td3bc", "--dry-run"]) == 2  # not in that table
    err = capsys.readouterr().err
    assert err.startswith("error: --only ['td3bc']") and "edp_iql" in err and err.count("\n") == 1
    assert main(["run", "locomotion", "--set", "train.nope=1", "--dry-run"]) == 2
    assert "unknown key" in capsys.readouterr().err
    only = ["--only", "hopper-medium", "td3bc", "--dry-run", "--metrics", str(tmp_path)]
    assert main(["run", "locomotion", *only, "--set", "algo.eta=1"]) == 2  # no TD3+BC field
    err = capsys.readouterr().err
    assert "algo.eta" in err and "algo.alpha" in err and err.count("\n") == 1
    assert main(["run", "locomotion", *only, "--set", "algo.alpha=3"]) == 0
    edp = ["--only", "hopper-medium", "edp_td3", "--dry-run", "--metrics", str(tmp_path)]
    assert main(["run", "locomotion", *edp, "--set", "algo.sampling.spacing=logsnr"]) == 0
    capsys.readouterr()
    assert main(["run", "locomotion", *edp, "--set", "algo.sampling.spacing=log"]) == 2
    assert "algo.sampling.spacing='log' is not valid" in capsys.readouterr().err
    cells = tables.select("locomotion", ["hopper-medium", "walker2d-medium", "td3bc"])
    assert [c.key for c in cells] == ["hopper-medium__td3bc", "walker2d-medium__td3bc"]
    # a cell's key names it besides the datasets x algorithms; keys alone are just those cells
    both = ["halfcheetah-medium__edp_td3", "halfcheetah-medium", "hopper-medium", "td3bc"]
    assert [c.key for c in tables.select("locomotion", both)] == [
        "hopper-medium__td3bc", "halfcheetah-medium__edp_td3", "halfcheetah-medium__td3bc"]  # fmt: skip
    assert tables.select("locomotion", ["hopper-medium__edp_td3"]) == (
        Cell("locomotion", "hopper-medium", "edp_td3"),
    )
    with pytest.raises(PlanError, match="or a cell as DATASET__ALGO"):
        tables.select("locomotion", ["hopper-medium__nope"])


def test_td3bc_eas_option():
    """N = 1 (or no sampler) is the deterministic policy; N > 1 picks, per row, one of pi(s) and
    its smoothing-noise perturbations; with T = 0 the one of highest min(Q1, Q2)."""
    cfg = agent_config.TD3BCConfig(hidden=(16, 16))
    state = jax.jit(td3bc.init, static_argnums=(1, 2, 3))(jax.random.key(0), 3, 2, cfg)
    obs = jax.random.normal(jax.random.key(1), (5, 7, 3))  # any leading axes
    key = jax.random.key(2)
    eas = SamplingConfig(num_candidates=16, eas_temperature=0.0)
    _, critic = td3bc._nets(cfg, 2)

    @jax.jit  # one program: op-by-op dispatch of these small calls costs seconds
    def both(state, obs, key):
        pi = td3bc.act(state, obs)
        one = td3bc.act(state, obs, key, SamplingConfig(num_candidates=1))
        a = td3bc.act(state, obs, key, eas)
        q = lambda act: critic(state.critic, td3bc._norm(state, obs), act).min(0)  # noqa: E731
        return pi, one, a, q(pi), q(a)

    pi, one, a, q_pi, q_a = both(state, obs, key)
    assert np.array_equal(pi, one)
    assert a.shape == pi.shape and np.all(np.abs(a) <= 1)
    assert np.all(np.abs(a - pi) <= cfg.noise_clip + 1e-6) and not np.allclose(a, pi)
    assert np.all(q_a >= q_pi - 1e-5)  # pi(s) is a candidate, so the argmax cannot be worse


# --------------------------------------------------------------------------- tiny runs


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """Data dirs holding tiny `hopper-medium` data (and nothing else), runs and metrics dirs."""
    root = tmp_path_factory.mktemp("experiments")
    data = root / "data"
    write_tiny_dataset(data / "hopper-medium.hdf5", episodes=8, horizon=40)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MJX_EDP_DATA_DIR", str(data))
        mp.setenv("D4RL_DATASET_DIR", str(root / "no-d4rl"))
        mp.setenv("MINARI_DATASETS_PATH", str(root / "no-minari"))
        yield root


def settings(root: Path, **kw) -> runner.Settings:
    base = dict(
        steps=40,
        seeds=2,
        episodes=4,
        eval_every=20,
        root=str(root / "runs"),
        metrics=str(root / "metrics"),
        overrides=TINY,
        progress=False,
    )
    return runner.Settings(**(base | kw))


class _Kill(Exception):
    pass


@pytest.fixture(scope="module")
def iql_run(workspace):
    """hopper-medium EDP-IQL: killed after step 30 (checkpoint at 20), run again to the end."""
    s = settings(workspace)
    cells = tables.select("locomotion", ["hopper-medium", "edp_iql"])

    def kill(step):
        if step == 30:
            raise _Kill

    with pytest.raises(_Kill):
        runner.run(cells, s, on_chunk=kill, echo=lambda _: None)
    path = sm.summary_path(s.metrics, cells[0])
    killed = {"summary": path.exists(), "status": runner.status(cells[0], s)}
    lines: list[str] = []
    resumed = runner.run(cells, s, echo=lines.append)
    return s, cells[0], killed, resumed, lines


def test_resume_after_interruption(iql_run):
    s, cell, killed, resumed, lines = iql_run
    assert not killed["summary"]  # nothing is summarised before the run finishes
    assert killed["status"] == runner.Status("resume", "from step 20 to 40")
    assert resumed.done == [cell.key] and not resumed.failed
    assert any("[1/1] locomotion/hopper-medium__edp_iql: resume" in x for x in lines)
    assert any("ETA" in x for x in lines)
    run_dir = Path(s.root) / cell.key
    info = json.loads((run_dir / "run_info.json").read_text())
    assert [x["from_step"] for x in info["sessions"]] == [0, 20]


def test_summary_contents(iql_run):
    s, cell, *_ = iql_run
    out = json.loads(sm.summary_path(s.metrics, cell).read_text())
    assert Path(s.metrics, "locomotion", "hopper-medium__edp_iql.json").is_file()
    assert (out["steps"], out["seeds"], out["episodes"], out["eval_every"]) == (40, 2, 4, 20)
    assert out["eval_steps"] == [20, 40] and np.shape(out["eval_per_seed"]) == (2, 2)
    h = np.asarray(out["eval_per_seed"])
    assert out["oms"]["per_seed"] == pytest.approx(h.max(0).tolist())
    assert out["rat"]["per_seed"] == pytest.approx(h.mean(0).tolist())  # fewer than 10 evals
    last = [r for r in read_metrics(Path(s.root) / cell.key) if "eval/oms" in r][-1]
    assert last["eval/oms"] == pytest.approx(out["oms"]["mean"])
    assert last["eval/rat"] == pytest.approx(out["rat"]["mean"])
    assert out["sampling"]["num_candidates"] == 4 and out["sampling"]["method"] == "dpm_solver"
    cost = out["cost"]
    assert cost["train_iterations_per_s"] > 0 and cost["compile_s"] > 0 and cost["sessions"] == 2
    assert cost["device_kind"] and cost["device_hours"] > 0 and cost["sessions_estimated"] == 0
    assert [g["revision"] for g in cost["session_git"]] == [out["git"]["revision"]] * 2
    digests = cost["session_data_digest"]  # both sessions trained on the one generated file
    assert len(digests) == 2 and digests[0] and digests[0] == digests[1]
    assert out["git"]["revision"] and out["config"]["algo"]["hidden"] == [32, 32]
    assert out["dataset_info"]["transitions"] > 0 and "normalized_score" in out["dataset_info"]
    # the agent's resolved settings, as the run recorded them: the IQL locomotion preset's
    assert out["agent"]["algo"] == "iql" and out["agent"]["reward_normalization"] == "return_range"


def test_second_run_skips_and_conflicts_are_refused(iql_run):
    s, cell, *_ = iql_run
    run_dir = Path(s.root) / cell.key
    before = (run_dir / "run_info.json").read_text()
    again = runner.run((cell,), s, echo=lambda _: None)
    assert again.skipped == [cell.key] and not again.done
    assert (run_dir / "run_info.json").read_text() == before  # not even compiled
    assert main(["run", "locomotion", "--only", "hopper-medium", "edp_iql", "--dry-run",
                 "--steps", "40", "--seeds", "2", "--episodes", "4", "--eval-every", "20",
                 "--root", s.root, "--metrics", s.metrics,
                 *[a for k, v in TINY for a in ("--set", f"{k}={json.dumps(v)}")]]) == 0  # fmt: skip
    with pytest.raises(runner.ExperimentError, match="other settings.*num_seeds: 2 -> 3"):
        runner.status(cell, dataclasses.replace(s, seeds=3))
    with pytest.raises(runner.ExperimentError, match="would shorten"):
        runner.status(cell, dataclasses.replace(s, steps=20))
    assert runner.status(cell, dataclasses.replace(s, steps=60)).action == "extend"
    # Another dataset of the table is not here: its cells are reported, not run.
    other = tables.select("locomotion", ["walker2d-medium", "edp_iql"])
    assert runner.status(other[0], s).action == "blocked"


def test_time_budget_stops_cleanly(iql_run):
    """Past the budget no cell starts, and a training run stops only right after a checkpoint."""
    s, cell, *_ = iql_run
    lines: list[str] = []
    more = dataclasses.replace(s, steps=60, time_budget=0.0)
    out = runner.run((cell,), more, echo=lines.append)
    assert out.stopped == f"before {cell.key}" and not out.done
    assert any("time budget spent; not started" in x for x in lines)
    cfg = runner.train_config(cell, s)
    hook = runner._budget_hook(cfg, 0.0, None)  # deadline long past
    hook(10)  # between checkpoints (every 20 steps): goes on
    with pytest.raises(runner._OutOfTime):
        hook(20)
    hook(cfg.train.steps)  # the last step: the run is finished, its summary gets written
    assert main(["run", "locomotion", "--only", "hopper-medium", "edp_iql", "--steps", "60",
                 "--seeds", "2", "--episodes", "4", "--eval-every", "20", "--root", s.root,
                 "--metrics", s.metrics, "--time-budget", "0", "--no-progress",
                 *[a for k, v in TINY for a in ("--set", f"{k}={json.dumps(v)}")]]) == 3  # fmt: skip


def test_no_training_starts_in_the_evaluation_reserve(iql_run):
    """With --deferred-eval, a training cell does not start once only --eval-reserve is left of
    the budget: it would stop at its first checkpoint, its evaluation never run."""
    s, cell, *_ = iql_run
    cfg = runner.train_config(cell, s)
    before = ck.latest_step(cfg.run_dir)
    lines: list[str] = []
    late = dataclasses.replace(
        s, steps=60, time_budget=600.0, eval_reserve=900.0, deferred_eval=True, compile_ahead=False
    )
    out = runner.run((cell,), late, echo=lines.append)
    assert out.stopped == f"before {cell.key}" and not out.done
    assert any(
        "under the evaluation's reserve (900 s) of the time budget left; not started" in x
        for x in lines
    )
    assert ck.latest_step(cfg.run_dir) == before


def test_stop_early_budget_stops_a_run_that_cannot_finish(iql_run, monkeypatch):
    """--stop-early: from the pace between its first two checkpoints, a run projected to end past
    the budget stops at the second one; one that fits goes on; a finished one is never stopped."""
    s, cell, *_ = iql_run
    cfg = runner.train_config(cell, dataclasses.replace(s, steps=100))  # checkpoints every 20
    clock = iter([100.0, 110.0, 200.0, 210.0, 220.0])
    monkeypatch.setattr(runner.time, "perf_counter", lambda: next(clock))
    late = runner._budget_hook(cfg, 130.0, None, stop_early=True)
    late(20)  # t=100: the first checkpoint, nothing to project from
    with pytest.raises(runner._OutOfTime, match="past the time budget"):
        late(40)  # t=110: 10 s per 20 steps, 60 steps to go -> ends at 140 > 130
    fits = runner._budget_hook(cfg, 260.0, None, stop_early=True)
    fits(20)  # t=200
    fits(40)  # t=210: 30 s to go -> 240 < 260
    fits(100)  # t=220: the end (never stopped there)


def test_stop_early_waits_for_a_tenth_of_the_run(iql_run, monkeypatch):
    """A pace over fewer than a tenth of the run's steps projects nothing: the first
    checkpoints' saves (and a compile beside them) are not the run's pace."""
    s, cell, *_ = iql_run
    cfg = runner.train_config(cell, dataclasses.replace(s, steps=1000))  # checkpoints every 20
    clock = iter([0.0, 50.0, 60.0])
    monkeypatch.setattr(runner.time, "perf_counter", lambda: next(clock))
    hook = runner._budget_hook(cfg, 500.0, None, stop_early=True)
    hook(20)  # t=0: the first checkpoint
    hook(40)  # t=50: 20 steps, too few to project from (it would say 2,400 s)
    with pytest.raises(runner._OutOfTime, match="past the time budget"):
        hook(120)  # t=60: 100 steps in 60 s, 880 to go -> ends at 588 > 500


def test_dry_run_estimates_each_program_from_a_measured_one(tmp_path):
    """A program's wall time is scaled from the finished program of the same algorithms and
    protocol (diffusion BC counts as EDP-TD3) with the nearest run count, then of the same env:
    linearly in steps and in runs above the measured count; a CPU summary or another protocol is
    no reference."""
    long = dict(steps=1_000_000, episodes=10, final_episodes=100, deferred_eval=True)

    def measured(d, algo, runs, wall, shared=(), **kw):
        cost = {"backend": "gpu", "device_kind": "H", "wall_s": wall, "compile_s": 0.0,
                "runs_in_program": runs, "shared_with": [f"/r/{x}" for x in shared]}  # fmt: skip
        m = {"dataset": d, "algo": algo, "kind": "train", "seeds": 3, "steps": 1_000_000,
             "episodes": 10, "final_episodes": 100, "sampling": None, "cost": cost,
             "written": "2026-12-24T00:00:00Z"}  # fmt: skip
        return m | kw

    refs = [
        measured("walker2d-medium", "edp_td3", 9, 1260.0, ["walker2d-medium-replay__edp_td3"]),
        measured("halfcheetah-medium-expert", "edp_td3", 6, 900.0, ["x__diffusion_bc"]),
        measured("hopper-medium", "td3bc", 3, 300.0),
        # later, but another env than the program's first dataset's (hopper): not chosen
        measured("walker2d-medium", "td3bc", 3, 450.0, written="2026-12-25T00:00:00Z"),
        measured("hopper-medium", "td3bc", 3, 1.0, episodes=100),  # another protocol
        measured("hopper-medium", "td3bc", 3, 2.0) | {"cost": {"backend": "cpu", "wall_s": 2.0}},
    ]
    s = runner.Settings(**long)
    edp = (Cell("locomotion", "hopper-medium-replay", "edp_td3"),
           Cell("locomotion", "hopper-medium-expert", "diffusion_bc"))  # fmt: skip
    est = runner.estimate_program(edp, s, refs)  # 6 runs: the 6-run program, as it is
    assert (est.ref, est.ref_runs, est.seconds) == ("halfcheetah-medium-expert__edp_td3", 6, 900.0)
    td3bc = tuple(
        Cell("locomotion", d, "td3bc") for d in ("hopper-medium-replay", "walker2d-medium")
    )
    est = runner.estimate_program(td3bc, dataclasses.replace(s, steps=2_000_000), refs)
    assert est.seconds == 300.0 * 2 * 2  # twice the steps, twice the runs
    assert runner.estimate_program(td3bc, dataclasses.replace(s, episodes=5), refs) is None


def test_the_readme_long_runs_table_is_the_committed_summaries():
    """README.md's long-runs table is what `report` writes from the committed summaries (run
    `python -m mjx_edp.experiments report` after adding one), and only its markers' text moves."""
    root = Path(__file__).resolve().parents[1]
    long = report.load_summaries(root / "results" / "metrics_long")
    sums = report.load_summaries(root / "results" / "metrics")
    behaviour = report.behaviour_scores(sums, root / "docs" / "datasets.md")
    table = report.readme_long_table(long, behaviour)
    readme = (root / "README.md").read_text()
    assert report.with_readme_table(readme, table) == readme
    text = f"intro\n{report.README_BEGIN}\nold\n{report.README_END}\nafter\n"
    assert report.with_readme_table(text, ["| new |"]) == (
        f"intro\n{report.README_BEGIN}\n| new |\n{report.README_END}\nafter\n"
    )
    assert report.with_readme_table("no markers", ["| new |"]) is None


def test_stop_early_measures_the_pace_after_the_compile_beside_it(iql_run, monkeypatch):
    """While the evaluation compiles beside the training (`busy`), the slow pace then projects
    nothing; the projection starts from the first checkpoint after the compile."""
    s, cell, *_ = iql_run
    cfg = runner.train_config(cell, dataclasses.replace(s, steps=200))  # checkpoints every 20
    # 20 steps per 10 s while busy (to step 60), then 20 steps per 2 s
    clock = iter([0.0, 10.0, 20.0, 22.0, 24.0, 26.0])
    monkeypatch.setattr(runner.time, "perf_counter", lambda: next(clock))
    compiling = iter([True, True, True, False, False, False])
    hook = runner._budget_hook(cfg, 60.0, None, stop_early=True, busy=lambda: next(compiling))
    for step in (20, 40, 60, 80, 100):  # from step 60 at t=20: 2 s per 20 steps, ends at 34
        hook(step)
    # the same pace without `busy` projects from the slow part: at step 40 (t=10), 20 steps in
    # 10 s and 160 to go -> ends at 90 > 60
    clock = iter([0.0, 10.0])
    late = runner._budget_hook(cfg, 60.0, None, stop_early=True)
    late(20)
    with pytest.raises(runner._OutOfTime, match="past the time budget"):
        late(40)


def test_a_stop_waits_for_the_compile_ahead(iql_run, tmp_path, monkeypatch):
    """A run stopped by the time budget while the evaluation compiles beside it returns only
    once that compile has ended: XLA aborts a process that exits under a compile in flight."""
    import threading
    import time

    from mjx_edp.experiments import group

    s, cell, *_ = iql_run
    d = dataclasses.replace(
        s, root=str(tmp_path / "runs"), metrics=str(tmp_path / "metrics"),
        deferred_eval=True, compile_ahead=True,
    )  # fmt: skip
    started, ended = threading.Event(), []

    def compiling(self):
        started.set()
        time.sleep(0.5)
        ended.append(self.stopped.is_set())

    def stopped_by_the_budget(cfgs, on_chunk=None):
        assert started.wait(10)
        raise runner._OutOfTime(20, "time budget spent")

    monkeypatch.setattr(runner._CompileAhead, "run", compiling)
    monkeypatch.setattr(group, "train_group", stopped_by_the_budget)
    out = runner.run((cell,), d, echo=lambda _: None)
    assert out.stopped and ended == [True]
    assert not any(t.name == "compile-ahead" for t in threading.enumerate())


def test_evaluation_cells_run_right_after_their_group():
    """A group's evaluation cells come before the next group, not after it (a later group cut by
    the time budget on a scratch disk must not take them along)."""
    cells = tables.select("table6", ["hopper-medium", "hopper-medium-replay"])
    steps = [(c, runner.Status("new")) for c in tables.with_sources(cells)]
    by = {(c.dataset, c.algo): c for c, _ in steps}
    td3bc = (by["hopper-medium", "td3bc"], by["hopper-medium-replay", "td3bc"])
    groups = {c: td3bc for c in td3bc}
    order = [(c.dataset, c.algo) for c, _ in runner.run_order(steps, groups)]
    assert order[:4] == [
        ("hopper-medium", "td3bc"), ("hopper-medium", "td3bc_eas"),
        ("hopper-medium-replay", "td3bc"), ("hopper-medium-replay", "td3bc_eas"),
    ]  # fmt: skip
    assert sorted(order[4:]) == [("hopper-medium", "edp_td3"), ("hopper-medium-replay", "edp_td3")]
    assert sorted(order) == sorted((c.dataset, c.algo) for c, _ in steps)


def test_ablation_cell_reevaluates_checkpoints(iql_run):
    """The C.4 cells' path, on the EDP-IQL run: its last checkpoints re-evaluated with a sampler
    override; one equal to the training sampler scores every checkpoint as training did (the
    same evaluation keys), which checks the whole path without a second program."""
    s, cell, *_ = iql_run
    run_dir = Path(s.root) / cell.key
    assert variants.last_checkpoints(run_dir) == [20, 40]
    same = Cell("ablations", "hopper-medium", "edp_iql_tau1", "edp_iql", (("policy_scale", 1.0),))
    out = runner.run((same,), s, echo=lambda _: None)
    assert out.done == [same.key] and out.skipped == [cell.key]
    summ = json.loads(sm.summary_path(s.metrics, same).read_text())
    trained = json.loads(sm.summary_path(s.metrics, cell).read_text())["eval_per_seed"]
    np.testing.assert_allclose(summ["scores_per_seed"], trained, atol=1e-3)
    assert summ["checkpoint_steps"] == [20, 40] and summ["kind"] == "evaluate"
    assert summ["rat"]["mean"] == pytest.approx(np.mean(summ["scores_per_seed"]))
    assert summ["source"]["algo"] == "edp_iql" and summ["sampling"]["num_candidates"] == 4
    assert summ["cost"]["compile_s"] >= 0 and summ["cost"]["env_steps"] > 0
    # The plan's overrides reach the sampler the batched evaluator builds.
    cfg = runner.train_config(tables.TABLES["ablations"][1], s)
    for c in tables.TABLES["ablations"][:8]:
        sampling = eval_sampling(cfg.with_sampling(**dict(c.sampling)), build_agent(cfg))
        assert {k: getattr(sampling, k) for k, _ in c.sampling} == dict(c.sampling)


def test_sampler_cells_reevaluate_checkpoints_with_their_own_program_cost(iql_run, tmp_path):
    """Two cells of the samplers' kind on one run: evaluated in one call, each with its own
    compiled program (another method, another spacing), whose run time its summary keeps; the
    overrides of every samplers cell reach the sampler the evaluator builds."""
    s, cell, *_ = iql_run
    d = dataclasses.replace(s, metrics=str(tmp_path / "metrics"))
    few = (("nfe", 3), ("num_candidates", 1))
    cells = (
        Cell("samplers", "hopper-medium", "edp_iql_pp3s", "edp_iql",
             (*tables.POLICY_SAMPLERS["pp3s_time_quadratic"], *few)),
        Cell("samplers", "hopper-medium", "edp_iql_pp2m", "edp_iql",
             (*tables.POLICY_SAMPLERS["pp2m_logsnr"], *few)),
    )  # fmt: skip
    out = runner.run(cells, d, echo=lambda _: None)
    assert out.done[-2:] == [c.key for c in cells]  # after the source's summary, in this dir
    got = [json.loads(sm.summary_path(d.metrics, c).read_text()) for c in cells]
    for c, g in zip(cells, got, strict=True):
        assert {k: g["sampling"][k] for k, _ in c.sampling} == dict(c.sampling)
        assert g["cost"]["programs"] == 2 and g["cost"]["program"]["runs"] == 1
        assert 0 < g["cost"]["program"]["run_s"] < g["cost"]["wall_s"]
    assert got[0]["scores_per_seed"] != got[1]["scores_per_seed"]  # two samplers, two scores
    cfg = runner.train_config(tables.TABLES["samplers"][0], s)
    for c in tables.TABLES["samplers"]:
        sampling = eval_sampling(cfg.with_sampling(**dict(c.sampling)), build_agent(cfg))
        assert {k: getattr(sampling, k) for k, _ in c.sampling} == dict(c.sampling)


def test_report_shows_the_samplers_and_their_cost():
    def cell(mean, run_s):
        rat = {"mean": mean, "std": 1.0, "per_seed": []}
        cost = {"program": {"run_s": run_s}, "device_kind": "NVIDIA H100", "device_count": 1}
        return {"rat": rat, "cost": cost}

    sums = {t: {} for t in report.TABLES}
    for i, d in enumerate(tables.SAMPLER_DATASETS):
        sums["samplers"][f"{d}__{tables.sampler_name('pp3s_time_quadratic', 50)}"] = cell(
            40.0 + i, 10.0 + i
        )
    lines = report.samplers_section(sums)
    row = next(x for x in lines if x.startswith("| hopper-medium-expert |")).rstrip(" |")
    assert row.split(" | ")[7:9] == ["40.0 ± 1.0", "—"]  # 3S EAS-50 measured, one sample not
    avg = next(x for x in lines if x.startswith("| **average** |"))
    assert avg.split(" | ")[7] == "42.0" and avg.split(" | ")[1] == "—"
    cost = next(x for x in lines if x.startswith("| DPM-Solver++ 3S, time-quadratic | 15 | 50 |"))
    assert "| 5 | 12.0 s | NVIDIA H100 x1 |" in cost


def test_evaluation_cell_of_a_run_whose_checkpoints_are_gone_is_blocked(iql_run, tmp_path):
    """The source is summarised (done) but this machine has not its run directory: the plan
    says blocked, naming the directory, and `run` skips the cell instead of failing on it."""
    s, cell, *_ = iql_run
    metrics = tmp_path / "metrics"  # the source's summary alone
    theirs = sm.summary_path(metrics, cell)
    theirs.parent.mkdir(parents=True)
    shutil.copy(sm.summary_path(s.metrics, cell), theirs)
    elsewhere = dataclasses.replace(s, root=str(tmp_path / "runs"), metrics=str(metrics))
    same = Cell("ablations", "hopper-medium", "edp_iql_tau1", "edp_iql", (("policy_scale", 1.0),))
    (src, src_st), (_, st) = runner.plan((same,), elsewhere)
    assert src == cell and src_st.action == "done"
    assert st.action == "blocked" and "no checkpoints" in st.detail
    assert str(tmp_path / "runs") in st.detail
    here = dataclasses.replace(s, metrics=str(metrics))  # where the checkpoints are
    assert runner.plan((same,), here)[1][1].action == "evaluate"
    out = runner.run((same,), elsewhere, echo=lambda _: None)
    assert out.done == [] and [k for k, _ in out.failed] == [same.key]
    # brought back with its last checkpoint alone: RAT would be of one checkpoint, so blocked
    last_only = tmp_path / "last_only"
    shutil.copytree(Path(s.root) / cell.key, last_only / cell.key)
    shutil.rmtree(last_only / cell.key / "checkpoints" / "20")
    st = runner.plan((same,), dataclasses.replace(elsewhere, root=str(last_only)))[1][1]
    assert st.action == "blocked" and "lacks 1 of the 2 checkpoints RAT averages" in st.detail


@pytest.mark.slow  # one ablation cell's re-evaluation stays in the default run
def test_ablation_cells_of_one_run_share_one_program(iql_run, tmp_path):
    """The ablation cells of one run are one evaluation: one compiled program (the C.4 scales
    traced per policy), each cell scoring as it does alone, the sampler equal to training's as
    training did; each summary carries its share of the cost."""
    s, cell, *_ = iql_run
    s = dataclasses.replace(s, metrics=str(tmp_path / "metrics"))
    variants_ = [(("policy_scale", 1.0),), (("policy_scale", 2.0),), (("init_noise_scale", 0.0),)]
    cells = tuple(
        Cell("ablations", "hopper-medium", f"edp_iql_v{i}", "edp_iql", v)
        for i, v in enumerate(variants_)
    )
    steps = runner.plan(cells, s)
    assert runner.evaluation_groups(steps) == {c: cells for c in cells}
    assert "in one evaluation with" in runner.describe_plan(steps, s)
    out = runner.run(cells, s, echo=lambda _: None)
    assert out.done == [cell.key] + [c.key for c in cells]  # the source only summarised here
    got = [json.loads(sm.summary_path(s.metrics, c).read_text()) for c in cells]
    trained = json.loads(sm.summary_path(iql_run[0].metrics, cell).read_text())["eval_per_seed"]
    np.testing.assert_allclose(got[0]["scores_per_seed"], trained, atol=1e-3)
    run = batch.load_run(Path(s.root) / cell.key, [20, 40])
    for c, summ in zip(cells, got, strict=True):
        assert summ["cost"]["programs"] == 1 and len(summ["cost"]["shared_with"]) == 2
        assert summ["cost"]["wall_share_s"] == pytest.approx(summ["cost"]["wall_s"] / 3, abs=1e-3)
        assert {k: summ["sampling"][k] for k, _ in c.sampling} == dict(c.sampling)
        alone, _, _ = variants.evaluate_overridden(run, dict(c.sampling), s.episodes)
        np.testing.assert_allclose(summ["scores_per_seed"], alone.mean(-1), atol=1e-3)
    assert got[1]["scores_per_seed"] != got[0]["scores_per_seed"]  # the scales did reach it


@pytest.fixture(scope="module")
def table6_run(workspace, iql_run):
    s = settings(workspace)
    cells = tables.select("table6", ["hopper-medium", "td3bc", "td3bc_eas"])
    return s, runner.run(cells, s, echo=lambda _: None)


def test_deferred_evaluation_scores_as_the_loop_does(iql_run, tmp_path):
    """`--deferred-eval`: the loop only checkpoints, then the runner evaluates every evaluation
    step's checkpoint in one batched program with the loop's keys: the same history as the
    loop's evaluations (the killed-and-resumed EDP-IQL run), its time counted in the cost. The
    program was compiled while the run trained (`--compile-ahead`)."""
    s, cell, *_ = iql_run
    d = dataclasses.replace(
        s,
        root=str(tmp_path / "runs"),
        metrics=str(tmp_path / "metrics"),
        deferred_eval=True,
        compile_ahead=True,
    )
    assert runner.eval_steps(runner.train_config(cell, d)) == [20, 40]
    out = runner.run((cell,), d, echo=lambda _: None)
    assert out.done == [cell.key] and not out.failed
    got = json.loads(sm.summary_path(d.metrics, cell).read_text())
    trained = json.loads(sm.summary_path(s.metrics, cell).read_text())
    assert got["eval_steps"] == trained["eval_steps"] == [20, 40]
    np.testing.assert_allclose(got["eval_per_seed"], trained["eval_per_seed"], atol=1e-3)
    assert got["config"]["eval"]["deferred"] is True
    assert got["cost"]["deferred_eval"]["steps"] == [20, 40]
    # compiled while the run trained (from its first checkpoint's shapes), and the same scores
    assert got["cost"]["deferred_eval"]["precompiled"] == 1
    assert got["cost"]["eval_s"] == pytest.approx(got["cost"]["deferred_eval"]["run_s"], abs=1e-3)
    steps, history, _, _ = sm.recorded_evals(Path(d.root) / cell.key)
    assert steps == [] and history == []  # the loop evaluated nothing
    # A deferred run and a plain one are the same run: neither summary conflicts with the other.
    assert runner.status(cell, dataclasses.replace(s, metrics=d.metrics)).action == "done"
    # The datasets of one env share one evaluation program (a grouped row evaluates at once).
    other = dataclasses.replace(runner.train_config(cell, d), dataset="hopper-medium-replay")
    assert batch.program_key(other) == batch.program_key(runner.train_config(cell, d))


def test_a_done_cell_on_another_dataset_sample_says_so(iql_run, tmp_path):
    """A summary measured on another sample of its dataset than the local file (regenerated on
    another device) is still done, and its status says so and how to retrain."""
    s, cell, *_ = iql_run
    summary = json.loads(sm.summary_path(s.metrics, cell).read_text())
    d = dataclasses.replace(s, metrics=str(tmp_path / "metrics"))
    path = sm.summary_path(d.metrics, cell)
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(summary))
    assert runner.status(cell, d) == runner.Status("done", f"{summary['steps']} steps")
    episodes = summary["dataset_info"]["episodes"]
    summary["dataset_info"]["episodes"] = episodes + 7
    path.write_text(json.dumps(summary))
    st = runner.status(cell, d)
    assert st.action == "done" and "another sample of hopper-medium" in st.detail
    ours = round(summary["dataset_info"]["normalized_score"], 1)
    assert f"({episodes + 7} episodes, behaviour {ours} vs {episodes} episodes" in st.detail
    # the same episode count with another behaviour score is another sample too (ant-maze)
    summary["dataset_info"].update(episodes=episodes, normalized_score=ours + 2.8)
    path.write_text(json.dumps(summary))
    st = runner.status(cell, d)
    assert "another sample" in st.detail and f"behaviour {round(ours + 2.8, 1)} vs" in st.detail


def test_training_on_another_sample_than_the_documented_one_warns(iql_run, tmp_path, caplog):
    """Before training on another sample than docs/datasets.md's (another CPU's arithmetic), the
    runner says which, by how much, and with which policy instruction set it was made."""
    s, cell, *_ = iql_run
    local = sm.dataset_info(cell.dataset)
    md = tmp_path / "datasets.md"
    row = "| {} | {} | {} | 1.0 ± 0.1 | {:.1f} | generated |\n"
    header = "| dataset | transitions | episodes | return mean ± std | normalized | source |\n"
    md.write_text(
        header
        + row.format(
            cell.dataset, local["transitions"], local["episodes"], local["normalized_score"]
        )
    )
    with caplog.at_level("WARNING", logger="mjx_edp.experiments.runner"):
        runner._warn_other_sample(cell.dataset, str(md))  # the same sample: nothing to say
    assert not caplog.records
    md.write_text(
        header
        + row.format(
            cell.dataset, local["transitions"], local["episodes"], local["normalized_score"] + 3.0
        )
    )
    with caplog.at_level("WARNING", logger="mjx_edp.experiments.runner"):
        runner._warn_other_sample(cell.dataset, str(md))
    (msg,) = [r.getMessage() for r in caplog.records]
    assert f"is another sample than {md}'s" in msg and msg.startswith(f"{cell.dataset} here")
    assert f"policy ISA {local.get('policy_isa', '?')}" in msg


def test_table6_td3bc_with_eas(table6_run):
    s, out = table6_run
    assert out.done == ["hopper-medium__td3bc", "hopper-medium__td3bc_eas"] and not out.failed
    plain = json.loads(Path(s.metrics, "locomotion", "hopper-medium__td3bc.json").read_text())
    eas = json.loads(Path(s.metrics, "table6", "hopper-medium__td3bc_eas.json").read_text())
    assert plain["sampling"] is None  # TD3+BC trains and evaluates deterministically
    assert eas["sampling"]["num_candidates"] == 4 and "pi(s)" in eas["sampling"]["candidates"]
    assert eas["checkpoint_steps"] == plain["eval_steps"] == [20, 40]
    assert eas["steps"] == plain["steps"] == 40


def test_report_renders_measured_and_missing(table6_run, tmp_path):
    s, _ = table6_run
    sums = report.load_summaries(s.metrics)
    text = report.render(sums, report.behaviour_scores(sums, None))
    assert "(3 of 190 cells measured" in text  # the ablation cell above is not in the plan
    iql = sums["locomotion"]["hopper-medium__edp_iql"]
    rat, oms = report.ms(iql["rat"]), report.ms(iql["oms"])
    behaviour = f"{iql['dataset_info']['normalized_score']:.1f}"
    assert f"| hopper-medium | {behaviour} | EDP-IQL | {rat} | {oms} | 63.1 | 97.3 |" in text
    assert "| hopper-medium | — | EDP-TD3 | — | — | 81.9 | 98.6 |" not in text  # behaviour known
    assert f"| hopper-medium | {behaviour} | EDP-TD3 | — | — | 81.9 | 98.6 |" in text
    assert "| walker2d-medium | — | EDP-TD3 | — | — | 86.9 | 89.6 |" in text
    eas = sums["table6"]["hopper-medium__td3bc_eas"]
    td3 = sums["locomotion"]["hopper-medium__td3bc"]
    row = f"| hopper-medium | {report.ms(td3['rat'])} | {report.ms(eas['rat'])} | — | 54.0 | 50.8 | 81.9 |"
    assert row in text
    assert "| **average** | — | — | — | 69.7 | 69.2 | 85.5 |" in text
    assert "| locomotion | 2 / 45 | 40 | 2 | 4 | 20 |" in text  # the length in the header
    assert "| EDP-IQL | — | — | 1/9 | 79.9 | 84.7 |" in text
    # The CLI writes the report and the learning curves, paths relative to the report, and the
    # long-runs table into the README of that tree only, never the project's own.
    out = tmp_path / "docs" / "RESULTS.md"
    ours = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    (tmp_path / "README.md").write_text(f"{report.README_BEGIN}\nold\n{report.README_END}\n")
    rc = main(["report", "--metrics", s.metrics, "--out", str(out), "--figures",
               str(tmp_path / "docs" / "results"), "--datasets-md", str(tmp_path / "none.md")])  # fmt: skip
    assert rc == 0 and (tmp_path / "docs/results/learning_curves_locomotion.png").is_file()
    assert "\nold\n" not in (tmp_path / "README.md").read_text()
    assert (Path(__file__).resolve().parents[1] / "README.md").read_text() == ours
    written = out.read_text()
    assert "![locomotion](results/learning_curves_locomotion.png)" in written
    assert not (tmp_path / "docs/results/learning_curves_antmaze.png").exists()


def test_headline_compares_the_datasets_both_rows_have():
    def cell(rat):
        return {"rat": {"mean": rat, "std": 0.0}}

    sums = {"locomotion": {"hopper-medium__edp_td3": cell(30.0), "hopper-medium__td3bc": cell(40.0),
                           "walker2d-medium__edp_td3": cell(50.0), "walker2d-medium__td3bc": cell(20.0),
                           "halfcheetah-medium__td3bc": cell(45.0)}}  # fmt: skip
    text = report.paired_so_far(sums, "locomotion", "edp_td3", "td3bc")
    assert text == (
        " So far, on the 2 datasets with both: EDP-TD3 40.0 vs TD3+BC 30.0, EDP-TD3 ahead on 1 of 2."
    )
    assert report.paired_so_far({}, "locomotion", "edp_td3", "td3bc") == ""
    full = {
        f"{d}__{a}": cell(1.0) for d in tables.LOCOMOTION_DATASETS for a in ("edp_td3", "td3bc")
    }
    assert report.paired_so_far({"locomotion": full}, "locomotion", "edp_td3", "td3bc") == ""
    assert text in report.headline_section(sums)[0]
    # cells of one dataset trained on two samples of its recipe are compared, and counted
    loc = sums["locomotion"]
    loc["walker2d-medium__edp_td3"]["dataset_info"] = {"transitions": 10**6, "episodes": 2610}
    loc["walker2d-medium__td3bc"]["dataset_info"] = {"transitions": 10**6, "episodes": 2644}
    assert "with both (1 of them on two samples of the recipe): EDP-TD3 40.0" in (
        report.paired_so_far(sums, "locomotion", "edp_td3", "td3bc")
    )
    loc["hopper-medium__diffusion_bc"] = cell(35.0)
    policy_improvement = report.headline_section(sums)[1]
    assert "EDP-TD3 30.0 vs diffusion BC 35.0, EDP-TD3 ahead on 0 of 1." in policy_improvement


def test_still_to_run_lists_the_pending_cells_as_commands():
    """Every cell without a summary appears once, under its training run's env and algorithm;
    an evaluation cell of a measured run (its checkpoints gone) says to retrain it."""

    def summ(steps=100_000):
        return {"steps": steps}

    empty = report.pending_section({})
    total = len(tables.cells_of("all"))
    assert empty[0].startswith(f"{total} cells without a summary") and "STEPS" in empty[0]
    sums = {"locomotion": {"hopper-medium__edp_td3": summ(), "hopper-medium__td3bc": summ()},
            "table6": {"hopper-medium__td3bc_eas": summ()}}  # fmt: skip
    lines = report.pending_section(sums)
    assert lines[0].startswith(f"{total - 3} cells without a summary")
    assert "run_cells.sh all SECONDS 100000 SELECTION" in lines[0]
    rows = [x for x in lines if x.startswith("| hopper | EDP-TD3")]
    # hopper-medium's 8 ablation cells and the other two datasets' training + ablation cells,
    # with diffusion BC's 3 (one program: report.SHARED_PROGRAM); 24 ablation and 16 sampler cells
    want = "`hopper-medium hopper-medium-replay hopper-medium-expert edp_td3 diffusion_bc`"
    assert rows == [f"| hopper | EDP-TD3 + diffusion BC | 5 | 40 | {want} |"]
    assert not any(x.startswith("| hopper | diffusion BC") for x in lines)
    sums["locomotion"] |= {
        f"hopper-{d}__edp_td3": summ() for d in ("medium-replay", "medium-expert")
    }
    later = report.pending_section(sums)  # EDP-TD3 trained: its ablations, with diffusion BC
    rows = [x for x in later if x.startswith("| hopper | EDP-TD3") or "| hopper | diff" in x]
    assert rows == [f"| hopper | EDP-TD3 + diffusion BC | 3 | 40 | {want} |"]
    sums["locomotion"] |= {f"hopper-{d}__diffusion_bc": summ() for d in ("medium", "medium-replay")}
    rows = [x for x in report.pending_section(sums) if x.startswith("| hopper | EDP-TD3")]
    assert rows == [f"| hopper | EDP-TD3 + diffusion BC | 1 | 40 | {want} |"]
    td3bc = [x for x in lines if x.startswith("| hopper | TD3+BC |")]  # hopper-medium: none
    assert td3bc == [
        "| hopper | TD3+BC | 2 | 2 | `hopper-medium-replay hopper-medium-expert td3bc` |"
    ]
    assert any("`results/metrics/locomotion/hopper-medium__edp_td3.json` away" in x for x in lines)
    assert not any("hopper-medium__td3bc.json" in x for x in lines)  # its EAS cell is measured
    ant = [x for x in lines if x.startswith("| ant_maze | EDP-IQL |")]
    assert ant and ant[0].split(" | ")[2:4] == ["6", "0"]
    everything = {t: {c.key: summ() for c in cells} for t, cells in tables.TABLES.items()}
    assert report.pending_section(everything) == ["Nothing: every cell has a summary."]


def test_report_of_nothing_and_dataset_table(tmp_path):
    md = tmp_path / "datasets.md"
    md.write_text(
        "| dataset | transitions | episodes | return mean ± std | normalized | source |\n"
        "|---|---:|---:|---:|---:|---|\n| hopper-medium | 1000000 | 2914 | 1098.6 ± 225.3 | 34.4 | generated |\n"
        "| walker2d-expert | not generated (needs policy) | | | | |\n"
    )
    sums = report.load_summaries(tmp_path / "no-metrics")
    assert report.behaviour_scores(sums, md) == {"hopper-medium": 34.4}
    text = report.render(sums, report.behaviour_scores(sums, md))
    assert "(0 of 190 cells measured)" in text
    assert "| hopper-medium | 34.4 | EDP-TD3 | — | — | 81.9 | 98.6 |" in text
    assert "| antmaze-umaze | — | EDP-IQL | — | — | 94.2 | 98.0 |" in text
    assert "| locomotion | 0 | — | — | — | — | — |" in text  # cost
    assert text == report.render(sums, report.behaviour_scores(sums, md))  # reproducible


def test_report_names_cells_trained_on_another_dataset_sample(tmp_path):
    md = tmp_path / "datasets.md"
    md.write_text(
        "| dataset | transitions | episodes | return mean ± std | normalized | source |\n"
        "|---|---:|---:|---:|---:|---|\n"
        "| walker2d-medium | 1000000 | 2650 | 1349.8 ± 906.6 | 29.4 | generated |\n"
        "| hopper-medium | 1000000 | 2914 | 1098.6 ± 225.3 | 34.4 | generated |\n"
        "| antmaze-umaze | 1000000 | 1000 | 95.5 ± 179.3 (success 59%) | 58.9 | generated |\n"
    )
    doc = report.documented_datasets(md)
    assert doc["walker2d-medium"] == {"transitions": 1000000, "episodes": 2650, "normalized": 29.4}

    def summary(dataset, algo, episodes, score):
        info = {"transitions": 1000000, "episodes": episodes, "normalized_score": score}
        return {
            "dataset": dataset,
            "algo": algo,
            "dataset_info": info,
            "cost": {"device_kind": "NVIDIA H200"},
        }

    sums = {t: {} for t in report.TABLES}
    sums["locomotion"] = {
        "walker2d-medium__td3bc": summary("walker2d-medium", "td3bc", 2610, 29.83),
        "walker2d-medium__edp_td3": summary("walker2d-medium", "edp_td3", 2610, 29.83),
        "hopper-medium__td3bc": summary("hopper-medium", "td3bc", 2914, 34.38),  # the same
    }
    # ant-maze episodes all last 1000 steps: only the behaviour score tells its samples apart
    sums["antmaze"] = {
        "antmaze-umaze__edp_iql": summary("antmaze-umaze", "edp_iql", 1000, 58.9),  # the same
        "antmaze-umaze__diffusion_bc": summary("antmaze-umaze", "diffusion_bc", 1000, 61.7),
    }
    lines = report.dataset_deviations(sums, doc)
    assert lines == [
        "- antmaze-umaze: 1000000 transitions, 1000 episodes, behaviour 61.7 "
        "(docs/datasets.md: 1000000, 1000, 58.9); cells diffusion BC, run on NVIDIA H200",
        "- walker2d-medium: 1000000 transitions, 2610 episodes, behaviour 29.8 "
        "(docs/datasets.md: 1000000, 2650, 29.4); cells EDP-TD3, TD3+BC, run on NVIDIA H200",
    ]
    assert report.dataset_deviations({t: {} for t in report.TABLES}, doc) == []
    # the tables mark those cells (and Table 6's evaluation of their checkpoints) with a dagger;
    # the behaviour column stays docs/datasets.md's sample
    rat = {"mean": 40.0, "std": 1.0, "per_seed": [39.0, 41.0]}
    for s in sums["locomotion"].values():
        s.update(rat=rat, oms=rat)
    sums["table6"] = {"walker2d-medium__td3bc_eas": {"dataset": "walker2d-medium", "rat": rat}}
    behaviour = report.behaviour_scores(sums, md)
    assert behaviour["walker2d-medium"] == 29.4
    other = report.other_sample_cells(sums, doc)
    assert other == {
        ("walker2d-medium", "td3bc"),
        ("walker2d-medium", "edp_td3"),
        ("antmaze-umaze", "diffusion_bc"),
    }
    text = "\n".join(report.table5_section(sums, "locomotion", behaviour, other))
    text += "\n".join(report.table6_section(sums, other))
    assert "| walker2d-medium | 29.4 | TD3+BC | 40.0 ± 1.0 † | 40.0 ± 1.0 † |" in text
    assert "| hopper-medium | 34.4 | TD3+BC | 40.0 ± 1.0 | 40.0 ± 1.0 |" in text
    assert "| walker2d-medium | 40.0 ± 1.0 † | 40.0 ± 1.0 † | 40.0 ± 1.0 † |" in text


def test_cost_table_gives_training_speed_per_kind_of_device():
    def summary(dataset, algo, kind, its):
        cost = {"device_kind": kind, "device_count": 1, "train_iterations_per_s": its}
        cost.update(wall_s=3600.0, compile_s=60.0, device_hours=1.0)
        return {"dataset": dataset, "algo": algo, "seeds": 3, "cost": cost}

    sums = {t: {} for t in report.TABLES}
    sums["locomotion"] = {
        "hopper-medium__edp_td3": summary("hopper-medium", "edp_td3", "cpu", 18.0),
        "walker2d-medium__edp_td3": summary("walker2d-medium", "edp_td3", "NVIDIA H200", 1690.0),
        "hopper-medium-replay__edp_td3": summary("hopper-medium-replay", "edp_td3", "cpu", 20.0),
        "hopper-medium__td3bc": summary("hopper-medium", "td3bc", "cpu", 34.0),
    }
    row = next(r for r in report.cost_section(sums) if r.startswith("| locomotion | 4 |"))
    # a median over GPU and CPU cells together would be a CPU or a GPU figure by majority
    assert row.endswith("| EDP-TD3 1690 GPU / 19 CPU, TD3+BC 34 CPU |"), row


def test_summary_numbers_use_eval_metrics():
    h = np.arange(24, dtype=float).reshape(12, 2)
    assert sm.seed_stats(h.max(0))["per_seed"] == [22.0, 23.0]
    stats = sm.seed_stats([1.0, 3.0])
    assert (stats["mean"], stats["std"]) == (2.0, 1.0)
    # --set values: the training CLI's grammar (Hydra's), a list, a word, a bool, a float
    assert [parse_override(a) for a in ("algo.hidden=[32,32]", "eval.backend=mjx")] == [
        ("algo.hidden", [32, 32]),
        ("eval.backend", "mjx"),
    ]
    assert parse_override("sampling.episode_noise=true") == ("sampling.episode_noise", True)
    assert parse_override("sampling.t_end=1e-3") == ("sampling.t_end", 0.001)
    with pytest.raises(ConfigError, match="without \\+ or ~"):
        parse_override("+train.steps=3")
    assert (
        runner.train_config(tables.TABLES["ablations"][0], runner.Settings()).algo.name == "edp_td3"
    )
    cfg = runner.train_config(tables.TABLES["antmaze"][0], runner.Settings())
    assert cfg.train.steps == 1_000_000 and cfg.env.name == "ant_maze" and cfg.maze == "umaze"
    assert (
        runner.train_config(tables.TABLES["locomotion"][0], runner.Settings()).train.steps
        == 2_000_000
    )


@pytest.mark.slow  # grouped training: test_train_group.py; runner grouping and cost shares: next test
def test_group_datasets_trains_one_program(workspace, iql_run, tmp_path, monkeypatch):
    """--group-datasets: hopper-medium and hopper-medium-replay EDP-IQL train in one program;
    the hopper-medium cell's summary is the solo run's (iql_run) to float32 rounding; run_info
    and the summaries say 4 runs shared the program; the summaries count its time once."""
    data = tmp_path / "data"
    data.mkdir()
    shutil.copy(workspace / "data" / "hopper-medium.hdf5", data)
    write_tiny_dataset(data / "hopper-medium-replay.hdf5", episodes=6, horizon=30, seed=1)
    monkeypatch.setenv("MJX_EDP_DATA_DIR", str(data))
    s = settings(tmp_path, group_datasets=True)
    cells = tables.select("locomotion", ["hopper-medium", "hopper-medium-replay", "edp_iql"])
    assert "in one program with hopper-medium-replay__edp_iql (4 runs)" in runner.describe_plan(
        runner.plan(cells, s), s
    )
    lines: list[str] = []
    out = runner.run(cells, s, echo=lines.append)
    assert out.done == [c.key for c in cells] and not out.failed
    assert sum("in one program with" in x for x in lines) == 1
    got = [json.loads(sm.summary_path(s.metrics, c).read_text()) for c in cells]
    for summ, other in zip(got, got[::-1], strict=True):
        assert summ["cost"]["runs_in_program"] == 4
        assert summ["cost"]["shared_with"] == [other["run_dir"]]
        assert summ["cost"]["wall_share_s"] == pytest.approx(summ["cost"]["wall_s"] / 2, abs=1e-3)
    solo_s, solo_cell, *_ = iql_run
    solo = json.loads(sm.summary_path(solo_s.metrics, solo_cell).read_text())
    np.testing.assert_allclose(got[0]["eval_per_seed"], solo["eval_per_seed"], rtol=1e-4)
    assert solo["cost"]["runs_in_program"] == 2 and solo["cost"]["shared_with"] == []
    assert runner.run(cells, s, echo=lambda _: None).skipped == [c.key for c in cells]
    # Deferred: both datasets' checkpoints in one evaluation program, the loop's scores.
    d = settings(tmp_path / "deferred", group_datasets=True, deferred_eval=True)
    assert runner.run(cells, d, echo=lambda _: None).done == [c.key for c in cells]
    for c, loop in zip(cells, got, strict=True):
        summ = json.loads(sm.summary_path(d.metrics, c).read_text())
        np.testing.assert_allclose(summ["eval_per_seed"], loop["eval_per_seed"], atol=1e-3)
        assert summ["cost"]["deferred_eval"]["programs"] == 1
        assert summ["cost"]["deferred_eval"]["share"] == 0.5


# EDP-TD3 and diffusion BC cells trained and evaluated in one program through the runner:
# test_experiments_long.py (its long run is that group; one training of it serves both tests).


def test_a_diverged_cell_leaves_its_group(monkeypatch, tmp_path):
    """A group whose run diverges: the diverged cell fails, the others train on without it."""
    from mjx_edp.train.loop import TrainingDiverged

    s = settings(tmp_path)
    cells = tables.select("locomotion", ["hopper-medium", "hopper-medium-replay", "edp_iql"])
    calls = []

    def fake(todo, s, on_chunk, deadline):
        calls.append([c.key for c in todo])
        if len(todo) == 2:
            raise TrainingDiverged("boom", [runner.train_config(todo[1], s).run_dir])
        return [Path("summary.json")]

    monkeypatch.setattr(runner, "_train_cells", fake)
    done, failed = runner._run_cells(cells, s, None, None)
    assert calls == [[c.key for c in cells], [cells[0].key]]
    assert done == [(cells[0], Path("summary.json"))] and failed == [(cells[1], "boom")]


@pytest.mark.slow
def test_antmaze_cell_and_trajectory_plot(tmp_path, monkeypatch):
    """Two tiny ant-maze training cells of one maze as the GPU runs them (one program, deferred
    evaluation), a learning curve, and the trajectory plot of a last checkpoint (ant-maze
    programs take minutes to compile on CPU: slow)."""
    from mjx_edp.experiments import figures

    data = tmp_path / "data"
    for name in ("antmaze-umaze", "antmaze-umaze-diverse"):
        write_tiny_dataset(data / f"{name}.hdf5", env_name="ant_maze", episodes=4, horizon=30)
    monkeypatch.setenv("MJX_EDP_DATA_DIR", str(data))
    monkeypatch.setenv("D4RL_DATASET_DIR", str(tmp_path / "no-d4rl"))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "no-minari"))
    s = settings(
        tmp_path, steps=20, eval_every=20, episodes=2, group_datasets=True, deferred_eval=True
    )
    cells = tables.select("antmaze", ["antmaze-umaze", "antmaze-umaze-diverse", "edp_iql"])
    out = runner.run(cells, s, echo=lambda _: None)
    assert sorted(out.done) == ["antmaze-umaze-diverse__edp_iql", "antmaze-umaze__edp_iql"]
    summ = json.loads(sm.summary_path(s.metrics, cells[0]).read_text())
    assert summ["family"] == "antmaze" and summ["config"]["env"]["name"] == "ant_maze"
    assert summ["config"]["eval"]["deferred"] and summ["cost"]["runs_in_program"] == 4
    assert all(0.0 <= x <= 100.0 for x in summ["rat"]["per_seed"])  # 100 x success rate
    assert summ["eval_flipped"]["steps"] == [20]  # the deferred evaluation counted flips
    assert all(0.0 <= x <= 1.0 for x in summ["eval_flipped"]["per_seed"][0])
    # the deferred evaluation kept the last checkpoint's paths beside each summary
    records = figures.committed_trajectories(s.metrics)
    assert sorted(records) == ["antmaze-umaze", "antmaze-umaze-diverse"]
    records["antmaze-umaze"].unlink()
    png, kept = figures.trajectories(
        Path(s.root) / cells[0].key, tmp_path / "fig", episodes=2, metrics_root=s.metrics
    )
    assert png.name == "trajectories_antmaze-umaze.png" and png.stat().st_size > 0
    assert kept == records["antmaze-umaze"] and kept.is_file()  # a table cell's run: kept
    with np.load(records["antmaze-umaze"]) as f:
        horizon = summ["config"]["env"]["episode_length"] or 700
        assert f["xy"].shape == (2, -(-horizon // figures.RECORD_STRIDE), 2)
        assert int(f["step"]) == 20
    assert figures.plot_trajectory_record(records["antmaze-umaze"], tmp_path / "f2").is_file()
    # Re-evaluating the two runs (one structure: the ablation cells of one env are such
    # programs) in one process with XLA's persistent cache on: one entry, as in fresh processes
    # (`batch.evaluate_runs` clears JAX's tracing caches; without, the second lowering differs).
    cache = tmp_path / "cache"
    code = (
        "import sys; from mjx_edp.eval import batch\n"
        "for d in sys.argv[1:]:\n"
        "    batch.evaluate_runs([batch.load_run(d, 'last')], 2, None, 'mjx')\n"
    )
    env = os.environ | {"JAX_COMPILATION_CACHE_DIR": str(cache), "JAX_PLATFORMS": "cpu"}
    dirs = [str(Path(s.root) / c.key) for c in cells]
    r = subprocess.run([sys.executable, "-c", code, *dirs], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    assert len([p for p in cache.iterdir() if p.name.startswith("jit_evaluate")]) == 1
    sums = report.load_summaries(s.metrics)
    assert figures.learning_curves(sums["antmaze"], "antmaze", tmp_path / "c.png").is_file()


def test_loop_evaluated_antmaze_runs_get_a_trajectory_record(tmp_path, monkeypatch):
    """The training loop's evaluations keep no torso paths (the CPU path evaluates in the loop),
    so the runner rolls out an ant-maze run's last checkpoint once more for the record; not a
    locomotion run, nor one whose deferred evaluation already kept one."""
    from mjx_edp.experiments import figures

    s = settings(tmp_path, steps=30, eval_every=10, episodes=4)
    cfgs = [
        runner.train_config(tables.select("antmaze", [d, "edp_iql"])[0], s)
        for d in ("antmaze-umaze", "antmaze-umaze-diverse")
    ]
    cfgs.insert(
        1, runner.train_config(tables.select("locomotion", ["hopper-medium", "edp_iql"])[0], s)
    )
    loaded, calls = [], []
    monkeypatch.setattr(batch, "load_run", lambda d, which: loaded.append((d, which)) or d)

    def fake_evaluate(runs, episodes, seed, backend, record_xy=False):
        calls.append((len(runs), episodes, backend, record_xy))
        shape = (1, s.seeds, episodes)
        res = {"steps": [30], "xy": np.ones((*shape, 5, 2)), "goal": np.zeros((*shape, 2)),
               "success": np.ones(shape, bool), "scores": np.ones(shape)}  # fmt: skip
        return [res for _ in runs], {}

    monkeypatch.setattr(batch, "evaluate_runs", fake_evaluate)
    out = runner._last_trajectories(cfgs, skip={2})
    assert list(out) == [0] and str(out[0]["dataset"]) == "antmaze-umaze"
    assert loaded == [(cfgs[0].run_dir, [30])]
    assert calls == [(1, figures.RECORD_EPISODES, cfgs[0].eval.backend, True)]
    assert out[0]["xy"].shape == (figures.RECORD_EPISODES, 3, 2) and int(out[0]["step"]) == 30
    assert runner._last_trajectories(cfgs[1:2], skip=set()) == {}  # locomotion: no evaluation
    assert len(calls) == 1


def test_deferred_evaluation_merges_flip_rates(tmp_path, monkeypatch):
    """An ant-maze run's deferred evaluation adds its checkpoints' per-seed flip rates to those
    its checkpoint already holds (a run evaluated in part by the loop), keyed by step."""
    s = settings(tmp_path, steps=30, eval_every=10, episodes=4)
    cfg = runner.train_config(tables.select("antmaze", ["antmaze-umaze", "edp_iql"])[0], s)
    recorded = sm.RecordedEvals([10], [[5.0] * s.seeds], {10: [0.5] * s.seeds}, 10)
    monkeypatch.setattr(sm, "recorded_evals", lambda d: recorded)
    monkeypatch.setattr(batch, "load_run", lambda d, which: d)
    flipped = np.zeros((2, s.seeds, 4), bool)
    flipped[1, 0, :3] = True  # step 30, seed 0: 3 of 4 episodes

    def fake_evaluate(runs, episodes, seed, backend, record_xy=False):
        shape = (2, s.seeds, 4)
        res = {"steps": [20, 30], "xy": np.ones((*shape, 5, 2)), "goal": np.zeros((*shape, 2)),
               "success": np.ones(shape, bool), "scores": np.ones(shape), "flipped": flipped}  # fmt: skip
        return [res], {}

    monkeypatch.setattr(batch, "evaluate_runs", fake_evaluate)
    (out,) = runner._deferred_evaluation([cfg]).values()
    assert out["steps"] == [10, 20, 30]
    assert out["flipped"] == {
        10: [0.5] * s.seeds,
        20: [0.0] * s.seeds,
        30: [0.75] + [0.0] * (s.seeds - 1),
    }
    assert sm.flipped_field(out["flipped"])["steps"] == [10, 20, 30]
    assert sm.flipped_field({}) is None


def test_antmaze_failure_section():
    base = {"eval_steps": [10, 20], "eval_per_seed": [[0.0, 10.0], [20.0, 40.0]]}
    sums = {
        "antmaze": {
            "antmaze-umaze__edp_iql": base
            | {"eval_flipped": {"steps": [10, 20], "per_seed": [[0.1, 0.1], [0.3, 0.5]]}},
            "antmaze-umaze__diffusion_bc": base,  # written before flips were counted
        }
    }
    text = "\n".join(report.antmaze_failure_section(sums))
    assert "| antmaze-umaze | EDP-IQL | 20 | 30.0 | 40.0 |" in text
    assert f"| antmaze-umaze | diffusion BC | 20 | 30.0 | {report.DASH} |" in text
    assert f"| {report.DASH} |" in "\n".join(report.antmaze_failure_section({}))


def test_summary_of_run_needs_the_same_run(tmp_path, monkeypatch):
    """`report --trajectories RUN_DIR` keeps a record only beside the summary of that very run:
    named by its cell key, at its last step, with the scores its checkpoint holds."""
    from mjx_edp.experiments import figures

    root = tmp_path / "metrics"
    (root / "antmaze").mkdir(parents=True)
    run_dir = tmp_path / "runs" / "antmaze-umaze__edp_iql"
    run_dir.mkdir(parents=True)
    summ = {"steps": 20, "eval_steps": [10, 20], "eval_per_seed": [[1.0, 2.0], [3.0, 4.0]]}
    path = root / "antmaze" / "antmaze-umaze__edp_iql.json"
    path.write_text(json.dumps(summ))
    history = {"v": sm.RecordedEvals([10, 20], [[1.0, 2.0], [3.0, 4.0]], {}, 20)}
    monkeypatch.setattr(sm, "recorded_evals", lambda d: history["v"])
    assert figures.summary_of_run(root, run_dir) == path
    history["v"] = sm.RecordedEvals([], [], {}, 20)  # deferred evaluation: scores in the summary
    assert figures.summary_of_run(root, run_dir) == path
    history["v"] = sm.RecordedEvals([10], [[1.0, 2.5]], {}, 20)  # another run of the same cell
    assert figures.summary_of_run(root, run_dir) is None
    history["v"] = sm.RecordedEvals([10, 20], [[1.0, 2.0], [3.0, 4.0]], {}, 10)  # not the last
    assert figures.summary_of_run(root, run_dir) is None
    other = tmp_path / "runs" / "my_run"
    other.mkdir()
    assert figures.summary_of_run(root, other) is None  # not a table cell's run directory


def test_trajectory_record_round_trip(tmp_path):
    """An evaluation result's last checkpoint, seed 0, first episodes: written beside the
    summary, found by the report (EDP-IQL before EDP-TD3), and drawn over its maze."""
    from mjx_edp.experiments import figures

    rng = np.random.default_rng(0)
    ckpts, seeds, episodes, horizon = 3, 2, 12, 9
    res = {
        "steps": [10, 20, 30],
        "xy": rng.uniform(0, 8, (ckpts, seeds, episodes, horizon, 2)).astype(np.float32),
        "goal": rng.uniform(0, 8, (ckpts, seeds, episodes, 2)).astype(np.float32),
        "success": rng.uniform(size=(ckpts, seeds, episodes)) > 0.5,
    }
    rec = figures.trajectory_record(res, "antmaze-umaze", "edp_td3", "umaze")
    assert "flipped" not in rec  # an evaluation from before flips were counted
    res["flipped"] = rng.uniform(size=(ckpts, seeds, episodes)) > 0.5
    n = figures.RECORD_EPISODES
    assert (
        figures.trajectory_record(res, "antmaze-umaze", "edp_td3", "umaze")["flipped"].tolist()
        == res["flipped"][-1, 0, :n].tolist()
    )
    assert rec["xy"].shape == (n, -(-horizon // figures.RECORD_STRIDE), 2)
    np.testing.assert_allclose(rec["xy"], res["xy"][-1, 0, :n, :: figures.RECORD_STRIDE], atol=1e-2)
    assert int(rec["step"]) == 30 and rec["success"].tolist() == res["success"][-1, 0, :n].tolist()
    root = tmp_path / "metrics"
    td3 = figures.trajectory_path(root / "antmaze" / "antmaze-umaze__edp_td3.json")
    assert td3.name == "antmaze-umaze__edp_td3.trajectory.npz"
    figures.write_trajectory(td3, rec)
    assert figures.committed_trajectories(root) == {"antmaze-umaze": td3}
    iql = figures.write_trajectory(
        root / "antmaze" / "antmaze-umaze__edp_iql.trajectory.npz",
        figures.trajectory_record(res, "antmaze-umaze", "edp_iql", "umaze"),
    )
    assert figures.committed_trajectories(root) == {"antmaze-umaze": iql}
    png = figures.plot_trajectory_record(iql, tmp_path / "fig")
    assert png.name == "trajectories_antmaze-umaze.png" and png.stat().st_size > 0
    assert not list((root / "antmaze").glob("*.tmp*"))
    out = tmp_path / "docs" / "RESULTS.md"
    rc = main(["report", "--metrics", str(root), "--out", str(out), "--figures",
               str(tmp_path / "docs" / "results"), "--datasets-md", str(tmp_path / "none.md")])  # fmt: skip
    assert rc == 0
    assert (
        "![trajectories_antmaze-umaze](results/trajectories_antmaze-umaze.png)" in out.read_text()
    )


def test_a_summary_is_never_replaced_by_a_concurrent_one(tmp_path):
    """Two commands on one cell: the second summary at the same length is refused, not written
    over the first; a longer one (an extended run) replaces it."""
    path = tmp_path / "locomotion" / "hopper-medium__td3bc.json"
    sm.write_summary(path, {"steps": 100, "run_dir": "gpu/run"})
    with pytest.raises(sm.SummaryExists, match="not replaced"):
        sm.write_summary(path, {"steps": 100, "run_dir": "cpu/run"})
    assert json.loads(path.read_text())["run_dir"] == "gpu/run"
    sm.write_summary(path, {"steps": 200, "run_dir": "gpu/run"})
    assert json.loads(path.read_text())["steps"] == 200


def test_an_algorithm_selects_its_evaluation_cells():
    """--only ALGO keeps the cells evaluated from ALGO's checkpoints too."""
    got = tables.select("table6", ["hopper-medium", "td3bc"])
    assert [c.algo for c in got] == ["td3bc", "td3bc_eas"]
    got = tables.select("all", ["walker2d-medium", "edp_td3"])
    assert sorted({c.table for c in got}) == ["ablations", "locomotion"]  # Table 6's is Table 5's
    assert len([c for c in got if c.table == "ablations"]) == 8
    assert {c.source_algo for c in got if c.source is not None} == {"edp_td3"}


def test_generate_backend_reaches_the_generator(tmp_path, monkeypatch):
    """--generate-backend c: a missing dataset is generated with C physics (the datasets of
    docs/datasets.md) whatever the machine; it implies --generate (the cell is not blocked)."""
    from mjx_edp.data import registry

    for var in ("MJX_EDP_DATA_DIR", "D4RL_DATASET_DIR", "MINARI_DATASETS_PATH"):
        monkeypatch.setenv(var, str(tmp_path / var))
    calls = []

    def fake(name, **options):
        calls.append((name, options))
        raise RuntimeError("generation stops here")

    monkeypatch.setattr(registry, "generate_dataset", fake)
    s = settings(tmp_path, generate=True, generate_backend="c")
    (cell,) = tables.select("locomotion", ["walker2d-medium", "td3bc"])
    assert runner.status(cell, s).action == "new"
    with pytest.raises(RuntimeError, match="stops here"):
        runner._train_cells([cell], s, None, None)
    assert calls == [("walker2d-medium", {"backend": "c"})]
    args = ["run", "locomotion", "--only", "walker2d-medium", "td3bc", "--dry-run"]
    assert main([*args, "--root", str(tmp_path / "r"), "--generate-backend", "c"]) == 0


def test_session_time_of_a_killed_session_is_estimated_from_its_metrics():
    """A session that never recorded its time (killed before the fix of 2026-12-15) counts the
    chunks and evaluations it wrote up to the step the next session resumed from."""
    rows = [{"step": s, "train/iterations_per_s": 10.0} for s in (100, 200, 300, 400)]
    rows[1]["eval/seconds"] = 5.0
    sessions = [{"from_step": 0}, {"from_step": 200, "run_s": 7.0}]
    assert sm.session_seconds(sessions, rows) == [100 / 10 + 100 / 10 + 5.0, 7.0]
    # The last session killed too: all its rows count.
    assert sm.session_seconds([{"from_step": 200}], rows) == [20.0]


def test_report_checks_that_one_sampler_evaluated_twice_agrees():
    """The ablation cells tau = 1 and noise 1 are one sampler: the report says where they differ."""
    from mjx_edp.experiments.tables import noise_name, tau_name

    def cell(scores, device="cpu"):
        rat = {"mean": float(np.mean(scores)), "std": 0.0, "per_seed": []}
        return {"scores_per_seed": scores, "rat": rat, "cost": {"device_kind": device}}

    sums = {t: {} for t in report.TABLES}
    sums["ablations"] = {
        f"hopper-medium__{tau_name(1.0)}": cell([[30.0, 31.0]]),
        f"hopper-medium__{noise_name(1.0)}": cell([[30.0, 31.0]]),
    }
    assert report.same_sampler_check(sums)[0].startswith("tau = 1 and noise 1 (one sampler")
    sums["ablations"][f"walker2d-medium__{tau_name(1.0)}"] = cell([[26.0, 27.0]], "H100")
    sums["ablations"][f"walker2d-medium__{noise_name(1.0)}"] = cell([[26.0, 36.0]], "H100")
    text = report.same_sampler_check(sums)[0]
    assert "equal to the bit on hopper-medium; different on walker2d-medium (H100" in text
    assert "up to 9.0 apart" in text
    assert report.same_sampler_check({t: {} for t in report.TABLES}) == []


def test_report_sets_eas_beside_one_sample_at_the_first_and_last_checkpoint():
    """RAT over a short run averages its whole curve: the section shows EAS against the no-EAS
    re-evaluations checkpoint by checkpoint and counts where EAS ends best."""
    from mjx_edp.experiments.tables import noise_name, tau_name

    steps = [10_000, 20_000]

    def ablation(scores):
        rat = {"mean": float(np.mean(scores)), "std": 0.0, "per_seed": []}
        return {"checkpoint_steps": steps, "scores_per_seed": scores, "rat": rat}

    eas = [[1.0, 3.0], [50.0, 52.0]]  # worse first, best last
    sums = {t: {} for t in report.TABLES}
    sums["locomotion"]["halfcheetah-medium__edp_td3"] = {
        "eval_steps": steps,
        "eval_per_seed": eas,
        "rat": {"mean": float(np.mean(eas)), "std": 0.0, "per_seed": []},
    }
    sums["ablations"] = {
        f"halfcheetah-medium__{tau_name(1.0)}": ablation([[20.0, 20.0], [40.0, 40.0]]),
        f"halfcheetah-medium__{noise_name(0.0)}": ablation([[30.0, 30.0], [45.0, 45.0]]),
    }
    lines = report.eas_stage_section(sums)
    row = next(x for x in lines if x.startswith("| halfcheetah-medium |"))
    assert row == (
        "| halfcheetah-medium | 10k / 20k | 2.0 | 20.0 | 30.0 | 51.0 | 40.0 | 45.0 | 26.5 | 30.0 "
        "| 37.5 |"
    )
    assert (
        "last checkpoint on 1 of 1 datasets (halfcheetah-medium), by RAT on 0 (none)" in (lines[-2])
    )
    del sums["ablations"][f"halfcheetah-medium__{noise_name(0.0)}"]
    assert report.eas_stage_section(sums) == []  # a run without both re-evaluations: no section


def test_long_report_measures_each_cells_trend_at_the_end():
    """RAT's window against the 10 evaluations before it, and each seed's slope over the second
    half, per 100k steps; a curve shorter than two windows is left out, none gives no section."""
    steps = [10_000 * (i + 1) for i in range(40)]  # 400k steps
    # seed 0 rises 1 point per 10k (10 per 100k), seed 1 is flat at 50
    rising = [[s / 10_000, 50.0] for s in steps]
    long = {t: {} for t in report.TABLES}
    long["locomotion"]["hopper-medium__edp_td3"] = {
        "eval_steps": steps,
        "eval_per_seed": rising,
        "one_sample": {"eval_steps": steps, "eval_per_seed": [[1.0, -s / 20_000] for s in steps]},
    }
    long["locomotion"]["walker2d-medium__td3bc"] = {"eval_steps": steps, "eval_per_seed": rising}
    long["locomotion"]["hopper-medium__td3bc"] = {
        "eval_steps": steps[:19],
        "eval_per_seed": [[1.0, 1.0]] * 19,  # 19 evaluations: too few for two windows of 10
    }
    lines = report.long_trend_section(long)
    assert lines[0] == "### Long runs: still improving when they stop?"
    # previous 10: seed 0 at 21..30 (mean 25.5), seed 1 at 50; last 10: 31..40 (35.5) and 50
    # one sample: seed 0 flat, seed 1 falling 5 per 100k
    assert (
        "| hopper-medium | EDP-TD3 | 37.8 | 42.8 | +5.0 | 1 of 2 | +5.00 ± 5.00 | -2.50 ± 2.50 |"
        in lines
    )
    assert "| walker2d-medium | TD3+BC | 37.8 | 42.8 | +5.0 | 1 of 2 | +5.00 ± 5.00 | — |" in lines
    assert not any(x.startswith("| hopper-medium | TD3+BC |") for x in lines)
    del long["locomotion"]["hopper-medium__edp_td3"], long["locomotion"]["walker2d-medium__td3bc"]
    assert report.long_trend_section(long) == []


def test_long_report_compares_algorithms_on_the_datasets_both_have():
    """The paired averages use only the datasets both rows measured, not each row's own."""
    long = {t: {} for t in report.TABLES}

    def cell(d, a, rat):
        long["locomotion"][f"{d}__{a}"] = {"rat": {"mean": rat, "std": 0.0}}

    cell("hopper-medium", "edp_td3", 40.0)
    cell("walker2d-medium", "edp_td3", 80.0)
    cell("walker2d-medium-replay", "edp_td3", 70.0)  # no TD3+BC row: left out of the pair
    cell("hopper-medium", "td3bc", 50.0)
    cell("walker2d-medium", "td3bc", 90.0)
    cell("halfcheetah-medium", "td3bc", 10.0)  # no EDP-TD3 row: left out too
    lines = report.long_paired_averages(long)
    # the paper's Table 5: EDP-TD3 81.9 and 86.9, TD3+BC 54.0 and 53.4
    assert lines[-1] == (
        "| locomotion | EDP-TD3 against TD3+BC | 2 | hopper-medium, walker2d-medium | "
        "60.0 against 70.0 | 84.4 against 53.7 |"
    )
    assert len(lines) == 5  # no diffusion BC row, no ant-maze pair
    del long["locomotion"]["hopper-medium__td3bc"], long["locomotion"]["walker2d-medium__td3bc"]
    assert report.long_paired_averages(long) == []


def test_report_says_whether_the_rows_still_rise_when_the_runs_stop():
    """Last 3 evaluations against the 3 before them, per algorithm over its datasets; a curve
    too short for both windows is left out, and a table with none has no section."""

    def cell(curve):
        return {"eval_per_seed": [[x, x + 2.0] for x in curve], "steps": 60, "eval_every": 10}

    sums = {t: {} for t in report.TABLES}
    sums["locomotion"]["hopper-medium__edp_td3"] = cell([0, 0, 0, 10, 10, 10])  # rising by 10
    sums["locomotion"]["walker2d-medium__edp_td3"] = cell([8, 8, 8, 6, 6, 6])  # falling by 2
    sums["locomotion"]["hopper-medium__td3bc"] = cell([1, 2, 3, 4, 5])  # 5 evaluations: too few
    lines = report.trend_section(sums, "locomotion")
    assert lines[0] == "### Locomotion: still improving when the runs stop?"
    assert "(60 steps, evaluated every 10)" in lines[2]
    assert "| EDP-TD3 | 2 | 5.0 | 9.0 | +4.0 | -2.0 .. +10.0 | 1 of 2 | 9.0 |" in lines
    assert not any(x.startswith("| TD3+BC |") for x in lines)
    assert report.trend_section(sums, "antmaze") == []
