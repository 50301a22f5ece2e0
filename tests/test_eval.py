"""Evaluation: the masked, NaN-guarded batched rollout (on a fake env with known answers), batched
checkpoint evaluation through `python -m mjx_edp.eval` reproducing the training-time scores, the
Gymnasium cross-check, the ant-maze trajectory plot, and missing / corrupt checkpoints."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct
from test_train_support import tiny_config, write_tiny_dataset

from mjx_edp.envs.base import State
from mjx_edp.eval import __main__ as eval_cli
from mjx_edp.eval import batch
from mjx_edp.eval.evaluator import make_evaluator
from mjx_edp.run.config import ConfigError
from mjx_edp.run.sinks import read_metrics
from mjx_edp.train.loop import train


@struct.dataclass
class _Data:
    qpos: jax.Array


class CountingEnv:
    """Episode with id i (drawn at reset, shown in info["goal"]) earns 1 + action per step and
    terminates after i + 2 steps; id 3 blows up (NaN observation) at its 2nd step. Limit 6."""

    episode_length = 6

    def reset(self, key):
        i = jax.random.randint(key, (), 0, 6).astype(jnp.float32)
        z = jnp.zeros(())
        info = {"goal": jnp.stack([i, i])}
        return State(_Data(jnp.zeros(2)), jnp.stack([z, i]), z, z, z, {}, info)

    def step(self, s, a):
        t, i = s.obs[0] + 1, s.obs[1]
        obs = jnp.where((i == 3) & (t == 2), jnp.nan, jnp.stack([t, i]))
        done = (t >= i + 2).astype(jnp.float32)
        trunc = ((t >= self.episode_length) & (done == 0)).astype(jnp.float32)
        xy = jnp.stack([t, -t])
        return s.replace(data=_Data(xy), obs=obs, reward=1.0 + a.sum(), done=done, truncation=trunc)


def test_eval_cli_help_prints_its_keys(capsys):
    assert eval_cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("`python -m mjx_edp.eval run=DIR")
    assert "sampling.FIELD=VALUE" in out and "eval.backend" in out


def test_evaluator_masks_finished_episodes_and_guards_nan():
    env = CountingEnv()
    seen = []

    def act(state, obs, key, sampling):
        seen.append(obs.shape)
        return jnp.where(jnp.isfinite(obs[:, :1]), 0.5, jnp.nan)  # reward 1.5 per live step

    evaluate = jax.jit(make_evaluator(env, act, None, episodes=32, record_xy=True))
    out = jax.device_get(evaluate({}, jax.random.PRNGKey(0)))
    ids = out["goal"][:, 0].astype(int)
    # The policy is vmapped over the episodes, each with its own key: it sees one at a time.
    assert {3, 4, 5} <= set(ids.tolist()) and seen == [(1, 2)]
    lengths = np.minimum(ids + 2, env.episode_length)
    lengths[ids == 3] = 2  # blew up on its 2nd step
    np.testing.assert_array_equal(out["lengths"], lengths)
    expected = 1.5 * lengths
    expected[ids == 3] = 1.5  # the blown-up step's reward is dropped
    np.testing.assert_allclose(out["returns"], expected)
    np.testing.assert_array_equal(out["blown_up"], ids == 3)
    # Finished episodes are frozen: the last recorded position is the one at their end.
    assert out["xy"].shape == (32, 6, 2)
    ok = ids != 3
    np.testing.assert_array_equal(out["xy"][ok, -1, 0], lengths[ok])
    np.testing.assert_array_equal(out["xy"][ids == 3, -1, 0], 1)  # frozen before the NaN step


def test_compacted_rollout_gives_the_same_episodes():
    """Stages of shrinking batches (32 -> 16 -> 8 -> 4 -> 2 episodes) give every episode the same
    actions, returns, lengths and path as one batch of 32: each draws its own random stream."""
    from mjx_edp.eval.evaluator import stage_sizes

    assert stage_sizes(32, 4) == [32, 16, 8, 4, 2] and stage_sizes(8, 2) == [8, 4, 2]
    assert stage_sizes(100, 25) == [100, 50, 25, 13, 7] and stage_sizes(20, 25) == [20]
    assert stage_sizes(300, 25, smallest=25) == [300, 150, 75, 50, 25]
    with pytest.raises(ValueError, match="must start at 32"):
        make_evaluator(CountingEnv(), None, None, 32, policy_block=4, stages=[16, 8])

    rows = []  # episode slots the policy ran on, counted at run time

    def act(state, obs, key, sampling):  # a random action: reward 1 + u per live step
        jax.debug.callback(lambda o: rows.append(len(o)), obs)
        return jax.random.uniform(key, (obs.shape[0], 1)) + 0.0 * obs[:, :1]

    env, key = CountingEnv(), jax.random.split(jax.random.PRNGKey(3), 2)
    outs, cost = [], []
    for block, compact in ((4, True), (4, False), (None, True)):
        rows.clear()
        evaluate = jax.jit(
            jax.vmap(make_evaluator(env, act, None, 32, True, block, compact=compact))
        )
        outs.append(jax.device_get(evaluate({}, key)))
        cost.append(sum(rows))
    assert len(set(outs[0]["lengths"].ravel().tolist())) > 3  # short and long episodes
    assert cost[0] < cost[1] == cost[2]  # the stages set ended episodes aside
    for other in outs[1:]:
        for k in ("returns", "lengths", "blown_up", "xy", "goal"):
            np.testing.assert_allclose(outs[0][k], other[k], rtol=1e-6, err_msg=k)


class ActionEnv(CountingEnv):
    """CountingEnv that shows the step's action as its recorded position: xy = (a, t)."""

    def step(self, s, a):
        ns = super().step(s, a)
        return ns.replace(data=_Data(jnp.stack([a.sum(), ns.obs[0]])))


