"""Agents on probe problems with known answers (their scan / vmap composition, presets and
update details: test_agents.py).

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

from mjx_edp.agents import edp, make_agent, run_updates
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
