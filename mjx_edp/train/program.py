"""The pure, compiled pieces of a run, PureJaxRL-style: `make_train(config, agent, ...)` returns
`init(key) -> TrainState` and `train_chunk(state, data) -> (state, metrics)`, with every seed
trained together under `vmap` and `chunk` updates fused in one `lax.scan` (batches sampled on
device). The Python loop (`loop.py`) only calls them. The state itself, its initialisation and
its placement on several devices are the run layer's (`mjx_edp/run/state.py`).

`make_run_fns` holds what one seed does (init, one chunk, batches from `sample(data, key,
batch_size)`); `make_train` vmaps it over the seeds of one dataset (`experiments.group` over the
seeds of several datasets at once, on one flat run axis, so each run's ops keep the shapes of its
solo run). `Solo` tells the loop where one run's state, data and results lie in its program."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp

from mjx_edp.agents.registry import Agent
from mjx_edp.agents.updates import run_updates
from mjx_edp.data import dataset as ds
from mjx_edp.data.dataset import sample_batch
from mjx_edp.run.config import RunConfig
from mjx_edp.run.state import TrainState, eval_key, make_init, make_init_one


def make_run_fns(cfg: RunConfig, agent: Agent, obs_dim: int, act_dim: int, sample: Callable):
    """One seed's `init_one(key, obs_mean, obs_std) -> (agent state, key)` (the stats stored where
    the agent's spec has `with_obs_stats`) and `chunk_one(state, key, data[, eta]) -> (state, key,
    metrics)` (`train.chunk` updates, metrics averaged over them), batches drawn by
    `sample(data, key, batch_size)`; `eta`: the run's traced loss weight (a spec with
    `traced_eta`), for a program whose runs differ in it."""
    batch_size = agent.config.batch_size
    init_one = make_init_one(agent, obs_dim, act_dim)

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
    _, chunk_one = make_run_fns(cfg, agent, obs_dim, act_dim, sample_batch)
    init = make_init(cfg, agent, obs_dim, act_dim)

    def train_chunk(ts: TrainState, data):
        states, rngs, metrics = jax.vmap(chunk_one, in_axes=(0, 0, None))(ts.agent, ts.rng, data)
        return after_chunk(ts, states, rngs, metrics, cfg.train.chunk)

    return init, train_chunk


@dataclasses.dataclass(frozen=True)
class Solo:
    """The layout of a solo run's program, which the loop (`loop.train_program`) asks where a
    run's part of the program lies: here the run is the whole program. Several runs in one
    program lay it out otherwise (`experiments.group.Group`, the same methods): member `d`'s
    state, results and metrics, and the program's data, init arguments and evaluation keys."""

    cfgs: tuple[RunConfig]  # the one member

    def __post_init__(self):
        if len(self.cfgs) != 1:
            raise ValueError(f"a solo program has one run, got {len(self.cfgs)}")

    @property
    def runs(self) -> int:
        """Training runs (seeds) in the program."""
        return self.cfgs[0].num_seeds

    def make_train(self, agent: Agent, obs_dim: int, act_dim: int):
        return make_train(self.cfgs[0], agent, obs_dim, act_dim)

    def init_args(self, stats) -> tuple:
        (mean, std), cfg = stats[0], self.cfgs[0]
        return jax.random.PRNGKey(cfg.seed), jnp.asarray(mean), jnp.asarray(std)

    def data(self, datasets, sharding):
        return ds.to_device(datasets[0], sharding)

    def eval_keys(self, step: int) -> jax.Array:
        return eval_key(self.cfgs[0], step)

    def member_state(self, ts: TrainState, d: int) -> TrainState:
        return ts

    def stack_states(self, states: list[TrainState]) -> TrainState:
        return states[0]

    def member_result(self, result: dict, d: int) -> dict:
        return result

    def member_metrics(self, metrics: dict, d: int) -> dict:
        return metrics