def test_episode_noise_draws_the_policy_noise_once_per_episode():
    """`sampling.episode_noise`: every step of an episode gets the episode's key (a random
    policy then repeats its action), while episodes still differ; by default each step draws."""
    from mjx_edp.diffusion.samplers import SamplingConfig

    def act(state, obs, key, sampling):
        return jax.random.uniform(key, (obs.shape[0], 1)) + 0.0 * obs[:, :1]

    key = jax.random.PRNGKey(5)
    for frozen in (True, False):
        sampling = SamplingConfig(episode_noise=frozen)
        out = jax.jit(make_evaluator(ActionEnv(), act, sampling, 32, record_xy=True))({}, key)
        out = jax.device_get(out)
        long = out["lengths"] >= 3
        assert long.sum() >= 10
        a = out["xy"][long, :3, 0]  # each long episode's first three actions
        steps_equal = np.all(a == a[:, :1], axis=1)
        assert steps_equal.all() if frozen else not steps_equal.any()
        assert len(np.unique(a[:, 0])) == long.sum()  # one draw per episode, not one for all
        # the per-step reward 1 + a: frozen episodes earn (1 + a) * length
        if frozen:
            expected = (1 + a[:, 0]) * out["lengths"][long]
            np.testing.assert_allclose(out["returns"][long], expected, rtol=1e-6)


def test_gym_check_episode_noise_keeps_one_key_per_episode():
    """The Gymnasium cross-check honours `episode_noise` the same way: one key per episode."""
    from mjx_edp.diffusion.samplers import SamplingConfig
    from mjx_edp.eval.gym_check import gym_rollouts

    seen = []

    def act(state, obs, key, sampling):  # a random action, recorded on the host at every call
        a = jax.random.uniform(key, (obs.shape[0], 3), minval=-0.1, maxval=0.1)
        jax.debug.callback(lambda x: seen.append(np.asarray(x)[0]), a)
        return a

    for frozen in (True, False):
        seen.clear()
        sampling = SamplingConfig(episode_noise=frozen)
        out = gym_rollouts("hopper", 4, act, None, sampling, episodes=3, seed=1)
        assert list(out["lengths"]) == [4, 4, 4]
        steps = np.asarray(seen[1:])  # seen[0]: the call that compiles, outside the episodes
        per_episode = steps.reshape(3, 4, 3)
        same = np.all(per_episode == per_episode[:, :1], axis=(1, 2))
        assert same.all() if frozen else not same.any()
        assert len({tuple(e[0]) for e in per_episode}) == 3  # episodes still differ


