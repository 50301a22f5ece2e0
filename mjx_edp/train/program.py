"""The pure, compiled pieces of a run, PureJaxRL-style: `make_train(config, agent, ...)` returns
`init(key) -> TrainState` and `train_chunk(state, data) -> (state, metrics)`, with every seed
trained together under `vmap` and `chunk` updates fused in one `lax.scan` (batches sampled on
device, `agents.run_updates`). The Python loop (`loop.py`) only calls them. `state_sharding(mesh)` says
where a `TrainState` lives on several devices: seeds split, the rest on every device."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from mjx_edp import parallel
from mjx_edp.agents import td3bc
from mjx_edp.agents.registry import Agent
from mjx_edp.agents.updates import run_updates
from mjx_edp.data.dataset import Transitions
from mjx_edp.train.config import RunConfig


@struct.dataclass
class TrainState:
    agent: Any  # agent states stacked on a leading seed axis
    rng: jax.Array  # (num_seeds, 2) training keys, split every chunk
    step: jax.Array  # () int32: updates done
    obs_mean: jax.Array  # normalizer stats of the dataset (TD3+BC uses them)
    obs_std: jax.Array


def state_sharding(mesh: jax.sharding.Mesh) -> TrainState:
    """The shardings of a `TrainState` on `mesh` (`parallel.make_mesh(num_seeds)`): agent states
    and keys split on their seed axis, the step and the normalizer stats replicated."""
    by_seed, whole = parallel.sharded(mesh, parallel.SEEDS), parallel.replicated(mesh)
    return TrainState(by_seed, by_seed, whole, whole, whole)


def seed_keys(cfg: RunConfig) -> jax.Array:
    return jax.random.split(jax.random.PRNGKey(cfg.seed), cfg.num_seeds)


def eval_key(cfg: RunConfig, step: int) -> jax.Array:
    """Evaluation keys depend only on (seed, step): a resumed run evaluates as an unbroken one."""
    base = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 0x5EED)
    return jax.random.split(jax.random.fold_in(base, step), cfg.num_seeds)


def make_train(cfg: RunConfig, agent: Agent, obs_dim: int, act_dim: int):
    batch_size = agent.config.batch_size
    chunk = cfg.train.chunk

    def init(key: jax.Array, obs_mean: jax.Array, obs_std: jax.Array) -> TrainState:
        keys = jax.random.split(key, cfg.num_seeds)

        def one(k):
            k_init, k_train = jax.random.split(k)
            state = agent.init(k_init, obs_dim, act_dim)
            if isinstance(state, td3bc.TD3BCState):
                state = td3bc.with_obs_stats(state, obs_mean, obs_std)
            return state, k_train

        states, rngs = jax.vmap(one)(keys)
        return TrainState(states, rngs, jnp.zeros((), jnp.int32), obs_mean, obs_std)

    def train_chunk(ts: TrainState, data: Transitions):
        def one(state, key):
            key, k_chunk = jax.random.split(key)
            state, metrics = run_updates(agent.update, state, data, k_chunk, chunk, batch_size)
            return state, key, jax.tree.map(lambda m: m.mean(0), metrics)

        states, rngs, metrics = jax.vmap(one)(ts.agent, ts.rng)
        finite = jnp.all(jnp.stack([jnp.isfinite(m).all() for m in jax.tree.leaves(metrics)]))
        metrics = dict(metrics, finite=finite)
        return ts.replace(agent=states, rng=rngs, step=ts.step + chunk), metrics

    return init, train_chunk
