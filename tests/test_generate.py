"""Dataset generation (mjx_edp.data.generate): episode rules, determinism, recipes end to end,
the ant-maze planner and relabelling, policy files, and the missing-policy message.

All physics here is MuJoCo C (`backend="c"`) at small sizes; collectors are built once per module.
"""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_edp.data.generate as gen  # noqa: I001
from mjx_edp import envs
from mjx_edp.data import catalog, registry
from mjx_edp.data import scores as scores_mod
from mjx_edp.data.errors import DatasetError
from mjx_edp.data.generate import antmaze, collector, policy
from mjx_edp.envs import mazes


@pytest.fixture(scope="module")
def cheetah():
    """halfcheetah never terminates: every episode must end by a timeout at step 30."""
    env = envs.make("halfcheetah", backend="c", episode_length=30)
    col = collector.Collector(env, collector.uniform_policy(6), num_envs=8, chunk_steps=40)
    return env, col


@pytest.fixture(scope="module")
def hopper():
    env = envs.make("hopper", backend="c")
    col = collector.Collector(env, collector.uniform_policy(3), num_envs=8, chunk_steps=64)
    data = col.run(None, 1500, seed=3, progress=False)
    return env, col, data


def _episode_steps(data):
    """1-based step index of every row within its episode."""
    ends = data["terminals"] | data["timeouts"]
    out = np.zeros(len(ends), np.int64)
    t = 0
    for i, e in enumerate(ends):
        t += 1
        out[i] = t
        if e:
            t = 0
    return out


def test_timeouts_exactly_at_episode_length(cheetah):
    env, col = cheetah
    data = col.run(None, 500, seed=0, progress=False)
    assert len(data["rewards"]) == 500
    steps = _episode_steps(data)
    assert not data["terminals"].any()
    assert data["timeouts"].sum() == 500 // 30
    np.testing.assert_array_equal(np.flatnonzero(data["timeouts"]), np.flatnonzero(steps == 30))
    assert steps.max() == 30


def test_terminals_only_on_termination_and_next_obs(hopper):
    env, _, data = hopper
    ends = data["terminals"] | data["timeouts"]
    assert data["terminals"].sum() > 20 and not data["timeouts"].any()  # random hopper falls
    # Inside an episode the next observation is the next row's observation ...
    inside = np.flatnonzero(~ends[:-1])
    np.testing.assert_array_equal(
        data["next_observations"][inside], data["observations"][inside + 1]
    )
    # ... and at an episode end it is not the next episode's first one.
    end_rows = np.flatnonzero(ends[:-1])
    gap = np.abs(data["next_observations"][end_rows] - data["observations"][end_rows + 1]).max(1)
    assert np.all(gap > 1e-3)
    # qpos before the step: consecutive rows of one episode chain through qpos.
    assert np.all(np.abs(data["infos/qpos"][inside + 1] - data["infos/qpos"][inside]).max(1) > 0)


def test_resimulating_from_recorded_state_reproduces_the_step(hopper):
    env, _, data = hopper
    ends = np.flatnonzero(data["terminals"] | data["timeouts"])
    rows = np.concatenate([ends[:10], np.arange(0, 1400, 97)])

    @jax.jit
    def resim(qpos, qvel, action):
        s = jax.vmap(lambda q, v: env.reset_to(q, v))(qpos, qvel)
        n = jax.vmap(env.step)(s, action)
        return s.obs, n.obs, n.reward, n.done

    obs, nobs, rew, done = jax.device_get(
        resim(data["infos/qpos"][rows], data["infos/qvel"][rows], data["actions"][rows])
    )
    np.testing.assert_allclose(obs, data["observations"][rows], atol=1e-5)
    # Exact for hopper. (walker2d / halfcheetah differ by up to ~0.3 in a velocity after some
    # contact steps: the solver's warm start is physics state that (qpos, qvel) do not carry.)
    np.testing.assert_allclose(nobs, data["next_observations"][rows], atol=1e-5)
    np.testing.assert_allclose(rew, data["rewards"][rows], atol=1e-4)
    np.testing.assert_array_equal(done > 0, data["terminals"][rows])


def test_deterministic_for_a_seed(cheetah):
    _, col = cheetah
    a = col.run(None, 300, seed=7, progress=False)
    b = col.run(None, 300, seed=7, progress=False)
    c = col.run(None, 300, seed=8, progress=False)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert not np.array_equal(a["actions"], c["actions"])