class FlippingEnv(CountingEnv):
    """CountingEnv with the ant-maze `upside_down` metric: on at step 1 for episode id 2, and
    for every episode one step after it ended (the evaluator must not count that)."""

    def reset(self, key):
        s = super().reset(key)
        return s.replace(metrics={"upside_down": jnp.zeros(())})

    def step(self, s, a):
        ns = super().step(s, a)
        t, i = s.obs[0] + 1, s.obs[1]
        down = ((i == 2) & (t == 1)) | (t == i + 3)
        return ns.replace(metrics={"upside_down": down.astype(jnp.float32)})


def test_evaluator_counts_flipped_episodes_while_alive():
    from mjx_edp.eval import metrics as em

    act = lambda state, obs, key, sampling: jnp.zeros((obs.shape[0], 1))  # noqa: E731
    evaluate = jax.jit(jax.vmap(make_evaluator(FlippingEnv(), act, None, episodes=32)))
    out = jax.device_get(evaluate({}, jax.random.split(jax.random.PRNGKey(1), 2)))
    ids = out["goal"][..., 0].astype(int)
    assert (ids == 2).any()
    np.testing.assert_array_equal(out["flipped"], ids == 2)
    s = em.summarize("hopper", out)
    assert s["flipped_rate"] == pytest.approx(np.mean(ids == 2))
    np.testing.assert_allclose(s["flipped_per_seed"], (ids == 2).mean(-1))
    assert "flipped" not in jax.device_get(
        jax.jit(make_evaluator(CountingEnv(), act, None, episodes=4))({}, jax.random.PRNGKey(0))
    )


@pytest.fixture(scope="module")
def runs(tmp_path_factory, tiny_run):
    """Two runs of the tiny dataset: `a` trained here (2 seeds from seed 5: the training
    programs of test_experiments.py's 2-seed EDP-IQL run), `b` tests/conftest.py's tiny run (1
    seed from seed 0, shared with test_train.py). Tests copy them to write to them."""
    root = tmp_path_factory.mktemp("eval")
    cfg_b, b = tiny_run
    a = train(tiny_config(cfg_b.dataset_path, root / "a", num_seeds=2, seed=5))
    return root, a, b


def test_batched_checkpoint_evaluation_reproduces_training_scores(runs, tmp_path):
    root, a, b = runs
    out = tmp_path / "ev"
    assert eval_cli.main([f"run={a}", f"run={b}", f"out={out}"]) == 0
    report = json.loads((out / "results.json").read_text())
    assert report["timing"]["programs"] == 1  # both runs' checkpoints in one program
    for run, res in zip((a, b), report["runs"], strict=True):
        trained = {r["step"]: r for r in read_metrics(run) if "eval/normalized_score" in r}
        assert [c["step"] for c in res["checkpoints"]] == sorted(trained) == [20, 40]
        for c in res["checkpoints"]:
            t = trained[c["step"]]
            assert c["mean"] == pytest.approx(t["eval/normalized_score"], rel=1e-5)
            assert c["std"] == pytest.approx(t["eval/normalized_score_std"], rel=1e-4, abs=1e-6)
            assert np.mean(c["seed_means"]) == pytest.approx(c["mean"], rel=1e-5)
            assert np.std(c["seed_means"]) == pytest.approx(c["seed_std"], rel=1e-5, abs=1e-7)
        last = trained[40]
        assert res["oms"] == pytest.approx(last["eval/oms"], rel=1e-5)
        assert res["rat"] == pytest.approx(last["eval/rat"], rel=1e-5)
    assert report["runs"][0]["seeds"] == 2 and report["runs"][1]["seeds"] == 1
    text = (out / "table.md").read_text()
    assert "| a | 20 |" in text and f"| {b.name} | 40 |" in text and "OMS" in text
    assert (out / "curves.png").stat().st_size > 0
    # A chosen checkpoint, other episodes, and the out directory is never reused.
    out2 = tmp_path / "ev2"
    assert (
        eval_cli.main(
            [f"run={b}", "checkpoints=40", "eval.seed=1", "eval.episodes=6", f"out={out2}"]
        )
        == 0
    )
    r2 = json.loads((out2 / "results.json").read_text())["runs"][0]["checkpoints"]
    assert [c["step"] for c in r2] == [40] and r2[0]["episodes"] == 6
    assert eval_cli.main([f"run={b}", f"out={out2}"]) == 2
    # the training CLI's names: the old bare keys say which key they are now
    for old, new in (("episodes=6", "eval.episodes=6"), ("seed=1", "eval.seed=1")):
        with pytest.raises(ConfigError, match=f"the key is {new.split('=')[0]}.*write {new}"):
            eval_cli.parse([f"run={b}", old])


