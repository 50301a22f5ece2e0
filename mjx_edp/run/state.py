"""What a run's checkpoints hold: the `TrainState` of all its seeds, how it is initialised, where it
lives on several devices, and the evaluation keys of a step. Training (`train/program.py`) steps
it; checkpoint loading and evaluation only need its shapes, so they never import the trainer."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from mjx_edp import parallel
from mjx_edp.agents.registry import Agent, agent_spec
from mjx_edp.run.config import RunConfig


@struct.dataclass
class TrainState:
    agent: Any  # agent states stacked on a leading seed (run) axis
    rng: jax.Array  # (num_seeds, 2) training keys, split every chunk
    step: jax.Array  # () int32: updates done
    obs_mean: jax.Array  # normalizer stats of the dataset (`AgentSpec.with_obs_stats`: TD3+BC's)
    obs_std: jax.Array


def state_sharding(mesh: jax.sharding.Mesh) -> TrainState:
    """The shardings of a `TrainState` on `mesh` (`parallel.make_mesh(num_seeds)`): agent states
    and keys split on their seed axis, the step and the normalizer stats replicated."""
    by_seed, whole = parallel.sharded(mesh, parallel.SEEDS), parallel.replicated(mesh)
    return TrainState(by_seed, by_seed, whole, whole, whole)


def eval_key(cfg: RunConfig, step: int) -> jax.Array:
    """Evaluation keys depend only on (seed, step): a resumed run evaluates as an unbroken one."""
    base = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 0x5EED)
    return jax.random.split(jax.random.fold_in(base, step), cfg.num_seeds)


def make_init_one(agent: Agent, obs_dim: int, act_dim: int):
    """One seed's `init_one(key, obs_mean, obs_std) -> (agent state, training key)`, the stats
    stored where the agent's spec has `with_obs_stats`."""
    with_obs_stats = agent_spec(agent.name).with_obs_stats

    def init_one(k, obs_mean, obs_std):
        k_init, k_train = jax.random.split(k)
        state = agent.init(k_init, obs_dim, act_dim)
        if with_obs_stats is not None:
            state = with_obs_stats(state, obs_mean, obs_std)
        return state, k_train

    return init_one


def make_init(cfg: RunConfig, agent: Agent, obs_dim: int, act_dim: int):
    """`init(key, obs_mean, obs_std) -> TrainState` of a solo run: its seeds under `vmap`."""
    init_one = make_init_one(agent, obs_dim, act_dim)

    def init(key: jax.Array, obs_mean: jax.Array, obs_std: jax.Array) -> TrainState:
        keys = jax.random.split(key, cfg.num_seeds)
        states, rngs = jax.vmap(init_one, in_axes=(0, None, None))(keys, obs_mean, obs_std)
        return TrainState(states, rngs, jnp.zeros((), jnp.int32), obs_mean, obs_std)

    return init


def abstract_state(cfg: RunConfig, agent: Agent, obs_dim: int, act_dim: int) -> TrainState:
    """The shapes and dtypes of a solo run's `TrainState` (a checkpoint's restore target)."""
    return jax.eval_shape(
        make_init(cfg, agent, obs_dim, act_dim),
        jax.random.PRNGKey(0),
        jnp.zeros((obs_dim,), jnp.float32),
        jnp.ones((obs_dim,), jnp.float32),
    )
