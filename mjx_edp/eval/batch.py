"""Many checkpoints of many runs in one compiled evaluation: the agent states of every chosen
checkpoint and seed are stacked on one leading axis and `vmap`-ed together with the episodes.
Runs whose programs differ (env, agent config, sampler) form separate groups, one program each;
runs that differ only in the C.4 sampler scales (`RUNTIME_SAMPLING`) share one, with the scales
traced per policy.
The policies x episodes of a group are split over the visible devices (`parallel.make_mesh`)."""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mjx_edp import parallel
from mjx_edp.eval import metrics as em
from mjx_edp.eval.evaluator import make_evaluator, over_policies
from mjx_edp.run import checkpoint as ck
from mjx_edp.run.config import ConfigError, RunConfig
from mjx_edp.run.setup import RunSpec, agent_identity, build_env
from mjx_edp.run.state import abstract_state, eval_key

log = logging.getLogger(__name__)


@dataclasses.dataclass
class RunCheckpoints:
    run_dir: Path
    config: RunConfig
    steps: list[int]
    states: object  # agent states, leaves (len(steps), num_seeds, ...)
    obs_dim: int
    act_dim: int
    # What `config` derives (agent, sampler); rebuilt when a copy has another config.
    spec: RunSpec | None = dataclasses.field(default=None, compare=False, repr=False)

    def __post_init__(self):
        if self.spec is None or self.spec.cfg is not self.config:
            self.spec = RunSpec(self.config)


def select_steps(available: list[int], which: str | list[int]) -> list[int]:
    if which == "all":
        return list(available)
    if which == "last":
        return available[-1:]
    wanted = [int(s) for s in which]
    missing = sorted(set(wanted) - set(available))
    if missing:
        raise ck.CheckpointError(f"no checkpoint at step(s) {missing}; have {available}")
    return wanted


def load_run(path: str | Path, which: str | list[int] = "all") -> RunCheckpoints:
    run_dir, step = ck.resolve_checkpoint(path)
    cfg = ck.read_run_config(run_dir)
    if not ck.checkpoint_dir(run_dir).is_dir():
        raise ck.CheckpointError(f"{run_dir}: has no checkpoints/")
    mngr = ck.Checkpointer(run_dir, read_only=True)
    available = mngr.steps()
    if not available:
        raise ck.CheckpointError(f"{run_dir}: has no complete checkpoint")
    steps = select_steps(available, [step] if step is not None else which)
    meta = mngr.read_meta(steps[0])
    obs_dim, act_dim = int(meta["obs_dim"]), int(meta["act_dim"])
    spec = RunSpec(cfg)
    target = abstract_state(cfg, spec.agent, obs_dim, act_dim)
    states = [mngr.restore(s, target)[0].agent for s in steps]
    mngr.close()
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *states)
    return RunCheckpoints(run_dir, cfg, steps, stacked, obs_dim, act_dim, spec)


# Sampler settings that enter the policy only as multipliers, so they can be traced values
# instead of compile-time constants: runs that differ only in them (the C.4 ablations of one
# checkpoint set) share one compiled program, each policy with its own values.
RUNTIME_SAMPLING = ("policy_scale", "init_noise_scale")


def with_sampling(run: RunCheckpoints, overrides: dict) -> RunCheckpoints:
    """The run with its `sampling.*` fields replaced and validated (`mjx_edp.eval sampling.*=`,
    `scripts/antmaze_failures.py --num-candidates`); a run whose agent acts with a deterministic
    actor has no sampler to change and is refused."""
    if run.spec.sampling is None:
        raise ConfigError(
            f"{run.run_dir}: {run.config.algo.name} acts with a deterministic actor, it has no "
            "sampler to change; drop the sampling.* keys for this run"
        )
    cfg = run.config.with_sampling(**overrides)
    cfg.validate_basic()
    return dataclasses.replace(run, config=cfg)


def program_key(cfg: RunConfig) -> str:
    """Runs that share this key can be stacked into one program: the datasets of one env (a
    grouped training row) too, as the dataset enters the policy only through its state (TD3+BC's
    observation statistics) and the env only through the maze; EDP-TD3 and diffusion BC runs too,
    as their agents differ only in the training loss weight (`run.setup.agent_identity`)."""
    d = cfg.to_dict()
    d["sampling"] = {k: v for k, v in d["sampling"].items() if k not in RUNTIME_SAMPLING}
    d["algo"] = agent_identity(cfg)
    return json.dumps(
        {k: d[k] for k in ("env", "algo", "sampling")} | {"maze": cfg.maze},
        sort_keys=True,
    )


def _knobs(sampling) -> tuple[float, ...]:
    return tuple(float(getattr(sampling, k)) for k in RUNTIME_SAMPLING)


def with_runtime_sampling(act: Callable) -> Callable:
    """`act` over (agent state, knobs): the policy's own RUNTIME_SAMPLING values, traced."""

    def act_knobs(state_knobs, obs, key, sampling):
        state, knobs = state_knobs
        values = {k: knobs[i] for i, k in enumerate(RUNTIME_SAMPLING)}
        return act(state, obs, key, dataclasses.replace(sampling, **values))

    return act_knobs


