"""Checkpoints: orbax's `CheckpointManager` under `RUN_DIR/checkpoints/<step>/`, each holding the
full `TrainState` (every network's params, optimiser states, step, RNG keys, normalizer stats) and a
JSON item with the resolved config, the env's shapes and the evaluation history (so OMS and RAT
continue across a resume). `load_policy(path)` is the one way to get a policy
back. `write_evaluation_copy` writes checkpoints that hold only what `act` reads (a fraction of the
size, for moving checkpoints to another machine to evaluate them); training refuses to resume from
them. Orbax writes each step to a temporary directory and renames it when complete, so a run
killed mid-save leaves the previous checkpoint intact.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp

from mjx_edp.agents.registry import Agent
from mjx_edp.diffusion.samplers import SamplingConfig
from mjx_edp.run.config import RunConfig
from mjx_edp.run.setup import RunSpec
from mjx_edp.run.state import TrainState, abstract_state

CONFIG_FILE = "config.json"
# Meta key of a checkpoint written by `write_evaluation_copy`: its optimiser states and target
# networks are zeros, so it evaluates as the original but cannot continue training.
EVALUATION_ONLY = "evaluation_only"


class CheckpointError(Exception):
    """Missing or unreadable checkpoint; the CLIs print it as one line and exit non-zero."""


def checkpoint_dir(run_dir: str | os.PathLike) -> Path:
    return Path(run_dir).resolve() / "checkpoints"


class Checkpointer:
    def __init__(self, run_dir: str | os.PathLike, keep: int | None = None, read_only=False):
        self.directory = checkpoint_dir(run_dir)
        options = ocp.CheckpointManagerOptions(
            max_to_keep=keep,
            create=not read_only,
            read_only=read_only,
            cleanup_tmp_directories=not read_only,  # leftovers of a save cut by a kill
            enable_async_checkpointing=False,
        )
        self._mngr = ocp.CheckpointManager(self.directory, options=options)

    def steps(self) -> list[int]:
        return sorted(self._mngr.all_steps())

    def latest_step(self) -> int | None:
        return self._mngr.latest_step()

    def save(self, step: int, state: TrainState, meta: dict[str, Any]) -> None:
        args = ocp.args.Composite(state=ocp.args.StandardSave(state), meta=ocp.args.JsonSave(meta))
        self._mngr.save(step, args=args, force=True)
        self._mngr.wait_until_finished()

    def read_meta(self, step: int) -> dict[str, Any]:
        try:
            out = self._mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))
        except Exception as e:  # orbax raises many types for a damaged directory
            raise CheckpointError(
                f"{self.directory / str(step)}: cannot read metadata ({e})"
            ) from None
        return out["meta"]

    def restore(self, step: int, target: TrainState) -> tuple[TrainState, dict[str, Any]]:
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, target)
        args = ocp.args.Composite(
            state=ocp.args.StandardRestore(abstract), meta=ocp.args.JsonRestore()
        )
        try:
            out = self._mngr.restore(step, args=args)
        except Exception as e:
            raise CheckpointError(
                f"{self.directory / str(step)}: checkpoint is damaged or does not fit this "
                f"config ({type(e).__name__}: {str(e).splitlines()[0][:300]})"
            ) from None
        return out["state"], out["meta"]

    def close(self) -> None:
        self._mngr.close()


def saved_steps(run_dir: str | os.PathLike) -> list[int]:
    """The run's complete checkpoint steps, ascending, read without creating anything."""
    if not checkpoint_dir(run_dir).is_dir():
        return []
    mngr = Checkpointer(run_dir, read_only=True)
    try:
        return mngr.steps()
    finally:
        mngr.close()


def latest_step(run_dir: str | os.PathLike) -> int | None:
    """The run's latest complete checkpoint step (None: none)."""
    steps = saved_steps(run_dir)
    return steps[-1] if steps else None


@dataclasses.dataclass
class Policy:
    """A trained policy: `act(obs, key, seed=0)` for one seed's agent, or the stacked states."""

    config: RunConfig
    agent: Agent
    state: TrainState  # agent states stacked over seeds
    step: int
    sampling: SamplingConfig | None
    obs_dim: int
    act_dim: int
    meta: dict[str, Any]
    path: Path

    def seed_state(self, seed: int = 0):
        return jax.tree.map(lambda x: x[seed], self.state.agent)

    def act(self, obs: jax.Array, key: jax.Array, seed: int = 0) -> jax.Array:
        return self.agent.act(self.seed_state(seed), obs, key, self.sampling)


def resolve_checkpoint(path: str | os.PathLike) -> tuple[Path, int | None]:
    """A run directory (-> its latest checkpoint) or `RUN/checkpoints/<step>` -> (run dir, step)."""
    p = Path(path).resolve()
    if not p.exists():
        raise CheckpointError(f"{path}: no such run directory or checkpoint")
    if p.parent.name == "checkpoints" and p.name.isdigit():
        return p.parent.parent, int(p.name)
    if p.name == "checkpoints":
        return p.parent, None
    return p, None


