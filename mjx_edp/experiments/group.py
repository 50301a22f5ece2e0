"""Several runs in one compiled program (a whole row of a results table at once): the datasets of
one env, trained with one algorithm and one configuration. `train_group(cfgs)` trains them with
the training loop (`mjx_edp.train.loop.train_program`) over a `Group` layout, where a solo run
has the loop's `Solo`: the trainer itself knows one run's program only. Each dataset's run is a
*member* of the group; its seeds and those of the other members lie on one flat run axis (members x seeds,
member-major) that the program `vmap`s over, as a solo run's program does over its seeds; the
devices split that axis.

A run of a group is its solo run to float32 rounding, not bit for bit: its ops are the same, but
XLA:CPU orders some batch reductions (the bias gradients, sums over the batch rows) by the size of
the run axis, as it does for a solo run with more seeds (seed 0 of 4 seeds vs of 2 seeds differs
in the last bits too). `tests/test_train_group.py` checks allclose (as for 1 vs N devices).

- Data: the members' datasets end to end in one on-device `Transitions` (no padding to the largest),
  each run with its dataset's first row and size (`DatasetRows`). `sample_rows` draws
  `randint(0, size)` as `sample_batch` does over a whole dataset and shifts it to those rows, so
  with the same keys a run trains on the batches of its solo run.
- State: a `TrainState` whose agent states and keys carry the run axis, normalizer stats one row
  per member (each dataset's own: TD3+BC normalizes), and one shared step. `Group.member_state(ts,
  d)` is member d's part in the layout of a solo run's state: what its own checkpoints hold, so a
  member can resume alone, and members' checkpoints stack back into a group (`Group.stack_states`).
- Evaluation: one env for all members, so all runs are the policy axis of one compiled evaluation.
- Algorithms of one update ("several algorithms of one shape"): EDP-TD3 and diffusion BC are
  `edp.update` with other loss weights (eta 1 / 0, Table 3), so they share a program, eta a
  per-run traced value (`Group.etas`; `agent_identity` leaves it out where the agent's spec has
  `traced_eta`). A diffusion BC run then computes the improvement term it multiplies by zero
  (its solo program skips it), and logs what its solo run logs (`member_metrics` drops the spec's
  `eta_metrics`). EDP-CRR / IQL are other computations (CRR's sampled baseline, IQL's V):
  separate programs.

`layout(cfgs)` of one member is `Solo`: a group of one is a solo run, `program.make_train`'s
program as it is.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjx_edp.agents.registry import Agent, agent_spec
from mjx_edp.data.dataset import Transitions
from mjx_edp.run.config import ConfigError, RunConfig
from mjx_edp.run.rundir import _diff
from mjx_edp.run.setup import agent_identity, build_agent
from mjx_edp.run.state import TrainState, eval_key
from mjx_edp.train import loop
from mjx_edp.train.program import Solo, after_chunk, make_run_fns


@struct.dataclass
class DatasetRows:
    """One member's dataset inside the group's: `rows[start:start + size]`."""

    rows: Transitions  # every member's dataset, end to end (shared by the runs, not vmapped)
    start: jax.Array  # int32: () for one run, (runs,) for the program
    size: jax.Array


DATA_AXES = DatasetRows(rows=None, start=0, size=0)


def sample_rows(data: DatasetRows, key: jax.Array, batch_size: int) -> Transitions:
    """`sample_batch` over the member's own rows: the same integer draw, shifted by `start`."""
    idx = data.start + jax.random.randint(key, (batch_size,), 0, data.size)
    return jax.tree.map(lambda x: jnp.take(x, idx, axis=0), data.rows)


def concat_datasets(datasets: list[Transitions], seeds: int = 1) -> DatasetRows:
    """Numpy datasets end to end, with each one's first row and size repeated for its `seeds`."""
    sizes = np.array([int(d.obs.shape[0]) for d in datasets], np.int64)
    if sizes.sum() >= 2**31:  # indices are int32
        raise ConfigError(f"datasets of {sizes.sum()} rows together: too many for one program")
    rows = jax.tree.map(
        lambda *x: np.concatenate([np.asarray(a, np.float32) for a in x]), *datasets
    )
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    per_run = lambda x: np.repeat(x, seeds).astype(np.int32)  # noqa: E731
    return DatasetRows(rows, per_run(starts), per_run(sizes))


def make_group_train(
    cfg: RunConfig, agent: Agent, obs_dim: int, act_dim: int, etas: np.ndarray | None = None
):
    """`make_train` for several members: `init(keys, means, stds)` with one key and normalizer
    row per member (each member's seeds split from its key as a solo run's are), and
    `train_chunk(state, rows)` over every run at once; `etas` (runs,): each run's loss weight,
    traced (the `eta` of an update whose spec has `traced_eta`), or None for the config's."""
    init_one, chunk_one = make_run_fns(cfg, agent, obs_dim, act_dim, sample_rows)
    seeds = cfg.num_seeds

    def init(keys: jax.Array, obs_mean: jax.Array, obs_std: jax.Array) -> TrainState:
        run_keys = jax.vmap(lambda k: jax.random.split(k, seeds))(keys).reshape(-1, 2)
        per_run = lambda x: jnp.repeat(x, seeds, axis=0)  # noqa: E731
        states, rngs = jax.vmap(init_one)(run_keys, per_run(obs_mean), per_run(obs_std))
        return TrainState(states, rngs, jnp.zeros((), jnp.int32), obs_mean, obs_std)

    def train_chunk(ts: TrainState, data: DatasetRows):
        eta = None if etas is None else jnp.asarray(etas, jnp.float32)  # None: no leaves to map
        states, rngs, metrics = jax.vmap(chunk_one, in_axes=(0, 0, DATA_AXES, 0))(
            ts.agent, ts.rng, data, eta
        )
        return after_chunk(ts, states, rngs, metrics, cfg.train.chunk)

    return init, train_chunk


