"""TD3+BC (Fujimoto & Gu 2021; appendix A.1, Eqns 14-16), the feed-forward baseline of Table 6.

Actor loss `-lambda Q1(s, pi(s)) + (pi(s) - a)^2` with `lambda = alpha / mean|Q1|` (alpha = 2.5),
TD target with target-policy smoothing (noise 0.2 clipped at 0.5), actor and targets updated every
`policy_delay` = 2 steps, observations normalised by the dataset mean / std kept in the state.

Same interface as `edp`: init / update / act over a `TD3BCState` pytree; `with_obs_stats`
stores the normaliser (`obs_stats(data)` computes it), which its registration at the end hands
to the training code (`spec.AgentSpec.with_obs_stats`).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from mjx_edp.agents.config import TD3BCConfig, td3bc_preset
from mjx_edp.agents.spec import per_family, register
from mjx_edp.agents.updates import gradient_step, make_optimizer, polyak, transform_reward
from mjx_edp.data.dataset import Transitions
from mjx_edp.diffusion import samplers
from mjx_edp.diffusion.networks import Actor, Critic


@struct.dataclass
class TD3BCState:
    actor: Any
    actor_target: Any
    critic: Any  # Q1, Q2 stacked
    critic_target: Any
    actor_opt: Any
    critic_opt: Any
    step: jax.Array
    obs_mean: jax.Array
    obs_std: jax.Array
    config: TD3BCConfig = struct.field(pytree_node=False)
    act_dim: int = struct.field(pytree_node=False)


def _nets(cfg: TD3BCConfig, act_dim: int):
    return Actor(act_dim, cfg.hidden), Critic(cfg.hidden)


def init(key: jax.Array, obs_dim: int, act_dim: int, config: TD3BCConfig) -> TD3BCState:
    actor, critic = _nets(config, act_dim)
    k_pi, k_q = jax.random.split(key)
    obs, act = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
    pi, q = actor.init(k_pi, obs), critic.init(k_q, obs, act)
    tx = make_optimizer(config.lr, config.grad_clip)
    return TD3BCState(
        actor=pi,
        actor_target=pi,
        critic=q,
        critic_target=q,
        actor_opt=tx.init(pi),
        critic_opt=tx.init(q),
        step=jnp.zeros((), jnp.int32),
        obs_mean=jnp.zeros((obs_dim,)),
        obs_std=jnp.ones((obs_dim,)),
        config=config,
        act_dim=act_dim,
    )


def obs_stats(data: Transitions, eps: float = 1e-3) -> tuple[jax.Array, jax.Array]:
    """Dataset mean and std of the observations (TD3+BC's normaliser)."""
    return data.obs.mean(0), data.obs.std(0) + eps


def with_obs_stats(state: TD3BCState, mean: jax.Array, std: jax.Array) -> TD3BCState:
    if not state.config.normalize_obs:
        return state
    return state.replace(obs_mean=jnp.asarray(mean), obs_std=jnp.asarray(std))


def _norm(state: TD3BCState, obs: jax.Array) -> jax.Array:
    return (obs - state.obs_mean) / state.obs_std


def _smoothing_noise(cfg: TD3BCConfig, key: jax.Array, shape: tuple) -> jax.Array:
    """TD3's target-policy smoothing noise: clip(policy_noise * N(0, I), +-noise_clip)."""
    eps = jax.random.normal(key, shape)
    return jnp.clip(cfg.policy_noise * eps, -cfg.noise_clip, cfg.noise_clip)


def act(
    state: TD3BCState, obs: jax.Array, key: jax.Array = None, sampling_config=None
) -> jax.Array:
    """The deterministic policy pi(s); with `sampling_config.num_candidates` N > 1, EAS over
    Gaussian perturbations of it (the paper's Table 6 "TD3+EAS", appendix C.3).

    Candidates: pi(s) and N - 1 draws pi(s) + clip(policy_noise * eps, +-noise_clip), clipped to
    the action box; one is picked by Alg. 2 (`samplers.energy_based_selection`, p ∝ exp(min(Q1,
    Q2) / T)). Why this noise: it is TD3's target-policy smoothing noise, the neighbourhood of
    pi(s) the critics were trained on (Eqn 14), so Q ranks the candidates where it was fitted;
    keeping pi(s) itself among them lets EAS fall back to the plain policy. The paper does not
    say how its TD3 candidates were drawn: this is our choice. `sampling_config` None (what
    training-time evaluation passes for TD3+BC) or N = 1: pi(s), as before.
    """
    actor, critic = _nets(state.config, state.act_dim)
    obs_n = _norm(state, obs)
    a = actor.apply(state.actor, obs_n)
    n = 1 if sampling_config is None else sampling_config.num_candidates
    if n <= 1:
        return a
    cfg = state.config
    k_noise, k_select = jax.random.split(key)
    noise = _smoothing_noise(cfg, k_noise, (n - 1,) + a.shape)
    cands = jnp.concatenate([a[None], jnp.clip(a[None] + noise, -1.0, 1.0)])
    flat = cands.reshape(n, -1, state.act_dim)  # (N, rows, A), any leading obs axes as rows
    obs_flat = jnp.broadcast_to(obs_n.reshape(-1, obs_n.shape[-1]), flat.shape[:2] + obs.shape[-1:])
    q = critic(state.critic, obs_flat, flat).min(0)  # (N, rows)
    chosen = samplers.energy_based_selection(k_select, flat, q, sampling_config.eas_temperature)
    return chosen.reshape(a.shape)


def update(state: TD3BCState, batch: Transitions, key: jax.Array):
    cfg = state.config
    actor, critic = _nets(cfg, state.act_dim)
    tx = make_optimizer(cfg.lr, cfg.grad_clip)
    obs, next_obs = _norm(state, batch.obs), _norm(state, batch.next_obs)
    reward = transform_reward(batch.reward, cfg.reward_transform)

    # Critic: Eqn 14 with target-policy smoothing.
    noise = _smoothing_noise(cfg, key, batch.action.shape)
    a_next = jnp.clip(actor.apply(state.actor_target, next_obs) + noise, -1.0, 1.0)
    q_next = critic(state.critic_target, next_obs, a_next).min(0)
    y = reward + cfg.discount * (1.0 - batch.terminal) * q_next

    def critic_loss(p):
        q = critic(p, obs, batch.action)
        return jnp.sum(jnp.mean(jnp.square(q - y), -1)), q

    (q_loss, q), grads = jax.value_and_grad(critic_loss, has_aux=True)(state.critic)
    q_params, q_opt = gradient_step(tx, state.critic, state.critic_opt, grads)
    step = state.step + 1

    def actor_loss(p):
        pi = actor.apply(p, obs)
        q1 = critic.member(q_params, 0, obs, pi)  # TD3 uses Q1 only (Eqn 15)
        lam = cfg.alpha / jax.lax.stop_gradient(jnp.mean(jnp.abs(q1)))
        return -lam * jnp.mean(q1) + jnp.mean(jnp.square(pi - batch.action))  # Eqn 16

    def delayed(args):
        pi_params, pi_opt, pi_t, q_t = args
        loss, g = jax.value_and_grad(actor_loss)(pi_params)
        pi_params, pi_opt = gradient_step(tx, pi_params, pi_opt, g)
        pi_t, q_t = polyak(pi_t, pi_params, cfg.tau), polyak(q_t, q_params, cfg.tau)
        return pi_params, pi_opt, pi_t, q_t, loss

    def skip(args):
        return (*args, jnp.float32(0.0))

    # Policy delay: the actor and both targets move every `policy_delay` critic steps.
    updated = step % cfg.policy_delay == 0
    pi_params, pi_opt, pi_t, q_t, pi_loss = jax.lax.cond(
        updated,
        delayed,
        skip,
        (state.actor, state.actor_opt, state.actor_target, state.critic_target),
    )
    state = state.replace(
        actor=pi_params,
        actor_opt=pi_opt,
        actor_target=pi_t,
        critic=q_params,
        critic_opt=q_opt,
        critic_target=q_t,
        step=step,
    )
    metrics = {
        "train/critic_loss": q_loss,
        "train/q_mean": jnp.mean(q),
        # 0 on steps without an actor update: mean(actor_loss) / mean(actor_updated) is the average
        "train/actor_loss": pi_loss,
        "train/actor_updated": updated.astype(jnp.float32),
        "train/target_mean": jnp.mean(y),
    }
    return state, metrics


register(
    "td3bc",
    init=init,
    update=update,
    act=act,
    config_class=TD3BCConfig,
    presets=per_family(td3bc_preset),
    eval_sampling=None,  # a deterministic actor
    with_obs_stats=with_obs_stats,
)
