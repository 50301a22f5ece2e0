"""Training loop: run directory contents, checkpoint round trip, resume equal to an unbroken run,
a non-finite loss keeping the last good checkpoint, the run-directory rule, config errors."""

from __future__ import annotations

import dataclasses
import json
import logging
import re
import shutil

import jax
import numpy as np
import pytest
from test_train_support import tiny_config, without_timing, write_tiny_dataset

from mjx_edp.data.errors import DatasetError
from mjx_edp.run import checkpoint as ck
from mjx_edp.run.config import ConfigError, RunConfig
from mjx_edp.run.sinks import read_metrics
from mjx_edp.train.loop import TrainingDiverged, train


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_tiny_dataset(tmp_path_factory.mktemp("data") / "hopper-tiny.hdf5")


@pytest.fixture(scope="module")
def full_run(tiny_run):
    """tests/conftest.py's tiny run (test_eval.py evaluates it too); tests copy it to write."""
    return tiny_run


class _Kill(Exception):
    pass


def _leaves_equal(a, b):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(la) == len(lb)
    return all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb, strict=True))


def test_run_directory_contents(full_run):
    cfg, run_dir = full_run
    for name in ("config.json", "metrics.jsonl", "run_info.json", "learning_curve.png"):
        assert (run_dir / name).is_file(), name
    assert list((run_dir / "tensorboard").glob("events.out.tfevents.*"))
    rows = read_metrics(run_dir)
    assert [r["step"] for r in rows] == [10, 20, 30, 40]
    evals = [r for r in rows if "eval/normalized_score" in r]
    assert [r["step"] for r in evals] == [20, 40]
    for key in ("eval/normalized_score_std", "eval/oms", "eval/rat", "train/iterations_per_s"):
        assert key in evals[-1], key
    scores = [r["eval/normalized_score"] for r in evals]
    assert evals[-1]["eval/oms"] == pytest.approx(max(scores))
    assert evals[-1]["eval/rat"] == pytest.approx(np.mean(scores))
    assert evals[-1]["eval/episodes"] == 4 and evals[-1]["eval/blown_up"] == 0
    info = json.loads((run_dir / "run_info.json").read_text())
    assert info["git"]["revision"] and info["versions"]["jax"] == jax.__version__
    assert info["sessions"][0]["compile_s"]["train_chunk"] > 0
    assert info["sessions"][0]["git"]["revision"] == info["git"]["revision"]
    assert info["sessions"][0]["eval_backend"] == "c"
    saved = RunConfig.from_dict(json.loads((run_dir / "config.json").read_text())["config"])
    assert saved == dataclasses.replace(cfg.resolve(), dataset="hopper-tiny")  # file's name
    assert ck.Checkpointer(run_dir, read_only=True).steps() == [20, 40]


def test_checkpoint_round_trip(full_run, tmp_path):
    cfg, run_dir = full_run
    policy = ck.load_policy(run_dir)
    assert policy.step == 40 and int(policy.state.step) == 40
    assert policy.sampling.num_candidates == 4 and policy.sampling.method == "dpm_solver"
    again = ck.load_policy(run_dir / "checkpoints" / "40")
    assert _leaves_equal(policy.state, again.state)
    older = ck.load_policy(run_dir, step=20)
    assert not _leaves_equal(policy.state.agent.policy, older.state.agent.policy)
    # The meta item carries what resuming needs.
    assert policy.meta["eval_steps"] == [20, 40] and len(policy.meta["eval_history"]) == 2
    obs = np.zeros((3, policy.obs_dim), np.float32)
    a = np.asarray(jax.jit(policy.act)(obs, jax.random.PRNGKey(0)))
    assert a.shape == (3, policy.act_dim) and np.all(np.abs(a) <= 1)
    # Save -> restore of a whole TrainState gives identical leaves (params, opt states, rng...).
    tmp = tmp_path / "roundtrip"  # not beside the shared run
    saver = ck.Checkpointer(tmp)
    saver.save(7, policy.state, {"x": 1})
    restored, meta = saver.restore(7, policy.state)
    assert meta == {"x": 1} and _leaves_equal(restored, policy.state)
    assert type(restored.agent) is type(policy.state.agent)