def program_identity(cfg: RunConfig) -> dict:
    """What members must share to be one program: all but the dataset, the seed, where the run lives
    and how it is shown; the maze (ant-maze datasets of two mazes are two envs); and of the
    algorithm, what `agent_identity` keeps."""
    d = cfg.to_dict()
    for key in ("dataset", "dataset_path", "seed", "run_dir", "runs_root", "name", "progress"):
        d.pop(key)
    d["maze"] = cfg.maze
    d["algo"] = agent_identity(cfg)
    return d


def check_group(cfgs: list[RunConfig]) -> None:
    first = program_identity(cfgs[0])
    for c in cfgs[1:]:
        diff = _diff(first, program_identity(c))
        if diff:
            raise ConfigError(
                f"dataset {c.dataset} cannot share one program with {cfgs[0].dataset}: "
                f"{'; '.join(diff[:4])}"
            )


def train_group(
    cfgs: list[RunConfig], *, on_chunk: Callable[[int], None] | None = None
) -> list[Path]:
    """Train several runs (a group's members) in one compiled program, each in its own run
    directory as `train` writes it; returns the run directories. The members must differ only in
    dataset, seed and run directory (`program_identity`: one env, update and configuration; EDP's
    loss weight eta may differ, a traced per-run value: EDP-TD3 with diffusion BC). They start
    together, or resume together from one step: if their last checkpoints differ, this refuses
    (`ConfigError`); run them apart (each resumes alone), or in groups of one step."""
    return loop.train_program(cfgs, layout, on_chunk=on_chunk)


def layout(cfgs: tuple[RunConfig, ...]):
    """The program layout of resolved members: `Solo` for one, else a checked `Group`."""
    if len(cfgs) == 1:
        return Solo(cfgs)
    check_group(list(cfgs))
    return Group(cfgs)


@dataclasses.dataclass(frozen=True)
class Group:
    """Where each member's part of the program's state, data, metrics and evaluation lies (the
    layout protocol of `train.program.Solo`, for two or more members)."""

    cfgs: tuple[RunConfig, ...]

    @property
    def runs(self) -> int:
        """Training runs (members x seeds) in the program."""
        return len(self.cfgs) * self.cfgs[0].num_seeds

    @functools.cached_property
    def member_etas(self) -> tuple[float, ...] | None:
        """Each member's loss weight eta where the members' differ (EDP-TD3 with diffusion BC), else
        None: the program has the config's eta as a constant."""
        agents = [build_agent(c) for c in self.cfgs]
        etas = tuple(float(a.config.eta) if agent_spec(a.name).traced_eta else None for a in agents)
        return etas if len(set(etas)) > 1 else None

    @property
    def etas(self) -> np.ndarray | None:
        """`member_etas` per run (member-major, as the run axis)."""
        if self.member_etas is None:
            return None
        return np.repeat(np.asarray(self.member_etas, np.float32), self.cfgs[0].num_seeds)

    def make_train(self, agent: Agent, obs_dim: int, act_dim: int):
        return make_group_train(self.cfgs[0], agent, obs_dim, act_dim, self.etas)

    def init_args(self, stats: list[tuple[np.ndarray, np.ndarray]]) -> tuple:
        return (
            jnp.stack([jax.random.PRNGKey(c.seed) for c in self.cfgs]),
            jnp.asarray(np.stack([m for m, _ in stats])),
            jnp.asarray(np.stack([s for _, s in stats])),
        )

    def data(self, datasets: list[Transitions], sharding) -> Any:
        return jax.device_put(concat_datasets(datasets, self.cfgs[0].num_seeds), sharding)

    def eval_keys(self, step: int) -> jax.Array:
        return jnp.concatenate([eval_key(c, step) for c in self.cfgs])

    def _runs_of(self, d: int) -> slice:
        seeds = self.cfgs[0].num_seeds
        return slice(d * seeds, (d + 1) * seeds)

    def member_state(self, ts: TrainState, d: int) -> TrainState:
        runs = self._runs_of(d)
        return ts.replace(
            agent=jax.tree.map(lambda x: x[runs], ts.agent),
            rng=ts.rng[runs],
            obs_mean=ts.obs_mean[d],
            obs_std=ts.obs_std[d],
        )

    def stack_states(self, states: list[TrainState]) -> TrainState:
        return states[0].replace(
            agent=jax.tree.map(lambda *x: jnp.concatenate(x), *(s.agent for s in states)),
            rng=jnp.concatenate([s.rng for s in states]),
            obs_mean=jnp.stack([s.obs_mean for s in states]),
            obs_std=jnp.stack([s.obs_std for s in states]),
        )

    def member_result(self, result: dict, d: int) -> dict:
        """Member d's (seeds, episodes) evaluation arrays out of the program's (runs, episodes)."""
        return {k: np.asarray(v)[self._runs_of(d)] for k, v in result.items()}

    def member_metrics(self, metrics: dict, d: int) -> dict:
        """Member d's training metrics, as its solo run logs them (diffusion BC: no improvement
        term's)."""
        zero_eta = self.member_etas and self.member_etas[d] == 0.0
        skip = agent_spec(self.cfgs[d].algo.name).eta_metrics if zero_eta else ()
        return {k: np.asarray(v)[self._runs_of(d)] for k, v in metrics.items() if k not in skip}