def test_cpu_isa_is_the_cpus_widest_capped_by_xla_flags():
    """The instruction set a CPU policy's arithmetic used (samples differ between them)."""
    flags = "fpu sse4_1 sse4_2 avx fma avx2 avx512f avx512bw"
    assert gen.cpu_isa(flags, "") == "AVX512"
    assert (
        gen.cpu_isa(flags, "--xla_force_host_platform_device_count=4 --xla_cpu_max_isa=avx")
        == "AVX"
    )
    assert gen.cpu_isa("fpu sse4_2 avx avx2", "--xla_cpu_max_isa=AVX512") == "AVX2"  # no raise
    assert gen.cpu_isa("fp asimd neon", "") == ""  # not x86


def test_random_dataset_end_to_end(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("MJX_EDP_DATA_DIR", str(tmp_path))
    monkeypatch.setitem(gen.DEFAULT_SIZES, "random", 2000)  # the auto-generated size
    with pytest.raises(DatasetError, match="not generated yet"):
        registry.locate("hopper-random")
    with caplog.at_level("WARNING"):
        tr = registry.load_transitions("hopper-random")  # generates on first use
    assert "generating it now" in caplog.text
    assert catalog.cache_path("hopper-random").exists()
    assert tr.obs.shape == (2000, 11) and tr.action.shape == (2000, 3)
    loaded = registry.load_flat("hopper-random")
    meta = loaded.data.metadata
    assert meta["dataset_name"] == "hopper-random" and meta["generator/backend"] == "c"
    assert meta["provenance/policy"] == "uniform" and meta["generator/seed"] == 0
    assert loaded.located.source == "generated"
    # Regenerating with the same seed gives the same bytes of data.
    again, _ = gen.generate_arrays("hopper-random", transitions=2000, progress=False)
    np.testing.assert_array_equal(again["observations"], loaded.data.observations)
    np.testing.assert_array_equal(again["actions"], loaded.data.actions)


def test_cli_generate(tmp_path, monkeypatch):
    from mjx_edp.data.__main__ import main

    monkeypatch.setenv("MJX_EDP_DATA_DIR", str(tmp_path))
    assert main(["generate", "halfcheetah-random", "--transitions", "1200", "--seed", "2"]) == 0
    data = registry.load_flat("halfcheetah-random").data
    assert data.size == 1200 and data.metadata["generator/seed"] == 2
    assert not data.terminals.any()
    np.testing.assert_array_equal(np.flatnonzero(data.timeouts), [999])  # the 1000th step


def test_missing_policy_message(tmp_path, monkeypatch, capsys):
    from mjx_edp.data.__main__ import main

    monkeypatch.setenv("MJX_EDP_POLICY_DIR", str(tmp_path))
    monkeypatch.setenv("MJX_EDP_DATA_DIR", str(tmp_path / "data"))
    with pytest.raises(DatasetError) as e:
        gen.generate_dataset("walker2d-medium", transitions=100)
    msg = str(e.value)
    assert "walker2d-medium.npz" in msg and "missing" in msg
    assert "python -m mjx_edp.data.generate.train_behaviour walker2d --steps" in msg
    with pytest.raises(DatasetError, match="antmaze-controller.npz.*train_antmaze"):
        gen.generate_dataset("antmaze-large-play", transitions=100)
    with pytest.raises(DatasetError, match="hopper-replay.json"):
        gen.generate_dataset("hopper-medium-replay", transitions=100)
    assert main(["generate", "halfcheetah-expert", "--transitions", "10"]) == 1
    err = capsys.readouterr().err
    assert "halfcheetah-expert.npz" in err and "train_behaviour halfcheetah" in err


def test_policy_file_roundtrip_and_brax_equivalence(tmp_path):
    from brax.training.agents.sac import networks as sac_networks

    nets = sac_networks.make_sac_networks(11, 3)
    key = jax.random.PRNGKey(0)
    brax_params = nets.policy_network.init(key)
    from brax.training.acme import running_statistics

    norm = running_statistics.init_state(jax.ShapeDtypeStruct((11,), jnp.float32))
    ours = policy.from_brax(norm, brax_params, normalize_observations=False)
    obs = jax.random.normal(key, (5, 11))
    logits = nets.policy_network.apply(norm, brax_params, obs)
    brax_mode = nets.parametric_action_distribution.mode(logits)
    np.testing.assert_allclose(policy.mode_action(ours, obs), brax_mode, atol=1e-5)
    path = policy.save_policy(tmp_path / "p.npz", ours, {"script": "test", "seed": 0})
    params, prov = policy.load_policy(path)
    assert prov["script"] == "test" and prov["sha256"] == policy.sha256(path)
    a = policy.sample_action(params, obs, key)
    assert a.shape == (5, 3) and np.all(np.abs(np.asarray(a)) <= 1)
    assert json.loads(path.with_suffix(".json").read_text())["sha256"] == prov["sha256"]


def test_replay_shares():
    assert gen.replay_shares([100, 300, 400], 40) == [10, 20, 10]
    assert sum(gen.replay_shares([7, 13, 50], 101)) == 101


def _write_fake_policies(root, env_name, obs_dim, act_dim):
    """Random-weight policies under the committed names (tests the recipes, not the training)."""
    for i, q in enumerate(("medium", "expert")):
        p = policy.init_params(jax.random.PRNGKey(i), obs_dim, act_dim, hidden=(16,))
        policy.save_policy(root / f"{env_name}-{q}.npz", p, {"script": "test"})
    snaps = []
    for i, step in enumerate((1000, 3000, 4000)):
        p = policy.init_params(jax.random.PRNGKey(10 + i), obs_dim, act_dim, hidden=(16,))
        f = f"{env_name}-replay/step_{step:09d}.npz"
        policy.save_policy(root / f, p, {"script": "test", "step": step})
        snaps.append({"file": f, "step": step})
    manifest = {"snapshots": snaps, "medium_step": 4000}
    (root / f"{env_name}-replay.json").write_text(json.dumps(manifest))


def test_policy_recipes_end_to_end(tmp_path, monkeypatch):
    monkeypatch.setenv("MJX_EDP_POLICY_DIR", str(tmp_path))
    _write_fake_policies(tmp_path, "hopper", 11, 3)
    kw = dict(num_envs=8, progress=False)
    med, meta = gen.generate_arrays("hopper-medium", transitions=600, **kw)
    exp, _ = gen.generate_arrays("hopper-expert", transitions=600, **kw)
    assert meta["provenance"]["policy"]["sha256"] == policy.sha256(tmp_path / "hopper-medium.npz")
    me, _ = gen.generate_arrays("hopper-medium-expert", transitions=1200, **kw)
    # medium-expert is the medium dataset then the expert dataset, generated with the same seed.
    np.testing.assert_array_equal(me["observations"][:600], med["observations"])
    np.testing.assert_array_equal(me["observations"][600:], exp["observations"])
    # A cached half that generating would reproduce exactly is reused, and gives the same data;
    # one of another size (or seed, policy, backend, ...) is not.
    monkeypatch.setenv("MJX_EDP_DATA_DIR", str(tmp_path / "cache"))
    gen.generate_dataset("hopper-medium", transitions=600, **kw)
    again, meta2 = gen.generate_arrays("hopper-medium-expert", transitions=1200, **kw)
    assert meta2["provenance"]["reused_from_cache"] == "hopper-medium"
    assert set(again) == set(me)
    for k in me:
        np.testing.assert_array_equal(again[k], np.asarray(me[k], again[k].dtype))
    _, meta3 = gen.generate_arrays("hopper-medium-expert", transitions=1000, **kw)
    assert "reused_from_cache" not in meta3["provenance"]
    # MuJoCo C recipes run their policy on the CPU wherever they run (the same sample on a CPU
    # of the same instruction set)
    assert meta["generator"]["backend"] == "c" and gen.policy_device("c").platform == "cpu"
    assert meta["generator"]["policy_device"].startswith("cpu:")
    assert meta["generator"]["policy_isa"] == gen.cpu_isa()  # the arithmetic of this sample
    mr, meta = gen.generate_arrays("hopper-medium-replay", transitions=800, **kw)
    assert len(mr["rewards"]) == 800
    rows = [s["rows"] for s in json.loads(meta["provenance"]["policy"]["snapshots"])]
    assert rows == [200, 400, 200]
    # Parts are cut so that no episode runs from one snapshot's data into the next one's.
    ends = mr["terminals"] | mr["timeouts"]
    assert ends[199] and ends[599]


# --------------------------------------------------------------------------- ant-maze


@pytest.mark.parametrize("maze", mazes.MAZE_NAMES)
def test_planner_reaches_goal_cell_from_every_cell(maze):
    """A point that moves 0.5 m per step toward the waypoint reaches the goal from every free
    cell, for every goal cell, without ever standing in a wall cell."""
    planner = antmaze.Planner.for_maze(maze)
    m = mazes.get_maze(maze)
    free = m.free_cells
    starts = jnp.asarray(mazes.cell_to_xy(free), jnp.float32) + 0.3
    goals = jnp.asarray(mazes.cell_to_xy(free), jnp.float32) + 0.7
    walls = jnp.asarray(m.walls)

    def follow(start, goal):
        def body(xy, _):
            wp = planner.waypoint(xy, goal)
            d = wp - xy
            xy = xy + d * jnp.minimum(1.0, 0.5 / jnp.maximum(jnp.linalg.norm(d), 1e-6))
            c = planner.cell(xy)
            return xy, walls[c[0], c[1]]

        xy, in_wall = jax.lax.scan(body, start, None, length=40 * len(free))
        return jnp.linalg.norm(xy - goal), in_wall.any()

    fn = jax.jit(jax.vmap(jax.vmap(follow, (0, None)), (None, 0)))
    dist, in_wall = fn(starts, goals)
    assert not bool(in_wall.any())
    assert float(dist.max()) < 0.51


def test_waypoint_rules():
    planner = antmaze.Planner.for_maze("umaze")
    goal = jnp.array([0.6, 8.9])
    # In the goal's cell the waypoint is the goal itself.
    np.testing.assert_allclose(planner.waypoint(jnp.array([-1.0, 7.0]), goal), goal)
    # From the reset cell (0, 0) the next cell is (1, 2) -> centre (4, 0) + U(0, 1) per axis.
    wp = np.asarray(planner.waypoint(jnp.array([0.2, 0.1]), goal))
    assert 4.0 <= wp[0] <= 5.0 and 0.0 <= wp[1] <= 1.0
    # Fixed within an episode (same goal), different for another goal.
    np.testing.assert_array_equal(wp, planner.waypoint(jnp.array([1.5, -0.5]), goal))
    assert not np.array_equal(wp, planner.waypoint(jnp.array([0.2, 0.1]), goal + 0.1))
    x = antmaze.controller_input(jnp.arange(29.0), jnp.array([3.0, 5.0]))
    assert x.shape == (29,) and np.isclose(np.linalg.norm(x[27:]), 10.0)
    np.testing.assert_array_equal(x[:27], np.arange(2.0, 29.0))


def test_relabel():
    nobs = np.zeros((4, 29), np.float32)
    nobs[:, :2] = [[0.0, 8.0], [0.4, 8.2], [0.0, 8.6], [5.0, 5.0]]
    r, t = antmaze.relabel(nobs, (0.0, 8.0))
    np.testing.assert_array_equal(r, [1, 1, 0, 0])
    np.testing.assert_array_equal(t, [True, True, False, False])


def test_antmaze_recipe_end_to_end(tmp_path, monkeypatch):
    """umaze-diverse with a random-weight controller: goals per episode, multi-start, 1000-step
    timeouts, rewards relabelled against the evaluation goal."""
    monkeypatch.setenv("MJX_EDP_POLICY_DIR", str(tmp_path))
    p = policy.init_params(jax.random.PRNGKey(0), 29, 8, hidden=(16,))
    policy.save_policy(tmp_path / "antmaze-controller.npz", p, {"script": "test"})
    data, meta = gen.generate_arrays(
        "antmaze-umaze-diverse", transitions=2000, num_envs=2, progress=False
    )
    assert data["observations"].shape == (2000, 29) and data["infos/goal"].shape == (2000, 2)
    np.testing.assert_array_equal(np.flatnonzero(data["timeouts"]), [999, 1999])
    goals = data["infos/goal"]
    assert np.all(goals[:1000] == goals[0]) and not np.allclose(goals[0], goals[1000])
    goal = meta["provenance"]["relabel_goal"]
    np.testing.assert_allclose(goal, (0.0, 8.0))  # the umaze evaluation goal cell's centre
    expect = np.linalg.norm(data["next_observations"][:, :2] - goal, axis=1) <= 0.5
    np.testing.assert_array_equal(data["terminals"], expect)
    np.testing.assert_array_equal(data["rewards"], expect.astype(np.float32))
    ends = scores_mod.episode_ends(data["terminals"], data["timeouts"], False)
    assert ends.sum() == 2
    starts = data["observations"][[0, 1000], :2]
    assert np.linalg.norm(starts[0] - starts[1]) > 0.05  # multi-start (random free cell)
    # The evaluation env (MuJoCo C) re-simulates recorded rows: the policies are evaluated in
    # the world the data came from (x, y to 1e-2: the solver's warm start is not recorded).
    from mjx_edp.envs import make

    env = make("ant_maze", maze="umaze", backend="c")
    rows = np.arange(0, 2000, 37)

    @jax.jit
    def resim(qpos, qvel, action):
        s = jax.vmap(lambda q, v: env.reset_to(q, v))(qpos, qvel)
        return s.obs, jax.vmap(env.step)(s, action).obs

    obs, nobs = jax.device_get(
        resim(data["infos/qpos"][rows], data["infos/qvel"][rows], data["actions"][rows])
    )
    np.testing.assert_allclose(obs, data["observations"][rows], atol=1e-5)
    np.testing.assert_allclose(nobs[:, :2], data["next_observations"][rows, :2], atol=1e-2)


# --------------------------------------------------------------------------- training (slow)


@pytest.mark.slow
def test_train_behaviour_tiny_then_generate(tmp_path, monkeypatch):
    """Brax SAC for 2000 steps on CPU: snapshots converted (checked against Brax's inference),
    evaluated, medium/expert/replay files written, and the datasets generate from them."""
    from mjx_edp.data.generate import train_behaviour

    out = tmp_path / "policies"
    argv = ["hopper", "--steps", "2000", "--out", str(out), "--snapshots", "2", "--num-envs", "4"]
    argv += ["--batch-size", "64", "--grad-updates-per-step", "1", "--min-replay", "200"]
    argv += ["--eval-steps", "2000", "--eval-envs", "4", "--brax-eval-envs", "2", "--eval-all"]
    assert train_behaviour.main(argv + ["--checkpoint-dir", str(tmp_path / "ckpt")]) == 0
    summary = json.loads((out / "hopper-training.json").read_text())
    assert [r["step"] for r in summary["snapshots"]] == [1100, 2000]
    assert all(r["conversion_error"] < 1e-4 for r in summary["snapshots"])
    expert = json.loads((out / "hopper-expert.json").read_text())
    assert expert["step"] == 2000 and expert["sha256"] == policy.sha256(out / "hopper-expert.npz")
    # the kept snapshots post-process to the same expert policy, without training
    again = tmp_path / "again"
    argv2 = argv[:1] + ["--from-checkpoints", str(tmp_path / "ckpt"), "--out", str(again)]
    assert train_behaviour.main(argv2 + argv[5:]) == 0
    a, _ = policy.load_policy(out / "hopper-expert.npz")
    b, prov = policy.load_policy(again / "hopper-expert.npz")
    assert prov["postprocessed_from_checkpoints"] and prov["total_steps"] == 2000
    assert all(np.array_equal(a[k], b[k]) for k in a)
    # --only-expert --expert best: the better of the 2 snapshots, and no medium/replay files
    best = tmp_path / "best"
    argv3 = argv2[:3] + [
        "--out",
        str(best),
        "--only-expert",
        "--expert",
        "best",
        "--expert-candidates",
        "2",
    ]
    assert train_behaviour.main(argv3 + argv[5:]) == 0
    assert sorted(p.name for p in best.iterdir()) == [
        "hopper-expert-training.json",
        "hopper-expert.json",
        "hopper-expert.npz",
    ]
    chosen = json.loads((best / "hopper-expert.json").read_text())
    top = max(summary["snapshots"], key=lambda r: r["return_mean"])
    assert chosen["step"] == top["step"] and chosen["expert_selection"].startswith("best")
    monkeypatch.setenv("MJX_EDP_POLICY_DIR", str(out))
    for name in ("hopper-medium", "hopper-medium-replay", "hopper-medium-expert"):
        data, _ = gen.generate_arrays(name, transitions=400, num_envs=4, progress=False)
        assert len(data["rewards"]) == 400


def test_time_budget_stops_after_a_snapshot(monkeypatch):
    import types

    from mjx_edp.data.generate import budget

    seen = []
    clock = iter([0.0, 1.0, 5.0, 11.0, 12.0, 13.0])
    monkeypatch.setattr(budget, "time", types.SimpleNamespace(time=lambda: next(clock)))
    progress = budget.with_budget(lambda step, m: seen.append(step), seconds=10)
    progress(0, {})  # Brax's eval before training never stops, whatever the clock
    progress(100, {})
    with pytest.raises(budget.BudgetSpent) as stop:
        progress(200, {})
    assert seen == [0, 100, 200] and stop.value.step == 200  # the callback ran before stopping
    assert budget.with_budget(lambda s, m: None, None)(10**9, {}) is None


def test_snapshots_to_evaluate_keeps_last_and_near_medium():
    import argparse

    from mjx_edp.data import scores
    from mjx_edp.data.generate import train_behaviour

    expert = 3234.3  # hopper's D4RL expert reference: normalized ~100
    log = [
        {"step": s, "eval/episode_reward": expert * f} for s, f in ((1, 0.02), (2, 0.4), (3, 1.0))
    ]
    args = argparse.Namespace(
        env="hopper", eval_all=False, expert="last", expert_candidates=3, only_expert=False
    )
    assert 30 < scores.normalized_score("hopper", expert * 0.4) < 65
    assert train_behaviour._snapshots_to_evaluate([1, 2, 3, 4], log, args) == {1, 3}
    assert train_behaviour._snapshots_to_evaluate([1, 2, 3], [], args) == {0, 1, 2}  # no scores
    args.eval_all = True
    assert train_behaviour._snapshots_to_evaluate([1, 2, 3, 4], log, args) == {0, 1, 2, 3}
    # --expert best: the last 3 snapshots are evaluated and the best of them is the expert
    args.eval_all, args.expert = False, "best"
    assert train_behaviour._snapshots_to_evaluate([1, 2, 3, 4, 5], log, args) == {1, 2, 3, 4}
    rows = [{"evaluated": True, "return_mean": r} for r in (10.0, 3000.0, 2000.0, 2900.0, 2500.0)]
    assert train_behaviour.pick_expert(rows, args) == 3  # 3000 at index 1 is not a finalist
    args.expert = "last"
    assert train_behaviour.pick_expert(rows, args) == 4


def test_train_behaviour_from_empty_checkpoint_dir(tmp_path, capsys):
    from mjx_edp.data.generate import train_behaviour

    assert train_behaviour.main(["hopper", "--from-checkpoints", str(tmp_path)]) == 2
    assert "no Brax snapshot" in capsys.readouterr().err
    assert train_behaviour.main(["hopper"]) == 2
    assert "--steps is required" in capsys.readouterr().err


def test_goal_reach_env_rewards_progress():
    env = antmaze.GoalReachEnv(antmaze.GoalReachConfig(backend="c", episode_length=50))
    s = jax.jit(env.reset)(jax.random.PRNGKey(0))
    assert s.obs.shape == (29,) and np.isclose(np.linalg.norm(s.obs[27:]), 10.0)
    d = float(jnp.linalg.norm(s.data.qpos[:2] - s.info["goal"]))
    assert 1.0 <= d <= 6.0
    n = jax.jit(env.step)(s, jnp.zeros(8))
    d1 = float(jnp.linalg.norm(n.data.qpos[:2] - s.info["goal"]))
    np.testing.assert_allclose(float(n.reward), (d - d1) / env.dt, rtol=1e-3, atol=1e-4)
    assert float(n.done) == 0.0


def test_antmaze_success_cli_missing_controller(tmp_path, monkeypatch, capsys):
    from mjx_edp.data.generate import antmaze_success

    monkeypatch.setenv("MJX_EDP_POLICY_DIR", str(tmp_path))
    assert antmaze_success.main(["umaze"]) == 1
    err = capsys.readouterr().err
    assert "antmaze-controller.npz" in err and "train_antmaze" in err


@pytest.mark.slow
def test_train_antmaze_tiny_then_success(tmp_path):
    from mjx_edp.data.generate import antmaze_success, train_antmaze

    argv = ["--steps", "4000", "--out", str(tmp_path), "--num-envs", "8", "--batch-size", "8"]
    argv += ["--num-minibatches", "2", "--unroll-length", "10", "--evals", "2"]
    argv += ["--brax-eval-envs", "2", "--episode-length", "100", "--success-mazes", "umaze"]
    argv += ["--success-episodes", "4"]
    assert train_antmaze.main(argv) == 0
    prov = json.loads((tmp_path / "antmaze-controller.json").read_text())
    assert prov["conversion_error"] < 1e-4 and 0.0 <= prov["success_rate"]["umaze"] <= 1.0
    params, _ = policy.load_policy(tmp_path / "antmaze-controller.npz")
    rate = antmaze_success.measure("umaze", params, episodes=4, backend="c")
    assert 0.0 <= rate <= 1.0
    # measured later (the GPU job leaves it to the CPU): --record stores it in the sidecar
    path = str(tmp_path / "antmaze-controller.npz")
    cli = ["medium", "--episodes", "4", "--policy", path, "--backend", "c"]
    assert antmaze_success.main(cli + ["--no-noise", "--record"]) == 1  # not the target's policy
    assert antmaze_success.main(cli + ["--record"]) == 0
    after = json.loads((tmp_path / "antmaze-controller.json").read_text())
    assert set(after["success_rate"]) == {"umaze", "medium"}
    assert (
        after["sha256"] == prov["sha256"] and after["success_measured"]["medium"]["episodes"] == 4
    )
    policy.load_policy(path)  # the npz still matches its sidecar


def test_dataset_table(tmp_path, monkeypatch):
    import importlib.util
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / "dataset_table.py"
    spec = importlib.util.spec_from_file_location("dataset_table", script)
    table = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(table)
    monkeypatch.setenv("MJX_EDP_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("MJX_EDP_POLICY_DIR", str(tmp_path / "policies"))
    monkeypatch.setenv("D4RL_DATASET_DIR", str(tmp_path / "d4rl"))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    gen.generate_dataset("halfcheetah-random", transitions=2000, progress=False)
    out = tmp_path / "datasets.md"
    assert table.main(["--out", str(out)]) == 0
    text = out.read_text()
    row = next(line for line in text.splitlines() if line.startswith("| halfcheetah-random |"))
    cells = [c.strip() for c in row.split("|")[1:-1]]
    assert cells[1] == "2000" and cells[2] == "2" and cells[5] == "generated"
    mean_return = float(cells[3].split("±")[0])
    assert abs(float(cells[4]) - scores_mod.normalized_score("halfcheetah", mean_return)) < 0.1
    assert "| hopper-medium | not generated (needs policy hopper-medium.npz)" in text
    assert "needs policy antmaze-controller.npz" in text
    assert "train_behaviour walker2d --steps" in text


def test_committed_hopper_policies_meet_their_targets():
    """The committed files are the ones their provenance describes, the recorded scores meet the
    D4RL targets, and the expert really walks: it stays up for 300 steps in our env."""
    from pathlib import Path

    root = Path(gen.__file__).parent / "policies"
    expert, prov_e = policy.load_policy(root / "hopper-expert.npz")
    _, prov_m = policy.load_policy(root / "hopper-medium.npz")
    for prov in (prov_e, prov_m):
        recorded = json.loads((root / f"hopper-{prov['role']}.json").read_text())
        assert recorded.get("sha256", prov["sha256"]) == prov["sha256"]
    assert prov_e["normalized"] >= 90 and 30 <= prov_m["normalized"] <= 65
    assert prov_e["eval"]["actions"] == "sampled"  # scored as the data is collected
    env = envs.make("hopper", backend="c")
    step = jax.jit(lambda s: env.step(s, policy.mode_action(expert, s.obs[None])[0]))
    s = jax.jit(env.reset)(jax.random.PRNGKey(3))
    for _ in range(300):
        s = step(s)
        assert float(s.done) == 0.0
    assert float(s.data.qpos[0]) > 1.0  # and moved forward


def test_every_committed_policy_meets_its_target():
    """No committed expert or medium file misses its D4RL target: a run that fell short commits
    only what met it, and every locomotion env has both."""
    from pathlib import Path

    root = Path(gen.__file__).parent / "policies"
    found = {}
    for path in sorted(root.glob("*-expert.npz")) + sorted(root.glob("*-medium.npz")):
        _, prov = policy.load_policy(path)
        env, role = path.stem.rsplit("-", 1)
        found[path.stem] = prov["normalized"]
        assert prov["role"] == role and prov["eval"]["actions"] == "sampled"
        ok = prov["normalized"] >= 90 if role == "expert" else 30 <= prov["normalized"] <= 65
        assert ok, f"{path.name}: normalized {prov['normalized']:.1f} misses the {role} target"
        if role == "medium":  # the replay buffer ends where this medium snapshot was taken
            replay = json.loads((root / f"{env}-replay.json").read_text())
            assert replay["medium_step"] == prov["step"]
    envs = ("hopper", "walker2d", "halfcheetah")
    committed = {f"{env}-{role}" for env in envs for role in ("expert", "medium")}
    assert committed <= set(found)


def test_train_antmaze_export_needs_a_recorded_run(tmp_path):
    from mjx_edp.data.generate import train_antmaze

    with pytest.raises(SystemExit):  # argparse: --export needs --checkpoint-dir
        train_antmaze.main(["--export"])
    with pytest.raises(SystemExit, match="holds no finished segment"):
        train_antmaze.main(["--export", "--checkpoint-dir", str(tmp_path)])


def test_committed_antmaze_controller_meets_its_target():
    """The committed controller is the file its provenance describes, its recorded success rate
    (>= 200 noisy episodes) meets 80% in every maze, and it really reaches goals: a few umaze
    evaluation episodes on the CPU (the full measurement is `antmaze_success MAZE`)."""
    from mjx_edp.data.generate import CONTROLLER_STEM, antmaze_success

    params, prov = policy.load_policy(policy.policy_path(CONTROLLER_STEM))
    assert prov["conversion_error"] < 1e-4 and prov["success_episodes"] >= 200
    assert set(prov["success_rate"]) == {"umaze", "medium", "large"}
    for maze, rate in prov["success_rate"].items():
        assert rate >= 0.8, f"{maze}: recorded success {rate:.2f} < 0.8"
    assert antmaze_success.measure("umaze", params, episodes=8, backend="c", seed=3) >= 0.5


@pytest.mark.slow
def test_train_antmaze_resumes_in_segments(tmp_path, capsys, monkeypatch):
    """Two commands, one run: the first is killed after its first checkpoint, the second
    restores that checkpoint and goes on; steps add up; a checkpoint dir is never started over or
    resumed from nothing."""
    from mjx_edp.data.generate import budget, train_antmaze

    ckpt = tmp_path / "ckpt"
    argv = ["--steps", "2000", "--out", str(tmp_path), "--num-envs", "8", "--batch-size", "8"]
    argv += ["--num-minibatches", "2", "--unroll-length", "10", "--evals", "2"]
    argv += ["--brax-eval-envs", "2", "--episode-length", "50", "--success-mazes"]
    argv += ["--checkpoint-dir", str(ckpt)]
    with pytest.raises(SystemExit, match="holds no finished segment"):
        train_antmaze.main(argv + ["--resume"])

    def killed_after_first_checkpoint(progress, seconds):
        def wrapped(step, metrics):
            progress(step, metrics)
            if int(step) > 0:
                raise RuntimeError("killed")

        return wrapped

    with monkeypatch.context() as m:
        m.setattr(budget, "with_budget", killed_after_first_checkpoint)
        with pytest.raises(RuntimeError, match="killed"):
            train_antmaze.main(argv)
    assert not (tmp_path / "antmaze-controller.json").exists()  # the command died
    with pytest.raises(SystemExit, match="already holds a run's segments"):
        train_antmaze.main(argv)
    assert train_antmaze.main(argv + ["--resume"]) == 0
    assert "resuming from" in capsys.readouterr().out
    prov = json.loads((tmp_path / "antmaze-controller.json").read_text())
    segs = prov["segments"]
    assert [s["dir"] for s in segs] == ["segment-00", "segment-01"]
    assert [s["seed"] for s in segs] == [0, 1]
    assert segs[0]["steps"] > 0 and prov["steps"] == sum(s["steps"] for s in segs)
    steps = [row["step"] for row in prov["brax_eval"]]
    assert steps == sorted(steps) and steps[-1] == prov["steps"]  # one cumulative axis
    last = train_antmaze.latest_checkpoint(ckpt)
    assert last.parent.name == "segment-01" and int(last.name) == segs[-1]["steps"]
    # --export rebuilds the same controller from the checkpoint alone (no training)
    out = tmp_path / "exported"
    cli = ["--export", "--checkpoint-dir", str(ckpt), "--out", str(out), "--success-mazes"]
    assert train_antmaze.main(cli) == 0
    exported, exp_prov = policy.load_policy(out / "antmaze-controller.npz")
    trained, _ = policy.load_policy(tmp_path / "antmaze-controller.npz")
    assert exp_prov["steps"] == prov["steps"] and exp_prov["exported_from"] == str(last)
    assert exp_prov["hyperparameters"] == dict(prov["hyperparameters"], seed=1)  # segment 1's
    for k in trained:
        np.testing.assert_array_equal(np.asarray(exported[k]), np.asarray(trained[k]))


@pytest.mark.slow
def test_samples_by_isa_script_generates_once_per_cap(tmp_path):
    """scripts/samples_by_isa.py: one generation per instruction-set cap, each recording the set
    its policy ran with (the dataset's `generator/policy_isa`)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "samples_by_isa.py"
    spec = importlib.util.spec_from_file_location("samples_by_isa", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "rows.json"
    args = ["hopper-medium", "--isas", "native", "SSE4_2", "--transitions", "600"]
    assert mod.main([*args, "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [r["isa"] for r in rows] == [gen.cpu_isa(), "SSE4_2"]
    assert all(r["transitions"] == 600 and not r["same_as_docs"] for r in rows)
    with pytest.raises(SystemExit, match="generating hopper-nothing"):
        mod.main(["hopper-nothing", "--isas", "native", "--transitions", "600"])
