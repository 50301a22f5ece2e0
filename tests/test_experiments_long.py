"""The long-run tooling of `python -m mjx_edp.experiments`: the evaluation protocol of a
paper-length run (few episodes per evaluation, many for the RAT window, one more evaluation
with one sample), a run that stops early against its time budget, and a detached run
collected later with its summaries and last checkpoints."""

from __future__ import annotations

import dataclasses
import json
import tarfile
from pathlib import Path

import numpy as np
import pytest
from test_experiments import settings
from test_train_support import write_tiny_dataset

from mjx_edp.eval import metrics as em
from mjx_edp.experiments import detach, runner, tables
from mjx_edp.experiments import summary as sm
from mjx_edp.experiments.__main__ import main


@pytest.fixture(scope="module")
def long_run(tmp_path_factory):
    """EDP-TD3 and diffusion BC on tiny hopper-medium data, 120 steps evaluated every 10 (12
    evaluations: two more than RAT's window), 2 episodes each but 5 for the last 10, and once
    more with one sample: one grouped program, deferred evaluation compiled while training.
    Also the runner's grouping of the two algorithms' cells (test_edp_td3_and_diffusion_bc_...)."""
    root = tmp_path_factory.mktemp("long")
    write_tiny_dataset(root / "data" / "hopper-medium.hdf5", episodes=8, horizon=40)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MJX_EDP_DATA_DIR", str(root / "data"))
        mp.setenv("D4RL_DATASET_DIR", str(root / "no-d4rl"))
        mp.setenv("MINARI_DATASETS_PATH", str(root / "no-minari"))
        s = settings(
            root,
            steps=120,
            episodes=2,
            eval_every=10,
            group_datasets=True,
            deferred_eval=True,
            final_episodes=5,
            one_sample=True,
            compile_ahead=True,
        )
        cells = tables.select("locomotion", ["hopper-medium", "edp_td3", "diffusion_bc"])
        plan = runner.describe_plan(runner.plan(cells, s), s)
        out = runner.run(cells, s, echo=lambda _: None)
        yield root, s, cells, out, plan


def test_episode_plan_splits_the_rat_window():
    cfg = runner.train_config(
        tables.select("locomotion", ["hopper-medium", "td3bc"])[0],
        runner.Settings(steps=150, eval_every=10, episodes=10, deferred_eval=True),
    )
    steps = runner.eval_steps(cfg)
    plan = runner.episode_plan(cfg, steps, 100)
    assert plan == [(10, list(range(10, 60, 10))), (100, list(range(60, 160, 10)))]
    assert len(plan[1][1]) == em.RAT_WINDOW
    assert runner.episode_plan(cfg, steps, None) == [(10, steps)]
    assert runner.episode_plan(cfg, steps[:3], 100) == [(10, steps[:3])]


def test_accelerator_evaluations_are_not_split_into_blocks(monkeypatch):
    """On an accelerator a run's policy block stays None, so the long protocol's 100-episode
    evaluations of a run trained with `eval.episodes=10` run as one batch, not as blocks of 10
    in eight compacted stages (each a copy of the EAS policy to compile); a config stored with
    the block of all its episodes reads back as no block."""
    import jax

    from mjx_edp.eval.evaluator import stage_sizes
    from mjx_edp.run.config import RunConfig

    cfg = runner.train_config(
        tables.select("locomotion", ["hopper-medium", "edp_td3"])[0],
        runner.Settings(steps=1000, eval_every=100, episodes=10, deferred_eval=True),
    )
    assert cfg.eval.policy_block == 25  # this CPU: the cache-sized blocks
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    gpu_eval = {"policy_block": None, "backend": "mjx"}
    unresolved = {**cfg.to_dict(), "eval": {**cfg.to_dict()["eval"], **gpu_eval}}
    on_gpu = RunConfig.from_dict(unresolved).resolve()
    assert on_gpu.eval.policy_block is None
    assert stage_sizes(100, on_gpu.eval.policy_block) == [100]
    stored = {**cfg.to_dict(), "eval": {**cfg.to_dict()["eval"], "policy_block": 10}}
    assert RunConfig.from_stored(stored).eval.policy_block is None
    assert len(stage_sizes(100, 10)) == 8  # what such a config did before
    kept = {**cfg.to_dict(), "eval": {**cfg.to_dict()["eval"], "policy_block": 25}}
    assert RunConfig.from_stored(kept).eval.policy_block == 25