def read_run_config(run_dir: Path) -> RunConfig:
    f = Path(run_dir) / CONFIG_FILE
    if not f.is_file():
        raise CheckpointError(f"{run_dir}: not a run directory (no {CONFIG_FILE})")
    try:
        return RunConfig.from_stored(json.loads(f.read_text())["config"])
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"{f}: unreadable run config ({e})") from None


def load_policy(path: str | os.PathLike, step: int | None = None) -> Policy:
    """The policy of a run directory (its latest checkpoint, or `step`) or of one checkpoint dir."""
    run_dir, ckpt_step = resolve_checkpoint(path)
    step = step if step is not None else ckpt_step
    cfg = read_run_config(run_dir)
    if not checkpoint_dir(run_dir).is_dir():
        raise CheckpointError(f"{run_dir}: has no checkpoints/")
    ckpt = Checkpointer(run_dir, read_only=True)
    steps = ckpt.steps()
    if not steps:
        raise CheckpointError(f"{run_dir}: has no complete checkpoint")
    step = steps[-1] if step is None else step
    if step not in steps:
        raise CheckpointError(f"{run_dir}: no checkpoint at step {step}; have {steps}")
    meta = ckpt.read_meta(step)
    obs_dim, act_dim = int(meta["obs_dim"]), int(meta["act_dim"])
    spec = RunSpec(cfg)
    state, meta = ckpt.restore(step, abstract_state(cfg, spec.agent, obs_dim, act_dim))
    ckpt.close()
    return Policy(cfg, spec.agent, state, step, spec.sampling, obs_dim, act_dim, meta, run_dir)


def leaves_read_by_act(spec: RunSpec, agent_state: Any, obs_dim: int) -> list[bool]:
    """For each leaf of one seed's agent state (`jax.tree.leaves` order): does `act` read it,
    with the run's sampler or with EAS (TD3+BC's EAS reads its critic, its plain actor does not)?
    Read off the traced program: a leaf no equation takes is not read."""
    base = spec.sampling or SamplingConfig()
    configs = [spec.sampling, dataclasses.replace(base, num_candidates=max(2, base.num_candidates))]
    obs, key = jax.ShapeDtypeStruct((1, obs_dim), "float32"), jax.random.PRNGKey(0)
    read = [False] * len(jax.tree.leaves(agent_state))
    for sampling in configs:
        jaxpr = jax.make_jaxpr(lambda s, o, c=sampling: spec.agent.act(s, o, key, c))(
            agent_state, obs
        ).jaxpr
        used = {id(v) for eqn in jaxpr.eqns for v in eqn.invars}
        used |= {id(v) for v in jaxpr.outvars}
        for i, v in enumerate(jaxpr.invars[: len(read)]):
            read[i] = read[i] or id(v) in used
    return read


def write_evaluation_copy(run_dir: str | os.PathLike, steps: list[int], dest: str | Path) -> Path:
    """A copy of the run directory at `dest/<run name>` with its checkpoints at `steps`, in which
    every agent-state array `act` does not read (optimiser states, target networks) is zeros:
    `mjx_edp.eval` and the experiment runner's evaluation cells score it as the original, and it
    compresses to what the policy and critic weigh (a 3-seed EDP-TD3 checkpoint: 4.5 of 17.7 MB
    on disk). Its meta says `evaluation_only`, and training refuses to resume from it. The run's
    own files (config, run info, metrics) are copied as they are."""
    run_dir = Path(run_dir).resolve()
    cfg = read_run_config(run_dir)
    out = Path(dest) / run_dir.name
    if out.exists():
        raise CheckpointError(f"{out}: exists; the copy is written to a new directory only")
    src = Checkpointer(run_dir, read_only=True)
    missing = sorted(set(steps) - set(src.steps()))
    if missing:
        src.close()
        raise CheckpointError(f"{run_dir}: no checkpoint at step(s) {missing}")
    out.mkdir(parents=True)
    for p in run_dir.iterdir():
        if p.is_file():
            (out / p.name).write_bytes(p.read_bytes())
    spec = RunSpec(cfg)
    dst = Checkpointer(out)
    read = None
    for step in steps:
        meta = src.read_meta(step)
        obs_dim, act_dim = int(meta["obs_dim"]), int(meta["act_dim"])
        state, meta = src.restore(step, abstract_state(cfg, spec.agent, obs_dim, act_dim))
        if read is None:
            one_seed = jax.tree.map(
                lambda x: jax.ShapeDtypeStruct(x.shape[1:], x.dtype), state.agent
            )
            read = leaves_read_by_act(spec, one_seed, obs_dim)
        leaves, tree = jax.tree.flatten(state.agent)
        kept = [x if r else jax.numpy.zeros_like(x) for x, r in zip(leaves, read, strict=True)]
        state = state.replace(agent=jax.tree.unflatten(tree, kept))
        dst.save(step, state, {**meta, EVALUATION_ONLY: True})
    src.close()
    dst.close()
    return out