def test_resume_equals_uninterrupted(full_run, tmp_path):
    cfg_full, run_full = full_run
    cfg = tiny_config(cfg_full.dataset_path, tmp_path / "killed")

    def kill_at_30(step):
        if step == 30:  # metrics of step 30 are written, the last checkpoint is step 20's
            # A SIGKILL here would leave the session's time up to its last checkpoint recorded.
            session = json.loads((tmp_path / "killed" / "run_info.json").read_text())["sessions"][0]
            assert session["to_step"] == 20 and session["run_s"] > 0 and not session["closed"]
            raise _Kill

    with pytest.raises(_Kill):
        train(cfg, on_chunk=kill_at_30)
    assert [r["step"] for r in read_metrics(tmp_path / "killed")] == [10, 20, 30]
    assert ck.Checkpointer(tmp_path / "killed", read_only=True).steps() == [20]
    run_dir = train(cfg)  # the same command again
    assert without_timing(read_metrics(run_dir)) == without_timing(read_metrics(run_full))
    assert _leaves_equal(ck.load_policy(run_dir).state, ck.load_policy(run_full).state)
    info = json.loads((run_dir / "run_info.json").read_text())
    assert [s["from_step"] for s in info["sessions"]] == [0, 20]
    assert [(s["to_step"], s["closed"]) for s in info["sessions"]] == [(30, True), (40, True)]


def test_refuse_other_config_and_a_non_run_directory(full_run, tmp_path):
    cfg, run_dir = full_run
    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    before = (copy / "metrics.jsonl").read_text()
    with pytest.raises(ConfigError, match="holds a different run"):
        train(tiny_config(cfg.dataset_path, copy, seed=1))
    assert (copy / "metrics.jsonl").read_text() == before  # untouched
    with pytest.raises(ConfigError, match="not a run"):
        (tmp_path / "other").mkdir()
        (tmp_path / "other" / "notes.txt").write_text("mine")
        train(tiny_config(cfg.dataset_path, tmp_path / "other"))
    # extending a finished run: test_resume_refuses_other_data_and_extends_a_finished_run


def _forget_data_digest(run_dir):
    path = run_dir / "run_info.json"
    info = json.loads(path.read_text())
    for session in info["sessions"]:
        session.pop("data_digest", None)
    path.write_text(json.dumps(info))


def test_resume_refuses_other_data_and_extends_a_finished_run(full_run, tmp_path, caplog):
    """Each session records a digest of its transitions; resuming on another sample of the
    dataset (regenerated on another CPU) is refused before any file is touched. Without the
    digest, the finished run is extended to a longer train.steps (one training for both)."""
    from mjx_edp.data.d4rl import qlearning_transitions
    from mjx_edp.data.dataset import prepare_for_training
    from mjx_edp.data.registry import load_flat
    from mjx_edp.run.setup import data_digest

    cfg, run_dir = full_run
    data = prepare_for_training(qlearning_transitions(load_flat(cfg.dataset_path).data))
    info = json.loads((run_dir / "run_info.json").read_text())
    assert [s["data_digest"] for s in info["sessions"]] == [data_digest(data)]
    other = data.replace(reward=np.asarray(data.reward) + np.float32(1e-3))
    assert data_digest(other) != data_digest(data)
    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    path = copy / "run_info.json"
    info["sessions"][0]["data_digest"] = data_digest(other)
    path.write_text(json.dumps(info))
    before = {f: f.read_bytes() for f in copy.rglob("*") if f.is_file()}
    longer = tiny_config(cfg.dataset_path, copy, train=dict(steps=50))
    with pytest.raises(ConfigError, match=r"trained on other data.*another run_dir"):
        train(longer)
    assert {f: f.read_bytes() for f in copy.rglob("*") if f.is_file()} == before
    _forget_data_digest(copy)  # a run from before the digest: not checked
    # train.steps may grow: the finished run continues from its last checkpoint.
    with caplog.at_level(logging.INFO, logger="mjx_edp.run.setup"):
        train(longer)
    assert [r["step"] for r in read_metrics(copy)] == [10, 20, 30, 40, 50]
    # the IQL locomotion preset's reward normalization reached the training data
    assert re.search(r"rewards x [0-9.e+-]+ \(return_range\)", caplog.text)
    # One more session of the same shapes in this process: its evaluation program is the one
    # compiled (or reused) just above, not compiled again.
    train(tiny_config(cfg.dataset_path, copy, train=dict(steps=60)))
    sessions = json.loads((copy / "run_info.json").read_text())["sessions"]
    assert sessions[-1]["compile_s"]["evaluate"] == 0.0 and len(sessions) == 3
    assert [r["step"] for r in read_metrics(copy)][-1] == 60