def test_long_protocol_summaries(long_run):
    _, s, cells, out, _ = long_run
    assert out.done == [c.key for c in cells] and not out.failed
    for c in cells:
        summ = json.loads(sm.summary_path(s.metrics, c).read_text())
        assert summ["eval_steps"] == list(range(10, 130, 10))
        assert summ["episodes"] == 2 and summ["final_episodes"] == 5
        # two episode counts x (EAS, one sample): four evaluation programs for both cells
        assert summ["cost"]["deferred_eval"]["programs"] == 4
        # all four compiled while the runs trained (`--compile-ahead`)
        assert summ["cost"]["deferred_eval"]["precompiled"] == 4
        one = summ["one_sample"]
        assert one["sampling_overrides"] == {"num_candidates": 1}
        assert one["eval_steps"] == summ["eval_steps"]
        h = np.asarray(one["eval_per_seed"])
        assert h.shape == (12, 2) and np.isfinite(h).all()
        assert one["rat"]["per_seed"] == pytest.approx(h[-em.RAT_WINDOW :].mean(0).tolist())
        # one sample is another evaluation than EAS over 4 candidates
        assert not np.allclose(h, summ["eval_per_seed"])


def test_edp_td3_and_diffusion_bc_cells_train_and_evaluate_in_one_program(long_run):
    """The runner groups the two algorithms' cells of a dataset (diffusion BC is EDP-TD3 with
    eta = 0), and the deferred evaluation takes both runs' checkpoints in one program although
    their agents' static configs differ in eta: four programs for the two cells, not eight."""
    _, s, cells, out, plan = long_run
    assert [c.algo for c in cells] == ["edp_td3", "diffusion_bc"]
    assert "in one program with hopper-medium__diffusion_bc (4 runs)" in plan
    assert out.done == [c.key for c in cells] and not out.failed
    got = [json.loads(sm.summary_path(s.metrics, c).read_text()) for c in cells]
    for summ, other in zip(got, got[::-1], strict=True):
        cost = summ["cost"]
        assert cost["runs_in_program"] == 4 and cost["deferred_eval"]["programs"] == 4
        # the program's time is counted once: each cell carries half of it
        assert cost["shared_with"] == [other["run_dir"]]
        assert cost["wall_share_s"] == pytest.approx(cost["wall_s"] / 2, abs=1e-3)
        assert cost["deferred_eval"]["share"] == 0.5


def test_a_summary_with_another_protocol_conflicts(long_run):
    root, s, cells, *_ = long_run
    import dataclasses

    with pytest.raises(runner.ExperimentError, match="final episodes: 5 -> None"):
        runner.status(cells[0], dataclasses.replace(s, final_episodes=None))
    assert runner.status(cells[0], s).action == "done"


def test_protocol_flags_need_deferred_evaluation(tmp_path, capsys):
    with pytest.raises(runner.ExperimentError, match="--deferred-eval"):
        runner.Settings(one_sample=True)
    argv = ["run", "locomotion", "--dry-run", "--final-episodes", "100"]
    assert main(argv + ["--root", str(tmp_path)]) == 2
    assert "add --deferred-eval" in capsys.readouterr().err


