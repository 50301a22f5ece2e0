"""Efficient Diffusion Policies (Kang et al., NeurIPS 2023): a diffusion policy trained with
L_diff (Eqn 5) plus a policy-improvement term evaluated at the action approximation a_hat0
(Eqn 9), with TD3, CRR or IQL improvement (appendix A.1-A.3, Alg. 1).

Pure functions over an `EDPState` pytree:
    init(key, obs_dim, act_dim, config) -> state
    update(state, batch, key) -> (state, metrics)     # one gradient step of every network
    act(state, obs, key, sampling_config) -> action   # DPM-Solver / DDPM, optional EAS
The config is static data inside the state, so `jax.jit(update)` compiles one program per config.
The agents of this update (EDP-TD3 / CRR / IQL and diffusion BC) are registered at the end.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjx_edp.agents.config import EVAL_SAMPLING, EDPConfig, diffusion_bc_preset, edp_preset
from mjx_edp.agents.spec import per_family, register
from mjx_edp.agents.updates import (
    gradient_step,
    make_optimizer,
    polyak,
    polyak_if,
    transform_reward,
)
from mjx_edp.data.dataset import Transitions
from mjx_edp.diffusion import losses, samplers
from mjx_edp.diffusion.networks import MLP, Critic, NoiseNet
from mjx_edp.diffusion.samplers import SamplingConfig
from mjx_edp.diffusion.schedules import make_schedule

DEFAULT_SAMPLING = SamplingConfig()  # DPM-Solver, 15 NFE, order 3, no EAS
# What the policy-improvement term logs: absent from a run with eta = 0 (diffusion BC).
IMPROVEMENT_METRICS = ("train/pi_loss", "train/q_policy", "train/weight_mean")


@struct.dataclass
class EDPState:
    policy: Any  # noise-prediction network eps_theta
    policy_target: Any  # draws a' for TD targets (Polyak every 5 steps from step 1000)
    critic: Any  # Q1, Q2 stacked on a leading axis
    critic_target: Any
    value: Any  # IQL's V(s); {} for TD3 / CRR
    policy_opt: Any
    critic_opt: Any
    value_opt: Any
    step: jax.Array  # number of updates done
    config: EDPConfig = struct.field(pytree_node=False)
    act_dim: int = struct.field(pytree_node=False)


def _nets(cfg: EDPConfig, act_dim: int):
    return (
        NoiseNet(act_dim, cfg.hidden, cfg.layer_norm),
        Critic(cfg.hidden, cfg.critic_layer_norm),
        MLP(cfg.hidden, 1, cfg.critic_layer_norm),
    )


def init(key: jax.Array, obs_dim: int, act_dim: int, config: EDPConfig) -> EDPState:
    noise_net, critic, value_net = _nets(config, act_dim)
    k_pi, k_q, k_v = jax.random.split(key, 3)
    obs, act = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
    policy = noise_net.init(k_pi, obs, act, jnp.zeros((1,)))
    q = critic.init(k_q, obs, act)
    v = value_net.init(k_v, obs) if config.algo == "iql" else {}
    tx = make_optimizer(config.lr, config.grad_clip)
    return EDPState(
        policy=policy,
        policy_target=policy,
        critic=q,
        critic_target=q,
        value=v,
        policy_opt=tx.init(policy),
        critic_opt=tx.init(q),
        value_opt=tx.init(v),
        step=jnp.zeros((), jnp.int32),
        config=config,
        act_dim=act_dim,
    )


def sample_actions(
    state: EDPState, params, obs: jax.Array, key: jax.Array, sampling: SamplingConfig
) -> jax.Array:
    """Run the reverse process of the policy `params` for every row of `obs` (any leading dims)."""
    cfg = state.config
    noise_net = _nets(cfg, state.act_dim)[0]
    schedule = make_schedule(cfg.schedule, cfg.num_diffusion_steps)
    eps_fn = lambda a, k: noise_net.apply(params, obs, a, k)  # noqa: E731
    return samplers.sample(eps_fn, schedule, key, obs.shape[:-1] + (state.act_dim,), sampling)


def act(
    state: EDPState,
    obs: jax.Array,
    key: jax.Array,
    sampling_config: SamplingConfig = DEFAULT_SAMPLING,
) -> jax.Array:
    """Actions for a batch of observations; with `num_candidates` > 1, energy-based selection
    (Alg. 2) among that many samples per observation, p ∝ exp(min(Q1, Q2) / T)."""
    n = sampling_config.num_candidates
    if n <= 1:
        return sample_actions(state, state.policy, obs, key, sampling_config)
    lead, obs_dim = obs.shape[:-1], obs.shape[-1]
    flat = jnp.broadcast_to(obs.reshape(-1, obs_dim), (n, int(np.prod(lead, dtype=int)), obs_dim))
    k_sample, k_select = jax.random.split(key)
    cands = sample_actions(state, state.policy, flat, k_sample, sampling_config)
    q = _nets(state.config, state.act_dim)[1](state.critic, flat, cands).min(0)
    a = samplers.energy_based_selection(k_select, cands, q, sampling_config.eas_temperature)
    return a.reshape(lead + (state.act_dim,))


# ---------------------------------------------------------------- losses


def _log_normal_unit(x: jax.Array, mean: jax.Array) -> jax.Array:
    """log N(x; mean, I), summed over the action axis."""
    d = x.shape[-1]
    return -0.5 * jnp.sum(jnp.square(x - mean), -1) - 0.5 * d * np.log(2 * np.pi)


def _crr_weight(cfg: EDPConfig, critic: Critic, q_params, batch, a_pi, key) -> jax.Array:
    """w = min(20, exp(A / beta)), A = minQ(s, a) - mean_i minQ(s, a_i), a_i ~ N(a_hat0, sigma^2),
    current critics (Eqn 21)."""
    q_data = critic(q_params, batch.obs, batch.action).min(0)
    noise = jax.random.normal(key, (cfg.crr_num_samples,) + a_pi.shape)
    # Why clip: the critics have only seen actions inside the box.
    a_i = jnp.clip(jax.lax.stop_gradient(a_pi) + cfg.crr_sigma * noise, -1.0, 1.0)
    obs_i = jnp.broadcast_to(batch.obs, (cfg.crr_num_samples,) + batch.obs.shape)
    baseline = critic(q_params, obs_i, a_i).min(0).mean(0)
    return jnp.minimum(cfg.crr_weight_max, jnp.exp((q_data - baseline) / cfg.crr_beta))


def _policy_loss(params, state: EDPState, batch: Transitions, key, q_params, weight, eta=None):
    cfg = state.config
    noise_net, critic, _ = _nets(cfg, state.act_dim)
    schedule = make_schedule(cfg.schedule, cfg.num_diffusion_steps)
    k_t, k_eps, k_j, k_crr, k_chain = jax.random.split(key, 5)
    k = jax.random.randint(k_t, batch.action.shape[:1], 0, cfg.num_diffusion_steps)
    eps = jax.random.normal(k_eps, batch.action.shape)
    a_k = losses.q_sample(schedule, batch.action, k, eps)
    eps_pred = noise_net.apply(params, batch.obs, a_k, k.astype(jnp.float32))
    l_diff = losses.diffusion_loss(eps, eps_pred)  # Eqn 5
    metrics = {"train/diffusion_loss": l_diff}
    if eta is None and cfg.eta == 0.0:  # diffusion BC: no improvement term to compute
        return l_diff, metrics

    if cfg.use_action_approximation:
        # Eqn 9 from the same forward pass: one network evaluation per policy update.
        a_pi = losses.approximate_action(schedule, a_k, k, eps_pred)
    else:
        # The Diffusion-QL way: back-propagate through the whole reverse chain.
        a_pi = sample_actions(state, params, batch.obs, k_chain, cfg.sampling)

    if cfg.algo == "td3":
        # A.1: Q1 or Q2 with probability 1/2 each step; only the chosen critic is evaluated.
        j = jax.random.bernoulli(k_j).astype(jnp.int32)
        q = critic.member(q_params, j, batch.obs, a_pi)
        lam = cfg.alpha / jax.lax.stop_gradient(jnp.mean(jnp.abs(q)))  # TD3+BC normalisation
        l_pi = -lam * jnp.mean(q)
        metrics["train/q_policy"] = jnp.mean(q)
    else:
        if cfg.algo == "crr":
            weight = _crr_weight(cfg, critic, q_params, batch, a_pi, k_crr)
        # Eqn 13 surrogate: log pi(a | s) ~ log N(a; a_hat0, I), weighted as in Eqn 20.
        l_pi = -jnp.mean(weight * _log_normal_unit(batch.action, a_pi))
        metrics["train/weight_mean"] = jnp.mean(weight)
    metrics["train/pi_loss"] = l_pi
    return l_diff + (cfg.eta if eta is None else eta) * l_pi, metrics


def _policy_step(state: EDPState, batch, key, q_params, weight=None, eta=None):
    cfg = state.config
    grad_fn = jax.value_and_grad(_policy_loss, has_aux=True)
    (loss, metrics), grads = grad_fn(state.policy, state, batch, key, q_params, weight, eta)
    tx = make_optimizer(cfg.lr, cfg.grad_clip)
    params, opt = gradient_step(tx, state.policy, state.policy_opt, grads)
    return params, opt, {**metrics, "train/policy_loss": loss}


def _critic_step(state: EDPState, batch, y):
    """MSE(Q1, y) + MSE(Q2, y) on dataset actions."""
    cfg = state.config
    critic = _nets(cfg, state.act_dim)[1]

    def loss_fn(p):
        q = critic(p, batch.obs, batch.action)
        return jnp.sum(jnp.mean(jnp.square(q - y), -1)), q

    (loss, q), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.critic)
    tx = make_optimizer(cfg.lr, cfg.grad_clip)
    params, opt = gradient_step(tx, state.critic, state.critic_opt, grads)
    return params, opt, {"train/critic_loss": loss, "train/q_mean": jnp.mean(q)}


def _sampled_target(state: EDPState, batch, reward, key) -> jax.Array:
    """y = r + gamma (1 - d) min(Q1', Q2')(s', a'), a' ~ target policy (the configured sampler).
    Max-Q backup: min over critics of each critic's max over `max_q_samples` draws."""
    cfg = state.config
    critic = _nets(cfg, state.act_dim)[1]
    if cfg.max_q_backup:
        obs = jnp.broadcast_to(batch.next_obs, (cfg.max_q_samples,) + batch.next_obs.shape)
        a_next = sample_actions(state, state.policy_target, obs, key, cfg.sampling)
        v_next = critic(state.critic_target, obs, a_next).max(1).min(0)
    else:
        a_next = sample_actions(state, state.policy_target, batch.next_obs, key, cfg.sampling)
        v_next = critic(state.critic_target, batch.next_obs, a_next).min(0)
    # `terminal` only: a time-limit cut (`timeout`) still bootstraps.
    return reward + cfg.discount * (1.0 - batch.terminal) * v_next