def test_nan_loss_stops_and_keeps_last_good_checkpoint(dataset, tmp_path):
    data = tmp_path / "data.hdf5"
    shutil.copy(dataset, data)
    # raw rewards: the IQL preset's return-range normalization would scale the overflow away
    raw = dict(reward_normalization="none")
    cfg = tiny_config(data, tmp_path / "run", train=dict(steps=20), algo=raw)
    train(cfg)
    write_tiny_dataset(data, reward_scale=1e37)  # same path, rewards whose squares overflow
    _forget_data_digest(tmp_path / "run")  # else resuming on the new file is refused (below)
    with pytest.raises(TrainingDiverged, match="non-finite loss.*last good checkpoint is step 20"):
        train(tiny_config(data, tmp_path / "run", train=dict(steps=40), algo=raw))
    assert ck.Checkpointer(tmp_path / "run", read_only=True).steps() == [20]
    assert max(r["step"] for r in read_metrics(tmp_path / "run")) == 20


def test_a_checkpoint_is_saved_with_the_next_chunk_already_dispatched(
    dataset, tmp_path, monkeypatch
):
    """The device trains on while the host saves: every save but the last finds one more chunk
    dispatched than its step has run, and the run still ends with every checkpoint."""
    from mjx_edp.train import loop

    dispatched, at_save = [0], []
    compile_chunk = loop._timed_compile

    def counting(jitted, *args):
        fn, seconds = compile_chunk(jitted, *args)

        def chunk(*a):
            dispatched[0] += 1
            return fn(*a)

        return chunk, seconds

    save = ck.Checkpointer.save

    def logged(self, step, state, meta):
        at_save.append((step, dispatched[0]))
        # copied to the host before the dispatch: a device copy made now would wait for the chunk
        assert all(isinstance(x, np.ndarray) for x in jax.tree.leaves(state))
        save(self, step, state, meta)

    monkeypatch.setattr(loop, "_timed_compile", counting)
    monkeypatch.setattr(ck.Checkpointer, "save", logged)
    # deferred: no evaluation program in the loop, so every compiled call counted is a chunk
    cfg = tiny_config(
        dataset,
        tmp_path / "run",
        train=dict(steps=40, checkpoint_every=10),
        eval=dict(deferred=True),
    )
    run = train(cfg)
    assert cfg.resolve().train.chunk == 10
    assert at_save == [(10, 2), (20, 3), (30, 4), (40, 4)]
    assert ck.Checkpointer(run, read_only=True).steps() == [10, 20, 30, 40]


def test_new_runs_get_new_directories(dataset, tmp_path):
    from mjx_edp.run import rundir

    cfg = tiny_config(dataset, None, runs_root=str(tmp_path)).resolve()
    first, resuming = rundir.choose(cfg)
    assert not resuming and first.parent == tmp_path
    first.mkdir()
    second, _ = rundir.choose(cfg)
    assert second != first and not second.exists()


def test_resume_refuses_changed_agent_preset(dataset, tmp_path):
    """A run records its agent's resolved hyper-parameters; if the preset gave other values
    since (a new default), resuming it is refused with the difference named."""
    from mjx_edp.run import rundir
    from mjx_edp.run.setup import agent_record
    from mjx_edp.train.record import RunRecord

    cfg = tiny_config(dataset, tmp_path / "run").resolve()
    agent = agent_record(cfg)
    assert agent["algo"] == "iql" and agent["hidden"] == [32, 32]
    RunRecord.prepare(cfg, tmp_path / "run", agent)
    (tmp_path / "run" / "ckpt").mkdir()  # not empty: a run to resume
    assert rundir.choose(cfg, agent) == (tmp_path / "run", True)
    RunRecord.prepare(cfg, tmp_path / "run", dict(agent, iql_beta=1.0))
    with pytest.raises(ConfigError, match=r"other agent settings.*agent.iql_beta: 1.0 -> 3.0"):
        rundir.choose(cfg, agent)
    RunRecord.prepare(cfg, tmp_path / "run")  # a run from before the record: config alone
    assert rundir.choose(cfg, agent) == (tmp_path / "run", True)