def test_eval_reserve_comes_off_the_training_budget(long_run, tmp_path, monkeypatch):
    """--eval-reserve: the training group's deadline is the time budget less the reserve (the
    deferred evaluation runs after it), and --stop-early reaches the hook."""
    import dataclasses
    import time

    from mjx_edp.experiments import group

    _, s, cells, *_ = long_run
    seen = []
    real = runner._budget_hook

    def spy(cfg, deadline, on_chunk, stop_early=False, busy=None):
        seen.append((deadline, stop_early))
        return real(cfg, deadline, on_chunk, stop_early, busy=busy)

    class Stop(Exception):
        pass

    def no_training(cfgs, on_chunk=None):
        raise Stop

    monkeypatch.setattr(runner, "_budget_hook", spy)
    monkeypatch.setattr(group, "train_group", no_training)
    fresh = dataclasses.replace(
        s,
        root=str(tmp_path / "runs"),
        metrics=str(tmp_path / "m"),
        time_budget=1000.0,
        eval_reserve=300.0,
        stop_early=True,
    )
    t0 = time.perf_counter()
    with pytest.raises(Stop):
        runner.run(cells, fresh, echo=lambda _: None)
    ((deadline, stop_early),) = seen
    assert stop_early and deadline - t0 == pytest.approx(700.0, abs=30.0)


def test_detached_run_and_collect(long_run, tmp_path, capsys):
    root, s, cells, *_ = long_run
    job = detach.start(
        ["run", "locomotion", "--dry-run", "--only", "hopper-medium", "--root", s.root],
        s.root,
    )
    assert Path(job["log"]).parent == detach.jobs_dir(s.root)
    out = tmp_path / "collected"
    rc = detach.collect(s.root, s.metrics, out, wait=120, checkpoints=True, max_mb=50)
    assert rc == 0
    text = capsys.readouterr().out
    assert f"job {job['job']}: exited (exit 0)" in text
    assert "hopper-medium__edp_td3" in (out / f"{job['job']}.log").read_text()
    with tarfile.open(out / "metrics.tar.gz") as tar:
        names = tar.getnames()
    assert f"metrics/locomotion/{cells[0].key}.json" in names
    for c in cells:  # each cell's last checkpoint, with the run's config, loadable again
        with tarfile.open(out / f"locomotion__{c.key}.ckpt.tar.gz") as tar:
            tar.extractall(tmp_path / "unpacked", filter="data")
        from mjx_edp.eval import batch

        run = batch.load_run(tmp_path / "unpacked" / c.key, "last")
        assert run.steps == [120]
    # a size cap leaves a checkpoint out and says so
    assert detach.collect(s.root, s.metrics, tmp_path / "small", checkpoints=True, max_mb=1e-6) == 0
    assert "over --max-checkpoint-mb" in capsys.readouterr().out


