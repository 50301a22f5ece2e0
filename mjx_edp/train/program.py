"""The pure, compiled pieces of a run, PureJaxRL-style: `make_train(config, agent, ...)` returns
`init(key) -> TrainState` and `train_chunk(state, data) -> (state, metrics)`, with every seed
trained together under `vmap` and `chunk` updates fused in one `lax.scan` (batches sampled on
device). The Python loop (`loop.py`) only calls them. `state_sharding(mesh)` says where a
`TrainState` lives on several devices: seeds split, the rest on every device.

`make_run_fns` holds what one seed does (init, one chunk, batches from `sample(data, key,
batch_size)`); `make_train` vmaps it over the seeds of one dataset, `group.make_group_train`
over the seeds of several datasets at once (one flat run axis, so each run's ops keep the shapes
of its solo run)."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from mjx_edp import parallel
from mjx_edp.agents.registry import Agent, agent_spec
from mjx_edp.agents.updates import run_updates
from mjx_edp.data.dataset import sample_batch
from mjx_edp.train.config import RunConfig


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


def seed_keys(cfg: RunConfig) -> jax.Array:
    return jax.random.split(jax.random.PRNGKey(cfg.seed), cfg.num_seeds)


def eval_key(cfg: RunConfig, step: int) -> jax.Array:
    """Evaluation keys depend only on (seed, step): a resumed run evaluates as an unbroken one."""
    base = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 0x5EED)
    return jax.random.split(jax.random.fold_in(base, step), cfg.num_seeds)


def make_run_fns(cfg: RunConfig, agent: Agent, obs_dim: int, act_dim: int, sample: Callable):
    """One seed's `init_one(key, obs_mean, obs_std) -> (agent state, key)` (the stats stored where
    the agent's spec has `with_obs_stats`) and `chunk_one(state, key, data[, eta]) -> (state, key,
    metrics)` (`train.chunk` updates, metrics averaged over them), batches drawn by
    `sample(data, key, batch_size)`; `eta`: the run's traced loss weight (a spec with
    `traced_eta`), for a program whose runs differ in it."""
    batch_size = agent.config.batch_size
    with_obs_stats = agent_spec(agent.name).with_obs_stats

    def init_one(k, obs_mean, obs_std):
        k_init, k_train = jax.random.split(k)
        state = agent.init(k_init, obs_dim, act_dim)
        if with_obs_stats is not None:
            state = with_obs_stats(state, obs_mean, obs_std)
        return state, k_train

    def chunk_one(state, key, data, eta=None):
        key, k_chunk = jax.random.split(key)
        update = agent.update if eta is None else functools.partial(agent.update, eta=eta)
        state, metrics = run_updates(
            update, state, data, k_chunk, cfg.train.chunk, batch_size, sample
        )
        return state, key, jax.tree.map(lambda m: m.mean(0), metrics)

    return init_one, chunk_one


def after_chunk(ts: TrainState, states, rngs, metrics: dict, chunk: int):
    """The state after a chunk, and its metrics with `finite`: no seed's loss was NaN/inf."""
    finite = jnp.all(jnp.stack([jnp.isfinite(m).all() for m in jax.tree.leaves(metrics)]))
    metrics = dict(metrics, finite=finite)
    return ts.replace(agent=states, rng=rngs, step=ts.step + chunk), metrics


def make_train(cfg: RunConfig, agent: Agent, obs_dim: int, act_dim: int):
    init_one, chunk_one = make_run_fns(cfg, agent, obs_dim, act_dim, sample_batch)

    def init(key: jax.Array, obs_mean: jax.Array, obs_std: jax.Array) -> TrainState:
        keys = jax.random.split(key, cfg.num_seeds)
        states, rngs = jax.vmap(init_one, in_axes=(0, None, None))(keys, obs_mean, obs_std)
        return TrainState(states, rngs, jnp.zeros((), jnp.int32), obs_mean, obs_std)

    def train_chunk(ts: TrainState, data):
        states, rngs, metrics = jax.vmap(chunk_one, in_axes=(0, 0, None))(ts.agent, ts.rng, data)
        return after_chunk(ts, states, rngs, metrics, cfg.train.chunk)

    return init, train_chunk