def test_sampler_overrides_are_applied_and_recorded(runs, tmp_path, capsys):
    """`sampling.*` keys evaluate the same checkpoints with another sampler (here EAS off and a
    deterministic start), recorded in results.json and the table; bad ones are refused."""
    _, a, _ = runs
    assert eval_cli.parse([f"run={a}", "sampling.episode_noise=True"]).sampling == (
        ("episode_noise", True),
    )
    out = tmp_path / "ov"
    args = [f"run={a}", "checkpoints=40", "sampling.num_candidates=1"]
    assert eval_cli.main([*args, "sampling.init_noise_scale=0", f"out={out}"]) == 0
    report = json.loads((out / "results.json").read_text())
    assert report["sampling_overrides"] == {"num_candidates": 1, "init_noise_scale": 0.0}
    sampling = report["runs"][0]["config"]["sampling"]
    assert sampling["num_candidates"] == 1 and sampling["init_noise_scale"] == 0.0
    trained = {r["step"]: r for r in read_metrics(a) if "eval/normalized_score" in r}[40]
    got = report["runs"][0]["checkpoints"][0]["mean"]
    assert got != pytest.approx(trained["eval/normalized_score"], rel=1e-6)  # another sampler
    assert "sampling.num_candidates=1" in (out / "table.md").read_text()
    # the policy's noise drawn once per episode: the agent's sampler records it, other episodes
    frozen = tmp_path / "frozen"
    assert (
        eval_cli.main(
            [f"run={a}", "checkpoints=40", "sampling.episode_noise=true", f"out={frozen}"]
        )
        == 0
    )
    report = json.loads((frozen / "results.json").read_text())
    assert report["runs"][0]["config"]["sampling"]["episode_noise"] is True
    got = report["runs"][0]["checkpoints"][0]["mean"]
    assert got != pytest.approx(trained["eval/normalized_score"], rel=1e-6)
    for bad, message in (
        ("sampling.colour=1", "sampling fields"),
        ("sampling.nfe=many", "expected int"),
        ("sampling.episode_noise=maybe", "expected bool"),
        ("sampling.init_noise_scale=2", "must be in [0, 1]"),
    ):
        assert eval_cli.main([f"run={a}", bad, f"out={tmp_path / 'bad'}"]) == 2
        assert message in capsys.readouterr().err
        assert not (tmp_path / "bad").exists()
    # the same check as a library call (scripts/antmaze_failures.py --num-candidates uses it)
    run = batch.load_run(a, [40])
    one = batch.with_sampling(run, {"num_candidates": 1})
    assert one.config.sampling.num_candidates == 1
    # a run's spec is built once and follows its config: the sampler of the copy is the copy's
    assert run.spec.agent is run.spec.agent and run.spec.sampling.num_candidates == 4
    assert one.spec.sampling.num_candidates == 1 and one.spec.cfg is one.config
    with pytest.raises(ConfigError, match="sampling.num_candidates"):
        batch.with_sampling(run, {"num_candidates": 0})
    td3bc = dataclasses.replace(run.config, algo=dataclasses.replace(run.config.algo, name="td3bc"))
    with pytest.raises(ConfigError, match="deterministic actor"):
        batch.with_sampling(dataclasses.replace(run, config=td3bc), {"num_candidates": 1})


def test_probe_reads_one_seed_as_the_eval_cli_does(runs):
    """`eval.probe`, the diagnostic scripts' reading of a run: one seed's state at one step, the
    sampling fields typed as the eval CLI types them, and dataset states spread end to end."""
    from mjx_edp.data import registry
    from mjx_edp.eval import probe

    _, a, _ = runs
    run, state, overrides = probe.edp_seed(str(a), 40, seed_index=1, sampling=["num_candidates=3"])
    assert overrides == {"num_candidates": 3} and run.spec.sampling.num_candidates == 3
    whole = batch.load_run(a, [40]).states
    for got, leaf in zip(jax.tree.leaves(state), jax.tree.leaves(whole), strict=True):
        np.testing.assert_array_equal(got, leaf[0, 1])
    obs, act = probe.dataset_states(run.config, 5)
    data = registry.load_transitions(run.config.dataset_path)
    assert obs.shape == (5, run.obs_dim) and act.shape == (5, run.act_dim)
    np.testing.assert_array_equal(np.asarray(obs)[[0, -1]], np.asarray(data.obs)[[0, -1]])
    with pytest.raises(SystemExit, match="^error: .*checkpoint"):
        probe.edp_seed(str(a), 41)