def test_evaluation_copies_act_as_the_run_and_refuse_to_resume(long_run, tmp_path, capsys):
    """`collect --eval-checkpoints`: each cell's RAT-window checkpoints, only what `act` reads
    kept (EDP's optimiser states and target networks are zeros), act as the originals with the
    same keys, with EAS and without; training refuses to resume from them."""
    import jax

    from mjx_edp.eval import batch
    from mjx_edp.run import checkpoint as ck
    from mjx_edp.run.config import RunConfig
    from mjx_edp.train import loop

    root, s, cells, *_ = long_run
    out = tmp_path / "collected"
    assert main(["collect", "--root", s.root, "--metrics", s.metrics, "--out", str(out),
                 "--eval-checkpoints"]) == 0  # fmt: skip
    assert "10 checkpoints" in capsys.readouterr().out
    cell = cells[0]  # EDP-TD3
    with tarfile.open(out / f"locomotion__{cell.key}.eval.tar.gz") as tar:
        tar.extractall(tmp_path / "unpacked", filter="data")
    copy_dir = tmp_path / "unpacked" / cell.key
    copy, orig = (
        batch.load_run(copy_dir, [110, 120]),
        batch.load_run(Path(s.root) / cell.key, [110, 120]),
    )
    assert copy.steps == [110, 120] and ck.saved_steps(copy_dir) == list(range(30, 130, 10))
    zeroed = [
        jax.tree_util.keystr(p)
        for (p, a), b in zip(jax.tree_util.tree_leaves_with_path(copy.states), jax.tree.leaves(orig.states), strict=True)
        if not np.array_equal(a, b)
    ]  # fmt: skip
    assert any(".critic_opt" in z for z in zeroed) and any(".policy_target" in z for z in zeroed)
    assert not any(z.startswith((".policy[", ".critic[")) for z in zeroed)
    # evaluation only calls `act`: the same actions from both, with EAS (the critic) and without
    obs = jax.random.normal(jax.random.PRNGKey(1), (16, copy.obs_dim))
    assert copy.spec.sampling.num_candidates > 1  # the run evaluates with EAS
    for sampling in (copy.spec.sampling, dataclasses.replace(copy.spec.sampling, num_candidates=1)):
        act = jax.jit(copy.spec.agent.act, static_argnums=3)
        a, b = (
            act(jax.tree.map(lambda x: x[-1, 0], r.states), obs, jax.random.PRNGKey(2), sampling)
            for r in (copy, orig)
        )
        np.testing.assert_array_equal(a, b)
    # resuming it is refused, naming why
    cfg = RunConfig.from_stored(json.loads((copy_dir / ck.CONFIG_FILE).read_text())["config"])
    more = dataclasses.replace(
        cfg, train=dataclasses.replace(cfg.train, steps=140), run_dir=str(copy_dir)
    )
    with pytest.raises(ck.CheckpointError, match="holds only what evaluation reads"):
        loop.train(more)


def test_report_shows_the_long_runs(long_run, tmp_path):
    from mjx_edp.experiments import figures, report

    _, s, cells, *_ = long_run
    long = report.load_summaries(s.metrics)
    png = figures.learning_curves(long["locomotion"], "locomotion", tmp_path / "curves.png")
    text = report.render({}, {}, long=long, long_figures={"locomotion": "curves.png"})
    section = text[text.index("## Long runs") : text.index("## Protocol")]
    assert "2 episodes per seed (5 for each of the last 10)" in section
    for c in cells:
        summ = json.loads(sm.summary_path(s.metrics, c).read_text())
        row = (
            f"| hopper-medium | — | {tables.ALGO_LABELS[c.algo]} | 120 | "
            f"{report.ms(summ['rat'])} | {report.ms(summ['oms'])} | "
            f"{report.ms(summ['one_sample']['rat'])} | {report.ms(summ['one_sample']['oms'])} |"
        )
        assert row in section
    assert "![learning curves, locomotion, long runs](curves.png)" in section
    # what is left of the long tables, with the command at these runs' protocol
    assert "--steps 120 --episodes 2 --final-episodes 5 --one-sample" in section
    todo = "| locomotion | diffusion BC | 3 | `walker2d-medium halfcheetah-medium "
    assert todo + "halfcheetah-medium-expert diffusion_bc` |" in section
    assert "| locomotion | EDP-TD3 | 8 | `hopper-medium-replay " in section
    assert "| antmaze | EDP-IQL | 6 |" in section
    assert png.is_file() and png.stat().st_size > 10_000
    assert "no long run yet" in report.render({}, {})
    assert "Samplers on the long runs" not in section
    # a long samplers cell gets the samplers table inside the long section
    name = tables.sampler_name("pp2m_logsnr", 50)
    cost = {"program": {"run_s": 9.0}, "device_kind": "NVIDIA H200", "device_count": 1}
    rat = {"mean": 61.5, "std": 2.0, "per_seed": []}
    cell = {"rat": rat, "cost": cost, "episodes": 10}
    long["samplers"] = {f"halfcheetah-medium-expert__{name}": cell}
    text = report.render({}, {}, long=long)
    section = text[text.index("### Samplers on the long runs") : text.index("## Protocol")]
    assert "last 10 checkpoints, 10 episodes per seed at each:" in section
    row = next(x for x in section.splitlines() if x.startswith("| halfcheetah-medium-expert |"))
    assert row.split(" | ")[5] == "61.5 ± 2.0"
    # the long ant-maze cells' trajectory figures go to the long section, the others' stay out
    for name in ("trajectories_antmaze-umaze.png", "trajectories_antmaze-umaze_long.png"):
        (tmp_path / name).write_bytes(b"")
    short, long_figs = figures.trajectory_figures(tmp_path)
    assert [p.name for p in short] == ["trajectories_antmaze-umaze.png"]
    assert [p.name for p in long_figs] == ["trajectories_antmaze-umaze_long.png"]
    text = report.render(
        {}, {}, long=long, long_trajectories=["r/trajectories_antmaze-umaze_long.png"]
    )
    section = text[text.index("## Long runs") : text.index("## Protocol")]
    assert "![trajectories_antmaze-umaze_long](r/trajectories_antmaze-umaze_long.png)" in section


