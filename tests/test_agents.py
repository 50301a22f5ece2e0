"""The agents' updates under scan / vmap, their presets, reward transforms and update details (the
probe problems with known answers: test_agents_learning.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_agents_learning import bandit

from mjx_edp.agents import agent_names, config, edp, make_agent, run_updates, td3bc
from mjx_edp.agents.updates import transform_reward
from mjx_edp.diffusion.samplers import SamplingConfig


def tiny(name, **kw):
    if name not in ("td3bc", "diffusion_ql"):
        kw.setdefault("sampling", SamplingConfig(nfe=3))
    return make_agent(name, hidden=(32, 32), **kw)


# One representative per distinct update program in the default run: EDP's sampled-target branch
# (edp_td3), its IQL branch (edp_iql) and TD3+BC's update. edp_crr (the same branch as edp_td3 with
# another policy weight), diffusion_bc (edp_td3's update at eta = 0) and diffusion_ql (edp_td3's
# with the chain back-propagated: test_full_chain_fallback_backpropagates) are `pytest -m slow`:
# each is one more compile (10-20 s cold) of a program already composed here.
_SAME_UPDATE_AS_A_FAST_ONE = ("edp_crr", "diffusion_bc", "diffusion_ql")


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=pytest.mark.slow) if n in _SAME_UPDATE_AS_A_FAST_ONE else n
        for n in agent_names()
    ],
)
def test_update_composes_under_scan_and_vmap(name):
    data = bandit(512)
    agent = tiny(name)
    keys = jax.random.split(jax.random.key(0), 2)
    states = jax.vmap(lambda k: agent.init(k, 1, 1))(keys)
    run = jax.jit(jax.vmap(lambda s, k: run_updates(agent.update, s, data, k, 3, 32)))
    out, metrics = run(states, keys)
    assert np.all(np.asarray(out.step) == 3)
    for k, v in metrics.items():
        assert k.startswith("train/") and v.shape == (2, 3) and np.all(np.isfinite(v)), k
    # the two seeds really differ
    assert not np.allclose(jax.tree.leaves(out)[0][0], jax.tree.leaves(out)[0][1])
    if name in ("edp_iql", "td3bc"):  # seed 0 of the vmapped run equals the same run on its own
        single, _ = jax.jit(lambda s, k: run_updates(agent.update, s, data, k, 3, 32))(
            jax.tree.map(lambda x: x[0], states), keys[0]
        )
        for a, b in zip(jax.tree.leaves(single), jax.tree.leaves(out), strict=True):
            np.testing.assert_allclose(a, b[0], rtol=2e-4, atol=2e-5)
    obs = jnp.zeros((5, 1))
    sampling = agent.eval_sampling and SamplingConfig(
        method=agent.eval_sampling.method, nfe=3, num_candidates=4
    )
    act = agent.act(jax.tree.map(lambda x: x[0], out), obs, jax.random.key(1), sampling)
    assert act.shape == (5, 1) and float(jnp.abs(act).max()) <= 1.0


def test_target_policy_schedule():
    data = bandit(256)
    agent = tiny("edp_iql", policy_target_start=4, policy_target_every=2)
    state = agent.init(jax.random.key(0), 1, 1)
    init_target = state.policy_target
    step = jax.jit(agent.update)
    moved = []
    for i in range(1, 8):
        prev = state.policy_target
        state, _ = step(state, jax.tree.map(lambda x: x[:32], data), jax.random.key(i))
        changed = not all(
            np.array_equal(a, b)
            for a, b in zip(
                jax.tree.leaves(prev), jax.tree.leaves(state.policy_target), strict=True
            )
        )
        moved.append(changed)
    assert moved == [False, False, False, True, False, True, False]
    # the Polyak step: target = 0.995 target + 0.005 policy
    assert not np.array_equal(
        jax.tree.leaves(init_target)[0], jax.tree.leaves(state.policy_target)[0]
    )


def test_full_chain_fallback_backpropagates():
    """use_action_approximation=False differentiates through the sampler; both give a gradient.

    Without a0 clipping: at initialisation the net predicts ~0 noise, so every implied a0 is out of
    the box and a clipped chain has zero gradient (training on L_diff removes that quickly)."""
    data = jax.tree.map(lambda x: x[:64], bandit(256))
    grads = {}
    for approx in (True, False):
        cfg = config.edp_preset("td3", hidden=(32, 32), use_action_approximation=approx, eta=1.0)
        cfg = cfg.replace(sampling=SamplingConfig(nfe=3, order=3, clip_denoised=False))
        state = edp.init(jax.random.key(0), 1, 1, cfg)
        g = jax.grad(
            lambda p, state=state: edp._policy_loss(
                p, state, data, jax.random.key(1), state.critic, None
            )[1]["train/pi_loss"]
        )(state.policy)
        norm = float(optax_global_norm(g))
        assert np.isfinite(norm) and norm > 0, (approx, norm)
        grads[approx] = g
    diff = jax.tree.map(lambda a, b: a - b, grads[True], grads[False])
    assert float(optax_global_norm(diff)) > 1e-3 * float(optax_global_norm(grads[True]))


def optax_global_norm(tree):
    return jnp.sqrt(sum(jnp.sum(jnp.square(x)) for x in jax.tree.leaves(tree)))


def test_presets_and_reward_transforms():
    r = jnp.array([0.0, 1.0])
    np.testing.assert_allclose(transform_reward(r, "minus_one"), [-1.0, 0.0])
    np.testing.assert_allclose(transform_reward(r, "shift_scale"), [-2.0, 2.0])
    iql = make_agent("edp_iql", family="antmaze").config
    assert (iql.reward_transform, iql.iql_expectile, iql.iql_beta) == ("minus_one", 0.9, 10.0)
    assert make_agent("edp_td3", family="antmaze").config.reward_transform == "shift_scale"
    assert make_agent("edp_crr", family="antmaze").config.reward_transform == "shift_scale"
    loco = make_agent("edp_td3").config
    assert (loco.lr, loco.grad_clip, loco.eta, loco.alpha, loco.num_diffusion_steps) == (
        3e-4,
        5.0,
        1.0,
        2.0,
        1000,
    )
    dql = make_agent("diffusion_ql").config
    assert (dql.num_diffusion_steps, dql.schedule, dql.use_action_approximation) == (5, "vp", False)
    assert make_agent("diffusion_bc").config.eta == 0.0
    assert (
        config.train_steps("locomotion") == 2_000_000 and config.train_steps("antmaze") == 1_000_000
    )
    with pytest.raises(KeyError):
        make_agent("nope")


def test_max_q_backup_uses_the_max():
    data = jax.tree.map(lambda x: x[:64], bandit(256))
    data = data.replace(terminal=jnp.zeros(64))
    ys = {}
    for mq in (False, True):
        cfg = config.edp_preset("td3", hidden=(32, 32), max_q_backup=mq, max_q_samples=10)
        state = edp.init(jax.random.key(0), 1, 1, cfg)
        ys[mq] = edp._sampled_target(state, data, data.reward, jax.random.key(1))
    # the max over 10 samples of each critic, then the min, is above one sample's min on average
    assert float(jnp.mean(ys[True] - ys[False])) > 0


def test_td3bc_obs_normaliser():
    data = bandit(256).replace(obs=3.0 + 2.0 * bandit(256).obs)
    state = td3bc.init(jax.random.key(0), 1, 1, config.TD3BCConfig(hidden=(16,)))
    mean, std = td3bc.obs_stats(data)
    state = td3bc.with_obs_stats(state, mean, std)
    np.testing.assert_allclose(float(state.obs_mean[0]), float(data.obs.mean()), rtol=1e-5)
    a1 = td3bc.act(state, data.obs[:4], None)
    a2 = td3bc._nets(state.config, 1)[0].apply(state.actor, (data.obs[:4] - mean) / std)
    np.testing.assert_allclose(a1, a2)


@pytest.mark.slow
def test_scan_unroll_changes_nothing_but_speed():
    data = bandit(512)
    agent = tiny("edp_td3")
    state = agent.init(jax.random.key(0), 1, 1)
    key = jax.random.key(1)
    runs = [
        jax.jit(lambda s, k, u=u: run_updates(agent.update, s, data, k, 4, 32, unroll=u))(
            state, key
        )
        for u in (1, 2)
    ]
    for a, b in zip(jax.tree.leaves(runs[0]), jax.tree.leaves(runs[1]), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