@pytest.mark.slow  # a diagnostic script over the eval CLI's sampler overrides, tested above
def test_sampler_variants_script(runs, tmp_path, capsys):
    """scripts/sampler_variants.py: the run's own sampler reproduces its training-time scores,
    and freezing the noise per episode changes one sample's episodes."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "sampler_variants.py"
    spec = importlib.util.spec_from_file_location("sampler_variants", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    _, a, _ = runs
    out = tmp_path / "variants.json"
    assert (
        script.main(
            [str(a), "--checkpoints", "40", "--variants", "eas,one,one_episode", "--out", str(out)]
        )
        == 0
    )
    rows = {r["variant"]: r for r in json.loads(out.read_text())["rows"]}
    trained = {r["step"]: r for r in read_metrics(a) if "eval/normalized_score" in r}[40]
    assert rows["eas"]["mean"] == pytest.approx(trained["eval/normalized_score"], rel=1e-5)
    assert rows["one"]["per_seed"] != rows["one_episode"]["per_seed"]
    assert "| a | 40 |" in capsys.readouterr().out
    assert script.main([str(a), "--checkpoints", "40", "--variants", "best"]) == 2
    assert script.main([str(tmp_path / "nothing"), "--checkpoints", "40"]) == 2
    assert script.main([str(a), "--checkpoints", "forty"]) == 2  # the eval CLI's own check


@pytest.mark.slow  # a diagnostic script over the eval CLI's sampler overrides, tested above
def test_eas_candidates_script_takes_sampling_fields(runs, capsys):
    """scripts/eas_candidates.py: `--sampling` changes the candidates' sampler as the eval CLI's
    sampling.* keys do, is recorded, and a bad field is one error line."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "eas_candidates.py"
    spec = importlib.util.spec_from_file_location("eas_candidates", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    _, a, _ = runs
    base = [str(a), "--step", "40", "--states", "16"]
    assert script.main(base) == 0
    own = json.loads(capsys.readouterr().out)
    assert own["sampling"] == {} and own["candidates"] == 4
    assert script.main([*base, "--sampling", "num_candidates=6", "spacing=time_quadratic"]) == 0
    other = json.loads(capsys.readouterr().out)
    assert other["candidates"] == 6
    assert other["sampling"] == {"num_candidates": 6, "spacing": "time_quadratic"}
    assert other["q_data_action"] == pytest.approx(own["q_data_action"])  # the same critic
    assert other["candidate_spread"] != own["candidate_spread"]
    with pytest.raises(SystemExit, match="sampling fields"):
        script.main([*base, "--sampling", "colour=1"])


@pytest.mark.slow  # a diagnostic script over the eval CLI's run reading
def test_sampler_distance_script(runs, tmp_path, capsys):
    """scripts/sampler_distance.py: sliced W1 is 0 between equal sets and the shift between
    shifted ones; on a run, one row per sampler after the DDPM floor, each measured."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "sampler_distance.py"
    spec = importlib.util.spec_from_file_location("sampler_distance", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    x = np.random.default_rng(0).normal(size=(64, 3, 2))
    dirs = np.array([[1.0, 0.0], [0.0, 1.0]])
    np.testing.assert_allclose(script.sliced_w1(x, x, dirs), 0.0)
    np.testing.assert_allclose(script.sliced_w1(x + [0.5, 0.0], x, dirs), 0.25)  # mean over dirs
    _, a, _ = runs
    out = tmp_path / "d.json"
    argv = [str(a), "--step", "40", "--states", "4", "--samples", "16", "--paper-nfe", "15", "30"]
    assert script.main([*argv, "--out", str(out)]) == 0
    rec = json.loads(out.read_text())
    assert [r["nfe"] for r in rec["rows"]][1:] == [15, 15, 15, 15, 30]
    assert rec["rows"][0]["sampler"].startswith("DDPM")
    for r in rec["rows"]:
        assert np.isfinite(r["sw1"]) and r["sw1"] > 0 and r["spread_ratio"] > 0
    assert "| DPM-Solver++ 3S, time-quadratic | 15 |" in capsys.readouterr().out


def test_gymnasium_cross_check(runs, tmp_path):
    _, a, _ = runs
    out = tmp_path / "gym"
    assert (
        eval_cli.main([f"run={a}", "eval.backend=gymnasium", "gym_episodes=4", f"out={out}"]) == 0
    )
    check = json.loads((out / "results.json").read_text())["gymnasium"][0]
    assert check["step"] == 40 and np.isfinite(check["gym_mean"])
    # Random-ish tiny policies on 20-step episodes: both sides score about 1.2 (alive bonus).
    assert abs(check["difference"]) < 1.0
    assert "Gymnasium" in (out / "table.md").read_text()


def _cli(args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "mjx_edp.eval", *args],
        cwd=cwd,
        env=dict(os.environ, JAX_PLATFORMS="cpu"),
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_missing_and_corrupt_checkpoints_fail_cleanly(runs, tmp_path, capsys):
    """Each bad input ends in exit status 2 and a one-line error naming it; the damaged checkpoint
    runs through `python -m mjx_edp.eval` itself, the other cases in-process (the same `main`,
    without a subprocess's 5 s of imports each)."""
    _, a, _ = runs
    broken = tmp_path / "broken"
    shutil.copytree(a, broken)
    for f in (broken / "checkpoints" / "40" / "state").rglob("*"):
        if f.is_file():
            f.write_bytes(b"garbage")
    empty = tmp_path / "empty"
    shutil.copytree(a, empty, ignore=shutil.ignore_patterns("checkpoints"))
    # (arguments, message, through a subprocess)
    cases = [
        ([f"run={tmp_path / 'nowhere'}"], "no such run directory", False),
        ([f"run={empty}"], "has no checkpoints", False),
        ([f"run={a}", "checkpoints=999"], "no checkpoint at step(s) [999]", False),
        ([f"run={broken}"], "damaged", True),
        ([f"run={a}", "eval.episodes=zero"], "expected an integer", False),
        (["colour=red"], "unknown key", False),
    ]
    for args, message, subprocess_ in cases:
        if subprocess_:
            r = _cli([*args, f"out={tmp_path / 'out'}"], tmp_path)
            code, err = r.returncode, r.stderr
            assert "Traceback" not in r.stderr + r.stdout, args
        else:
            capsys.readouterr()
            code = eval_cli.main([*args, f"out={tmp_path / 'out'}"])
            err = capsys.readouterr().err
        assert code == 2, (args, err[-2000:])
        assert message in err and err.startswith("error: "), (args, err[-2000:])
        assert not (tmp_path / "out").exists()


@pytest.mark.slow  # 22 s: a report figure (the trajectory record: test_deferred_evaluation_merges_flip_rates)
def test_ant_maze_trajectory_plot(tmp_path):
    data = write_tiny_dataset(tmp_path / "ant.hdf5", env_name="ant_maze", episodes=4, horizon=10)
    cfg = tiny_config(
        data,
        tmp_path / "ant",
        env=dict(name="ant_maze", episode_length=10),
        dataset="antmaze-umaze",
        train=dict(steps=10),
        eval=dict(every=10, episodes=3),
    )
    run = train(cfg)
    out = tmp_path / "ev"
    assert eval_cli.main([f"run={run}", f"out={out}"]) == 0
    assert (out / "trajectories_ant.png").stat().st_size > 0
    report = json.loads((out / "results.json").read_text())
    row = report["runs"][0]["checkpoints"][0]
    assert row["episodes"] == 3 and 0.0 <= row["flipped"] <= 1.0
    assert "flipped %" in (out / "table.md").read_text()
    # the training loop's evaluation counted flips too: in metrics.jsonl and the checkpoint
    from mjx_edp.experiments import summary as sm

    (last,) = [r for r in read_metrics(run) if "eval/flipped_rate" in r]
    assert sm.recorded_evals(run).flipped == {10: [last["eval/flipped_rate"]]}