def test_report_sets_a_run_trained_with_another_critic_sampler_beside_the_long_run():
    from mjx_edp.experiments import report

    paper_s = {"method": "dpm_solver", "order": 3, "spacing": "time_uniform", "nfe": 15}
    pp3s = {"method": "dpm_solver_pp_3s", "order": 3, "spacing": "time_quadratic", "nfe": 15}

    def cell(rat: float, critic: dict, sets: dict) -> dict:
        stat = {"mean": rat, "std": 1.0, "per_seed": []}
        return {
            "dataset": "hopper-medium-expert", "algo": "edp_td3", "steps": 1000, "seeds": 3,
            "eval_every": 100, "episodes": 2, "final_episodes": 5,
            "rat": stat, "oms": stat, "one_sample": {"rat": stat, "oms": stat},
            "agent": {"sampling": critic}, "sampling": paper_s, "config": {"algo": {"sampling": sets}},
            "cost": {"device_kind": "cpu", "wall_s": 60.0, "train_iterations_per_s": 10.0},
        }  # fmt: skip

    key = "hopper-medium-expert__edp_td3"
    long = {"locomotion": {key: cell(50.0, paper_s, {})}}
    sets = {"method": "dpm_solver_pp_3s", "spacing": "time_quadratic"}
    critic = {"locomotion": {key: cell(60.0, pp3s, sets)}}
    assert report.critic_sampler_section(long, {}) == []
    text = report.render({}, {}, long=long, critic=critic)
    section = text[text.index("### Training with another sampler") : text.index("## Protocol")]
    assert (
        "--set algo.sampling.method=dpm_solver_pp_3s --set algo.sampling.spacing=time_quadratic`"
        in section
    )
    assert "at 15 network evaluations (the paper's: 15)" in section
    rows = [x for x in section.splitlines() if x.startswith("| hopper-medium-expert |")]
    assert [r.split(" | ")[1] for r in rows] == [
        "DPM-Solver-3, time-uniform (the paper's)", "DPM-Solver++ 3S, time-quadratic"
    ]  # fmt: skip
    assert [r.split(" | ")[4] for r in rows] == ["50.0 ± 1.0", "60.0 ± 1.0"]
    assert "re-evaluated with each sampler" not in section
    # both runs' checkpoints re-evaluated with the samplers: one more table, a column pair per run
    name = tables.sampler_name("pp3s_time_quadratic", 1)
    stat = {"mean": 55.5, "std": 0.5, "per_seed": []}
    critic["samplers"] = {f"hopper-medium-expert__{name}": {"rat": stat, "episodes": 10}}
    text = report.render({}, {}, long=long, critic=critic)
    section = text[text.index("### Training with another sampler") : text.index("## Protocol")]
    assert "(10 episodes per seed at each" in section
    row = next(x for x in section.splitlines() if x.startswith("| DPM-Solver++ 3S"))
    assert row.split(" | ")[1:] == ["—", "—", "—", "55.5 ± 0.5 |"]