def _group_programs(runs: list[RunCheckpoints], seed: int | None):
    """Per group of runs that share one program (`program_key`): (indices in runs, cfg, agent,
    sampling, stacked states, keys, policies per run, the traced-knobs act or None)."""
    groups: dict[str, list[int]] = {}
    for i, r in enumerate(runs):
        groups.setdefault(program_key(r.config), []).append(i)
    for idx in groups.values():
        cfg, agent, sampling = (
            runs[idx[0]].config,
            runs[idx[0]].spec.agent,
            runs[idx[0]].spec.sampling,
        )
        # (ckpts, seeds, ...) of every run of the group, flattened to one policy axis
        flat = [jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), runs[i].states) for i in idx]
        # One structure for all: the agents' static configs may differ in what the program
        # ignores (eta: EDP-TD3 with diffusion BC), so each takes the first run's.
        tree = jax.tree.structure(flat[0])
        flat = [jax.tree.unflatten(tree, jax.tree.leaves(f)) for f in flat]
        sizes = [jax.tree.leaves(f)[0].shape[0] for f in flat]
        states = jax.tree.map(lambda *x: jnp.concatenate(x), *flat)
        keys = jnp.concatenate([policy_keys(runs[i], seed) for i in idx])
        act = agent.act
        knobs = [_knobs(runs[i].spec.sampling) for i in idx] if sampling else []
        if len(set(knobs)) > 1:  # else compiled in, as the training run's evaluation has them
            act = with_runtime_sampling(agent.act)
            per_policy = np.repeat(np.asarray(knobs, np.float32), sizes, axis=0)
            states = (states, jnp.asarray(per_policy))
        yield idx, cfg, act, sampling, states, keys, sizes, sorted(set(knobs))


# Evaluation programs compiled before their checkpoints exist (`precompile`), by `program_id`.
_AHEAD: dict[str, Callable] = {}


def program_id(cfg, knobs, episodes, record_xy, backend, devices, states, keys) -> str:
    """Everything one evaluation program is made from: the group's `program_key`, the knobs it
    compiles in, the evaluator's settings, and the arguments' structure, shapes and dtypes."""
    avals = jax.tree.map(lambda x: (tuple(x.shape), str(x.dtype)), (states, keys))
    parts = [program_key(cfg), knobs, episodes, record_xy, backend, devices]
    parts += [cfg.eval.policy_block, cfg.eval.compact, str(jax.tree.structure(avals))]
    return json.dumps(parts, sort_keys=True, default=str) + str(jax.tree.leaves(avals))


def precompile(
    runs: list[RunCheckpoints],
    episodes: int,
    seed: int | None = None,
    backend: str | None = None,
    record_xy: bool = False,
    devices: int | None = None,
) -> float:
    """Compile the programs that `evaluate_runs` with these arguments will run, and keep them for
    it: any checkpoints of the same shapes (a run's first checkpoint repeated, while the run
    trains) stand in for the real ones. Seconds spent."""
    t = time.perf_counter()
    for _, cfg, act, sampling, states, keys, _, knobs in _group_programs(runs, seed):
        pid = program_id(cfg, knobs, episodes, record_xy, backend, devices, states, keys)
        if pid not in _AHEAD:
            env = build_env(cfg, backend=backend)
            mesh, (states, keys) = _placed(states, keys, episodes, devices)
            _AHEAD[pid] = _compile(env, act, sampling, episodes, mesh, states, keys, cfg, record_xy)
    return time.perf_counter() - t


