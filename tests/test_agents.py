"""Agents on probe problems with known answers, plus scan / vmap composition.

Bandit: one step (terminal = 1), two action modes of equal mass, reward 3 at the good mode and 0
at the bad one. Diffusion BC must reproduce both modes; Q-guided agents must put most mass on the
good mode. MDP: action-independent dynamics, so Q(s, .) is known in closed form, including a
time-limit cut that must still bootstrap.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_edp.agents import agent_names, config, edp, make_agent, run_updates, td3bc
from mjx_edp.agents.updates import transform_reward
from mjx_edp.data.dataset import Transitions
from mjx_edp.diffusion.samplers import SamplingConfig

GOOD, BAD, GAP = -0.5, 0.5, 3.0
SMALL = dict(hidden=(64, 64, 64), lr=1e-3)
# Bandit TD targets are multiplied by (1 - terminal) = 0: a short target sampler keeps compiles
# small without changing what is tested. Evaluation (`act`) uses the default 15-NFE sampler.
FAST_TARGETS = SamplingConfig(nfe=6)


def bandit(n=4096):
    k1, k2, k3 = jax.random.split(jax.random.key(0), 3)
    good = jax.random.bernoulli(k1, 0.5, (n,))
    a = jnp.where(good, GOOD, BAD) + 0.05 * jax.random.normal(k2, (n,))
    obs = 0.1 * jax.random.normal(k3, (n, 1))
    return Transitions(
        obs=obs,
        action=a[:, None],
        reward=jnp.where(good, GAP, 0.0),
        next_obs=obs,
        terminal=jnp.ones(n),
        timeout=jnp.zeros(n),
    )


@functools.cache
def trained(name, steps=2000, **kw):
    extra = {} if name in ("td3bc", "diffusion_ql") else {"sampling": FAST_TARGETS}
    agent = make_agent(name, **{**SMALL, **extra, **kw})
    state = agent.init(jax.random.key(1), 1, 1)
    train = jax.jit(lambda s, k: run_updates(agent.update, s, bandit(), k, steps, 256))
    state, metrics = train(state, jax.random.key(2))
    return agent, state, metrics


def bandit_actions(name, sampling=None):
    agent, state, _ = trained(name)
    obs = jnp.zeros((2000 if sampling is None else 500, 1))
    if sampling is None:
        return np.asarray(agent.act(state, obs, jax.random.key(3)))[:, 0]
    return np.asarray(agent.act(state, obs, jax.random.key(3), sampling))[:, 0]


def frac_good(a):
    return float(np.mean(np.abs(a - GOOD) < np.abs(a - BAD)))


def test_diffusion_bc_reproduces_both_modes():
    a = bandit_actions("diffusion_bc")
    near = np.minimum(np.abs(a - GOOD), np.abs(a - BAD)) < 0.2
    assert near.mean() > 0.85, near.mean()
    assert 0.4 < frac_good(a) < 0.6, frac_good(a)


@pytest.mark.parametrize(
    "name", ["edp_td3", "edp_crr", "edp_iql", pytest.param("diffusion_ql", marks=pytest.mark.slow)]
)
def test_q_guided_policies_prefer_the_better_mode(name):
    a = bandit_actions(name)
    assert frac_good(a) > 0.65, frac_good(a)
    assert frac_good(a) > frac_good(bandit_actions("diffusion_bc")) + 0.12
    assert a.mean() < -0.1, a.mean()
    _, _, m = trained(name)
    assert np.all(np.isfinite(np.asarray(m["train/policy_loss"])))


def test_critic_learns_bandit_and_eas_picks_good_mode():
    _, state, m = trained("edp_td3")
    critic = edp._nets(state.config, 1)[1]
    q = critic(state.critic, jnp.zeros((2, 1)), jnp.array([[GOOD], [BAD]]))
    np.testing.assert_allclose(np.asarray(q), [[GAP, 0.0], [GAP, 0.0]], atol=0.15)
    # EAS with 50 candidates (Alg. 2) on top of the same policy: almost always the good mode.
    a = bandit_actions("edp_td3", SamplingConfig(num_candidates=50))
    assert frac_good(a) > 0.95 > frac_good(bandit_actions("edp_td3")) + 0.05


def test_td3bc_learns_bandit():
    a = bandit_actions("td3bc")
    # deterministic: one action for every state; BC alone would sit between the modes (at 0)
    assert np.ptp(a) < 0.05 and a.mean() < -0.3, (a.mean(), np.ptp(a))


# ---------------------------------------------------------------- critics on a known MDP

GAMMA = 0.8


def chain_mdp(n=3000):
    """s0 -> s1 (r 1) -> s2 (r 2, time-limit cut: bootstraps) -> s0 (r 0); s3 -> end (r 5)."""
    obs = np.eye(4, dtype=np.float32)
    src, dst = [0, 1, 2, 3], [1, 2, 0, 3]
    rew, term, tout = [1.0, 2.0, 0.0, 5.0], [0, 0, 0, 1], [0, 1, 0, 0]
    idx = np.arange(n) % 4
    act = np.random.default_rng(0).uniform(-1, 1, (n, 2)).astype(np.float32)
    data = Transitions(
        obs=jnp.asarray(obs[np.take(src, idx)]),
        action=jnp.asarray(act),
        reward=jnp.asarray(np.take(rew, idx), jnp.float32),
        next_obs=jnp.asarray(obs[np.take(dst, idx)]),
        terminal=jnp.asarray(np.take(term, idx), jnp.float32),
        timeout=jnp.asarray(np.take(tout, idx), jnp.float32),
    )
    q0 = (1 + GAMMA * 2) / (1 - GAMMA**3)
    q2 = GAMMA * q0
    return data, np.array([q0, 2 + GAMMA * q2, q2, 5.0])


@pytest.mark.parametrize("name", ["edp_td3", "edp_iql"])
def test_critics_converge_to_known_q(name):
    data, q_true = chain_mdp()
    agent = make_agent(
        name, hidden=(64, 64), lr=1e-3, discount=GAMMA, critic_tau=0.02, sampling=FAST_TARGETS
    )
    state = agent.init(jax.random.key(0), 4, 2)
    state, _ = jax.jit(lambda s, k: run_updates(agent.update, s, data, k, 2500, 256))(
        state, jax.random.key(1)
    )
    critic = edp._nets(state.config, 2)[1]
    acts = jax.random.uniform(jax.random.key(2), (64, 4, 2), minval=-1, maxval=1)
    q = critic(state.critic, jnp.broadcast_to(jnp.eye(4), (64, 4, 4)), acts)  # (2, 64, 4)
    np.testing.assert_allclose(np.asarray(q.mean((0, 1))), q_true, rtol=0.05)


# ---------------------------------------------------------------- composition and plumbing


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