def _expectile_step(state: EDPState, batch):
    """IQL's V: expectile regression on stop_grad(min(Q1', Q2')(s, a)) - V(s) (Eqn 22)."""
    cfg = state.config
    _, critic, value_net = _nets(cfg, state.act_dim)
    q_t = critic(state.critic_target, batch.obs, batch.action).min(0)

    def loss_fn(p):
        u = q_t - value_net.apply(p, batch.obs)[..., 0]
        w = jnp.where(u < 0, 1.0 - cfg.iql_expectile, cfg.iql_expectile)  # |tau - 1(u < 0)|
        return jnp.mean(w * jnp.square(u))

    loss, grads = jax.value_and_grad(loss_fn)(state.value)
    tx = make_optimizer(cfg.lr, cfg.grad_clip)
    params, opt = gradient_step(tx, state.value, state.value_opt, grads)
    return params, opt, q_t, {"train/value_loss": loss}


# ---------------------------------------------------------------- the update


def update(state: EDPState, batch: Transitions, key: jax.Array, eta: jax.Array | None = None):
    """One EDP training step (Alg. 1). TD3 / CRR: critics, then policy (with the new critics).
    IQL: V, then policy, then Q (the authors' code; A.3: the updated V trains both Qs). Then
    the Polyak targets.

    `eta`: the loss weight as a traced value instead of the config's constant, so that runs
    differing only in it (EDP-TD3 and diffusion BC, eta = 0) are one program's runs
    (`mjx_edp.experiments.group`). The improvement term is then computed for every run, and eta = 0
    adds exactly zero times it: the same update as the config's eta = 0, which skips it."""
    cfg = state.config
    k_target, k_policy = jax.random.split(key)
    reward = transform_reward(batch.reward, cfg.reward_transform)
    if cfg.algo == "iql":
        value_net = _nets(cfg, state.act_dim)[2]
        value, value_opt, q_t, m_v = _expectile_step(state, batch)
        v_s = value_net.apply(value, batch.obs)[..., 0]
        weight = jnp.minimum(cfg.iql_weight_max, jnp.exp(cfg.iql_beta * (q_t - v_s)))
        policy, policy_opt, m_pi = _policy_step(state, batch, k_policy, state.critic, weight, eta)
        v_next = value_net.apply(value, batch.next_obs)[..., 0]
        y = reward + cfg.discount * (1.0 - batch.terminal) * v_next  # no sampling: cheapest
        critic, critic_opt, m_q = _critic_step(state, batch, y)
        state = state.replace(value=value, value_opt=value_opt)
        metrics = {**m_v, **m_pi, **m_q, "train/weight_mean": jnp.mean(weight)}
    else:
        y = _sampled_target(state, batch, reward, k_target)
        critic, critic_opt, m_q = _critic_step(state, batch, y)
        policy, policy_opt, m_pi = _policy_step(state, batch, k_policy, critic, eta=eta)
        metrics = {**m_q, **m_pi}
    step = state.step + 1
    # Target policy: frozen at its initial weights until `policy_target_start`, then a Polyak
    # step every `policy_target_every` updates (Diffusion-QL's EMA schedule).
    do_policy = (step >= cfg.policy_target_start) & (step % cfg.policy_target_every == 0)
    state = state.replace(
        policy=policy,
        policy_opt=policy_opt,
        critic=critic,
        critic_opt=critic_opt,
        critic_target=polyak(state.critic_target, critic, cfg.critic_tau),
        policy_target=polyak_if(do_policy, state.policy_target, policy, cfg.policy_tau),
        step=step,
    )
    metrics["train/target_mean"] = jnp.mean(y)
    return state, metrics


# ---------------------------------------------------------------- agents

# The three improvement terms, and diffusion BC (eta = 0): one update, so runs of EDP-TD3 and
# diffusion BC can share a program with eta traced per run.
_EDP = dict(
    init=init,
    update=update,
    act=act,
    config_class=EDPConfig,
    eval_sampling=EVAL_SAMPLING,
    traced_eta=True,
    eta_metrics=IMPROVEMENT_METRICS,
)
register("edp_td3", presets=per_family(edp_preset, "td3"), **_EDP)
register("edp_crr", presets=per_family(edp_preset, "crr"), **_EDP)
register("edp_iql", presets=per_family(edp_preset, "iql"), **_EDP)
register("diffusion_bc", presets=per_family(diffusion_bc_preset), **_EDP)