def evaluate_runs(
    runs: list[RunCheckpoints],
    episodes: int,
    seed: int | None = None,
    backend: str | None = None,
    record_xy: bool = False,
    devices: int | None = None,
) -> tuple[list[dict], dict]:
    """Per run: {"steps", "scores" (ckpts, seeds, episodes), "success", "xy" ...}; plus timing
    (`precompiled`: the programs `precompile` had compiled; `by_run`: per run, its program's own
    compile and run seconds and how many runs it held)."""
    results: list[dict] = [{} for _ in runs]
    timing = {
        "compile_s": 0.0,
        "run_s": 0.0,
        "env_steps": 0.0,
        "programs": 0,
        "precompiled": 0,
        "meshes": [],
        "by_run": [None] * len(runs),
    }
    # one line per program as it ends: on CPU a program can run for minutes
    n_programs = len({program_key(r.config) for r in runs})
    groups = _group_programs(runs, seed)
    for nth, (idx, cfg, act, sampling, states, keys, sizes, knobs) in enumerate(groups, 1):
        if jax.config.jax_compilation_cache_dir:
            # JAX's in-process tracing caches can make later lowerings of one structure differ
            # (in helper functions' names: ant-maze's did, hopper's not), so the persistent
            # cache would miss them; cleared, every program lowers as in a fresh process and
            # hits (tests/test_experiments.py::test_antmaze_cell_and_trajectory_plot;
            # benchmarks/compile_cache.py measures both).
            jax.clear_caches()
        env = build_env(cfg, backend=backend)
        pid = program_id(cfg, knobs, episodes, record_xy, backend, devices, states, keys)
        out, t = run_program(
            env, act, sampling, episodes, states, keys, cfg, record_xy=record_xy, devices=devices,
            compiled=_AHEAD.pop(pid, None),
        )  # fmt: skip
        for k in ("compile_s", "run_s", "env_steps", "programs", "precompiled"):
            timing[k] += t[k]
        timing["meshes"] += t["meshes"]
        log.info(
            "evaluation program %d of %d: %d runs, %d policies x %d episodes; compile %.1f s, "
            "run %.1f s", nth, n_programs, len(idx), int(keys.shape[0]), episodes, t["compile_s"],
            t["run_s"],
        )  # fmt: skip
        own = {"compile_s": t["compile_s"], "run_s": t["run_s"], "runs": len(idx)}
        start = 0
        for i, n in zip(idx, sizes, strict=True):
            timing["by_run"][i] = own
            r = runs[i]
            shape = (len(r.steps), n // len(r.steps))
            part = {k: np.asarray(v[start : start + n]) for k, v in out.items()}
            part = {k: v.reshape(shape + v.shape[1:]) for k, v in part.items()}
            part["scores"] = em.episode_scores(r.config.env.name, part["returns"])
            part["steps"] = r.steps
            results[i] = part
            start += n
    return results, timing


def _placed(states, keys: jax.Array, episodes: int, devices: int | None):
    """(the mesh of this many policies x episodes, (states, keys) split over it)."""
    mesh = parallel.make_mesh(int(keys.shape[0]), episodes, devices=devices)
    return mesh, parallel.shard((states, keys), mesh, parallel.SEEDS)


def _compile(env, act, sampling, episodes, mesh, states, keys, cfg, record_xy):
    evaluate = make_evaluator(
        env,
        act,
        sampling,
        episodes,
        record_xy,
        policy_block=cfg.eval.policy_block,
        mesh=mesh,
        compact=cfg.eval.compact,
    )
    return over_policies(evaluate, mesh).lower(states, keys).compile()


def run_program(
    env,
    act: Callable,
    sampling,
    episodes: int,
    states,
    keys: jax.Array,
    cfg: RunConfig,
    record_xy: bool = False,
    devices: int | None = None,
    compiled: Callable | None = None,
) -> tuple[dict, dict]:
    """One evaluation program over a leading policy axis of (`states`, `keys`), `episodes` each,
    with `cfg.eval`'s policy blocks and compaction, split over the devices: (per-episode
    outputs as host arrays, timing with compile and run apart). `compiled`: that program
    compiled ahead (`precompile`), so only the run is timed."""
    mesh, (states, keys) = _placed(states, keys, episodes, devices)
    t = time.perf_counter()
    fn = compiled or _compile(env, act, sampling, episodes, mesh, states, keys, cfg, record_xy)
    compile_s = time.perf_counter() - t
    t = time.perf_counter()
    out = jax.device_get(fn(states, keys))
    timing = {
        "compile_s": compile_s,
        "run_s": time.perf_counter() - t,
        "env_steps": float(np.sum(out["lengths"])),
        "programs": 1,
        "precompiled": int(compiled is not None),
        "meshes": [dict(mesh.shape)],
    }
    return out, timing


def policy_keys(run: RunCheckpoints, seed: int | None) -> jax.Array:
    """One evaluation key per (checkpoint, seed). By default the training run's own evaluation
    keys (`run.state.eval_key`), so a checkpoint scores here exactly as it did during training;
    `seed` folds in a different draw of episodes."""
    keys = jnp.stack([eval_key(run.config, s) for s in run.steps])  # (ckpts, seeds, 2)
    if seed is not None:
        keys = jax.vmap(jax.vmap(lambda k: jax.random.fold_in(k, seed)))(keys)
    return keys.reshape(-1, keys.shape[-1])


def summarize_run(res: dict) -> dict:
    """Per checkpoint mean ± std over all episodes and seeds; OMS / RAT per seed over the
    evaluated checkpoints, reported as mean ± std over seeds."""
    scores = res["scores"]  # (ckpts, seeds, episodes)
    per_seed = scores.mean(-1)  # (ckpts, seeds)
    rows = [
        {
            "step": int(s),
            "mean": float(scores[i].mean()),
            "std": float(scores[i].std()),
            "seed_std": float(per_seed[i].std()),
            "seed_means": [float(x) for x in per_seed[i]],  # for comparisons paired by seed
            "episodes": int(scores[i].size),
            "blown_up": int(res["blown_up"][i].sum()),
        }
        for i, s in enumerate(res["steps"])
    ]
    if "flipped" in res:  # ant-maze: the share of episodes that flipped the ant
        for i, row in enumerate(rows):
            row["flipped"] = float(np.mean(res["flipped"][i]))
    o, r = em.oms(per_seed), em.rat(per_seed)
    return {
        "checkpoints": rows,
        "oms": float(o.mean()),
        "oms_std": float(o.std()),
        "rat": float(r.mean()),
        "rat_std": float(r.std()),
        "seeds": int(per_seed.shape[1]),
    }