@pytest.mark.parametrize(
    "override, message",
    [
        (dict(train=dict(steps=0)), "train.steps"),
        (dict(train=dict(chunk=0)), "train.chunk"),
        (dict(eval=dict(backend="gpu")), "eval.backend"),
        (dict(sampling=dict(init_noise_scale=2.0)), "init_noise_scale"),
        (dict(algo=dict(name="ppo")), "algo.name"),
        (dict(algo=dict(no_such_field=1)), r"algo.no_such_field.*valid: .*algo.eta"),
        (dict(algo=dict(eta="big")), "algo.eta='big': expected float"),
        (
            dict(algo=dict(name="edp_iql", reward_normalization="zscore")),
            "reward_normalization",
        ),
        (dict(path=None, dataset="hopper-perfect"), "unknown dataset"),
        (dict(dataset="walker2d-medium"), "is for env 'walker2d'"),
    ],
)
def test_bad_config_values(dataset, tmp_path, override, message):
    path = override.pop("path", dataset)
    cfg = tiny_config(path, tmp_path / "run", **override)
    with pytest.raises(ConfigError, match=message):
        train(cfg)
    assert not (tmp_path / "run").exists()


def test_config_from_dict_rejects_unknown_and_mistyped_keys():
    with pytest.raises(ConfigError, match="unknown key"):
        RunConfig.from_dict({"train": {"stepz": 3}})
    with pytest.raises(ConfigError, match="expected int"):
        RunConfig.from_dict({"seed": "zero"})
    with pytest.raises(ConfigError, match="expected float"):
        RunConfig.from_dict({"sampling": {"policy_scale": "big"}})
    assert RunConfig.from_dict(RunConfig().to_dict()) == RunConfig()


def test_algo_keys_are_the_agents_config_fields():
    """`algo.FIELD` sets a field of the agent's config class (the rest stay the preset's); a
    config stored with the earlier `algo.hidden/batch_size/overrides` layout reads the same."""
    from mjx_edp.run.setup import agent_record

    tree = {"env": {"name": "walker2d"}, "algo": {"name": "td3bc", "alpha": 3.0, "hidden": [64]}}
    cfg = RunConfig.from_dict(tree).resolve()
    assert cfg.algo.params == {"alpha": 3.0, "hidden": (64,)}
    assert cfg.to_dict()["algo"] == {"name": "td3bc", "alpha": 3.0, "hidden": [64]}
    record = agent_record(cfg)
    assert record["alpha"] == 3.0 and record["hidden"] == [64] and record["batch_size"] == 256
    with pytest.raises(ConfigError, match=r"algo.eta.*for td3bc.*valid:.*algo.alpha"):
        RunConfig.from_dict({**tree, "algo": {"name": "td3bc", "eta": 1.0}}).resolve()
    auto = RunConfig.from_dict({"algo": {"eta": 0.5}}).resolve()  # hopper: edp_td3's field
    assert auto.algo.name == "edp_td3" and agent_record(auto)["eta"] == 0.5
    stored = dict(tree, algo={"name": "td3bc", "hidden": [64], "batch_size": None,
                              "overrides": {"alpha": 3.0}})  # fmt: skip
    assert RunConfig.from_stored(stored).resolve().identity() == cfg.identity()


def test_algo_sampling_sets_the_critics_target_sampler():
    """`algo.sampling.FIELD` sets a field of EDP's sampler for the critic's target action a'
    (its other fields stay the preset's: Diffusion-QL's DDPM), from Hydra as from a stored tree;
    a bad one is named with the valid choices."""
    from hydra import compose, initialize_config_module
    from omegaconf import OmegaConf

    from mjx_edp.conf import register_base
    from mjx_edp.run.setup import RunSpec

    register_base()
    keys = ["algo=edp_td3", "algo.sampling.method=dpm_solver_pp_3s",
            "algo.sampling.spacing=time_quadratic"]  # fmt: skip
    with initialize_config_module("mjx_edp.conf", version_base=None):
        tree = OmegaConf.to_container(compose("config", keys))
        plain = OmegaConf.to_container(compose("config", ["algo=edp_td3"]))
    cfg = RunConfig.from_dict(tree).resolve()
    got = RunSpec(cfg).agent.config.sampling
    assert (got.method, got.spacing, got.nfe) == ("dpm_solver_pp_3s", "time_quadratic", 15)
    assert RunSpec(cfg).sampling.method == "dpm_solver"  # the evaluation's sampler is its own
    assert RunConfig.from_dict(cfg.to_dict()).identity() == cfg.identity()
    assert "sampling" not in RunConfig.from_dict(plain).resolve().algo.params
    ql = RunConfig.from_dict({"algo": {"name": "diffusion_ql", "sampling": {"nfe": 5}}}).resolve()
    assert RunSpec(ql).agent.config.sampling.method == "ddpm"
    for bad, match in (
        ({"method": "auto"}, r"algo.sampling.method='auto' is not valid; choose from \['dpm_"),
        ({"bogus": 1}, r"unknown key\(s\) \['algo.sampling.bogus'\]; valid: \['algo.sampling"),
        ("ddpm", "set its fields, algo.sampling.FIELD=VALUE"),
        ({"t_end": 2.0}, r"algo.sampling.t_end=2.0: must be in \(0, 1\)"),
    ):
        with pytest.raises(ConfigError, match=match):
            RunConfig.from_dict({"algo": {"name": "edp_td3", "sampling": bad}}).resolve()


def test_dataset_not_fitting_env(tmp_path):
    walker = write_tiny_dataset(tmp_path / "w.hdf5", env_name="walker2d", episodes=2, horizon=5)
    with pytest.raises(DatasetError, match="width 17/6.*'hopper' has 11/3"):
        train(tiny_config(walker, tmp_path / "run"))
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    "overrides, env, dataset, algo",
    [
        (["env=hopper"], "hopper", "hopper-medium", "edp_td3"),
        (["env=ant_maze"], "ant_maze", "antmaze-umaze", "edp_iql"),
        (
            ["env=ant_maze", "dataset=antmaze-large-play", "algo=edp_crr"],
            "ant_maze",
            "antmaze-large-play",
            "edp_crr",
        ),
        (
            ["env=walker2d", "dataset=walker2d-medium-replay"],
            "walker2d",
            "walker2d-medium-replay",
            "edp_td3",
        ),
    ],
)
def test_hydra_composition_and_per_env_defaults(overrides, env, dataset, algo):
    from hydra import compose, initialize_config_module
    from omegaconf import OmegaConf

    from mjx_edp.conf import register_base

    register_base()
    with initialize_config_module("mjx_edp.conf", version_base=None):
        tree = OmegaConf.to_container(
            compose("config", [*overrides, "sampling.num_candidates=8", "algo.hidden=[64,64]"])
        )
    cfg = RunConfig.from_dict(tree).resolve()
    assert (cfg.env.name, cfg.dataset, cfg.algo.name) == (env, dataset, algo)
    assert cfg.sampling.num_candidates == 8 and cfg.algo.params["hidden"] == (64, 64)
    assert cfg.eval.episodes >= 100 and cfg.eval.backend == "c"  # auto on CPU
    assert cfg.maze == ("large" if "large" in dataset else "umaze" if env == "ant_maze" else None)


@pytest.mark.slow
def test_mjx_and_c_evaluation_agree(full_run, tmp_path):
    """The same checkpoints evaluated with MJX physics and with MuJoCo C (same keys): the
    episodes are the same up to float32 drift over 20 steps."""
    from mjx_edp.eval import __main__ as eval_cli

    _, run_dir = full_run
    scores = {}
    for backend in ("c", "mjx"):
        out = tmp_path / backend
        assert eval_cli.main([f"run={run_dir}", f"eval.backend={backend}", f"out={out}"]) == 0
        report = json.loads((out / "results.json").read_text())
        scores[backend] = [c["mean"] for c in report["runs"][0]["checkpoints"]]
    np.testing.assert_allclose(scores["mjx"], scores["c"], atol=0.05)
