"""The training run: Python steps compiled chunks, logs, evaluates and checkpoints; nothing else.

    run_dir = train(RunConfig(...))

Order of one iteration: one compiled chunk of `train.chunk` updates for every seed (vmap) ->
train metrics -> (every `eval.every`) one compiled evaluation of all seeds x episodes -> (every
`train.checkpoint_every`) a checkpoint. A chunk with a non-finite loss stops the run
(`TrainingDiverged`) before anything of it is saved: the last good checkpoint stays the latest.

Devices (`mjx_edp.parallel`): the seed axis of the training state is split over every visible
device (or `parallel.devices`), the dataset is copied to each, and evaluation splits seeds x
episodes; the results of a seed do not depend on the device count. Several hosts: every process
runs the same command (`parallel.coordinator_address/num_processes/process_id`, or
`parallel.distributed=true` where JAX detects them) with one shared `run_dir`; process 0 writes
the run's files, every process takes part in checkpoints.

The loop asks a program layout (`program.Solo` for a run of its own) where each run's part of the
program's state, data and results lies; `mjx_edp.experiments.group` lays several runs out in one
program (the datasets of one env, `train_group`). Each run keeps its own run directory
(`record.RunRecord`), written as a run of its own writes it, and its own checkpoints, so it can
resume alone; run_info.json's sessions name the runs that shared a program (`shared_with`,
`runs_in_program`).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

from mjx_edp import parallel
from mjx_edp.eval.batch import program_id
from mjx_edp.eval.evaluator import make_evaluator, over_policies
from mjx_edp.run import checkpoint as ck
from mjx_edp.run import rundir, runinfo
from mjx_edp.run.config import ConfigError, RunConfig
from mjx_edp.run.setup import (
    RunSpec,
    agent_record,
    build_env,
    data_digest,
    load_dataset,
    obs_stats,
    scale_rewards,
)
from mjx_edp.run.state import state_sharding
from mjx_edp.train.program import Solo
from mjx_edp.train.record import RunRecord

log = logging.getLogger(__name__)


class TrainingDiverged(RuntimeError):
    """A non-finite loss; the run stops, keeping its last good checkpoint. `run_dirs`: the runs
    (of a program shared by several) whose loss was not finite."""

    def __init__(self, message: str, run_dirs=()):
        super().__init__(message)
        self.run_dirs = list(run_dirs)


def _timed_compile(jitted, *args):
    t0 = time.perf_counter()
    compiled = jitted.lower(*args).compile()
    return compiled, time.perf_counter() - t0


# The evaluation programs this process compiled, by what they are made of. On CPU the program
# calls MuJoCo C through a host callback, which keeps it out of JAX's persistent compilation
# cache; a second run of one shape in a process (a resume, a sweep in a notebook) reuses it.
_EVALUATORS: dict[str, Callable] = {}
_KEEP_EVALUATORS = 8


def _compiled_evaluator(cfg: RunConfig, make, mesh, args) -> tuple[Callable, float]:
    """The compiled evaluation program of `make()` for `args`, and the seconds spent compiling it
    (0 when this process already had it), keyed as the batched evaluator keys its programs, with
    the whole sampler as the knobs: every field of it is a compile-time constant here."""
    knobs = cfg.to_dict()["sampling"]
    episodes, backend, devices = cfg.eval.episodes, cfg.eval.backend, cfg.parallel.devices
    key = program_id(cfg, knobs, episodes, False, backend, devices, *args)
    if key in _EVALUATORS:
        _EVALUATORS[key] = _EVALUATORS.pop(key)  # the most recently used is kept longest
        return _EVALUATORS[key], 0.0
    compiled, seconds = _timed_compile(over_policies(make(), mesh), *args)
    if len(_EVALUATORS) >= _KEEP_EVALUATORS:
        _EVALUATORS.pop(next(iter(_EVALUATORS)))
    _EVALUATORS[key] = compiled
    return compiled, seconds


def train(cfg: RunConfig, *, on_chunk: Callable[[int], None] | None = None) -> Path:
    """Run (or resume) training for a config; returns the run directory. `on_chunk(step)` is
    called after every chunk's metrics are written (tests use it to interrupt a run)."""
    return train_program([cfg], Solo, on_chunk=on_chunk)[0]


def train_program(
    cfgs: list[RunConfig], layout_of: Callable, *, on_chunk: Callable[[int], None] | None = None
) -> list[Path]:
    """Train the runs of one compiled program, each in its own run directory; returns them.
    `layout_of(resolved cfgs)` gives the program's layout (`program.Solo` for one run), refusing
    runs that cannot share one. Runs start together or resume together from one step: if their
    last checkpoints differ, this refuses (`ConfigError`) before anything is written."""
    p = cfgs[0].parallel
    if p.wants_distributed:  # before anything touches a device
        cfgs[0].validate_parallel()
        try:
            parallel.initialize_distributed(p.coordinator_address, p.num_processes, p.process_id)
        except (ValueError, RuntimeError) as e:
            raise ConfigError(f"parallel: jax.distributed.initialize failed: {e}") from None
    primary = jax.process_index() == 0
    if jax.process_count() > 1 and not all(c.run_dir or c.name for c in cfgs):
        raise ConfigError(
            f"{jax.process_count()} processes: give every one the same run_dir=... (or name=...) "
            "on a shared file system"
        )
    cfgs = [c.resolve() for c in cfgs]
    spec = RunSpec(cfgs[0])  # what the members share: agent, env spec, evaluation sampler
    agent, shapes = spec.agent, spec.env
    obs_dim, act_dim = shapes.obs_dim, shapes.act_dim
    datasets, digests = [], []
    for i, c in enumerate(cfgs):  # fails before any file is touched
        transitions, label = load_dataset(c, obs_dim, act_dim)
        digests.append(data_digest(transitions))
        datasets.append(scale_rewards(transitions, agent.config, c))
        if c.dataset is None:
            cfgs[i] = dataclasses.replace(c, dataset=label)
    layout = layout_of(tuple(cfgs))
    cfg = cfgs[0]  # what the members share
    env = build_env(cfg)  # after the label: an ant-maze file names its maze
    if (int(env.observation_size), int(env.action_size)) != (obs_dim, act_dim):
        raise ConfigError(f"env {cfg.env.name} has shapes {env.observation_size}/{env.action_size}")
    # Runs (every member's seeds) split over the devices; the data and the scalars on every one.
    try:
        mesh = parallel.make_mesh(layout.runs, devices=p.devices)
        eval_mesh = parallel.make_mesh(layout.runs, cfg.eval.episodes, devices=p.devices)
    except ValueError as e:
        raise ConfigError(f"parallel.{e}") from None
    if not primary:  # the others follow process 0's choice (new run or resume)
        _sync("mjx_edp.train.run_dir")
    chosen = _choose_run_dirs(cfgs, digests)
    if primary:
        for c, (d, _, _) in zip(cfgs, chosen, strict=True):
            RunRecord.prepare(c, d, agent_record(c))
        _sync("mjx_edp.train.run_dir")
    resume_step = chosen[0][2]
    sampling = spec.sampling
    # on every process after the choice: opening checkpoints is itself collective (orbax)
    records = [
        RunRecord.open(c, d, resuming) for c, (d, resuming, _) in zip(cfgs, chosen, strict=True)
    ]

    ts_sharding, whole = state_sharding(mesh), parallel.replicated(mesh)
    init, train_chunk = layout.make_train(agent, obs_dim, act_dim)
    data = layout.data(datasets, whole)
    init_args = layout.init_args([obs_stats(t) for t in datasets])
    ts = jax.jit(init, out_shardings=ts_sharding)(*init_args)
    if resume_step is not None:
        states = [r.restore(resume_step, layout.member_state(ts, d)) for d, r in enumerate(records)]
        ts = jax.device_put(layout.stack_states(states), ts_sharding)
        log.info(
            "resuming %s from step %d", ", ".join(str(r.run_dir) for r in records), resume_step
        )
    for r in records:
        r.open_sink(resume_step)

    def evaluate():
        return make_evaluator(
            env,
            agent.act,
            sampling,
            cfg.eval.episodes,
            policy_block=cfg.eval.policy_block,
            mesh=eval_mesh,
            compact=cfg.eval.compact,
        )

    jit_chunk = jax.jit(
        train_chunk, in_shardings=(ts_sharding, whole), out_shardings=(ts_sharding, whole)
    )

    def eval_args(step: int):
        args = (ts.agent, layout.eval_keys(step))
        return parallel.shard(args, eval_mesh, parallel.SEEDS)

    chunk_fn, t_chunk = _timed_compile(jit_chunk, ts, data)
    deferred = cfg.eval.deferred  # checkpoints only; evaluated after training
    eval_fn, t_eval = None, 0.0
    if not deferred:
        eval_fn, t_eval = _compiled_evaluator(cfg, evaluate, eval_mesh, eval_args(0))
    session = {
        "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "from_step": int(ts.step),
        "git": runinfo.git_revision(),  # the code of this session (run_info's `git`: the last's)
        "compile_s": {"train_chunk": round(t_chunk, 3), "evaluate": round(t_eval, 3)},
        "eval_sampling": dataclasses.asdict(sampling) if sampling else None,
        "eval_backend": cfg.eval.backend,
        "parallel": {"train": parallel.describe(mesh), "eval": parallel.describe(eval_mesh)},
        # Runs that shared this program and its devices: members x seeds, and the other members.
        "runs_in_program": layout.runs,
        "members_in_program": len(records),
    }
    for r, digest in zip(records, digests, strict=True):
        others = [str(o.run_dir) for o in records if o is not r]
        r.start_session(dict(session, shared_with=others, data_digest=digest))
    log.info("compiled in %.1f s (chunk %.1f s, eval %.1f s)", t_chunk + t_eval, t_chunk, t_eval)
    log.info(
        "devices: training %s, evaluation %s of %d %s; %d runs in one program",
        dict(mesh.shape),
        dict(eval_mesh.shape),
        jax.device_count(),
        jax.devices()[0].device_kind,
        layout.runs,
    )

    def run_eval(step: int) -> list[dict]:
        t = time.perf_counter()
        result = jax.device_get(eval_fn(*eval_args(step)))
        dt = time.perf_counter() - t
        env_steps = float(np.sum(result["lengths"]))
        return [
            r.eval_row(layout.member_result(result, d), step, dt, env_steps)
            for d, r in enumerate(records)
        ]

    ckpt_every = cfg.train.checkpoint_every or cfg.eval.every
    t0 = time.perf_counter()
    step = int(ts.step)
    bar = _progress(cfg, step, len(records)) if primary else None
    last_score = None
    try:
        if step == 0 and cfg.eval.at_start and not deferred and not records[0].history_steps:
            for r, m in zip(records, run_eval(0), strict=True):
                r.write(0, m)
        # The next chunk is dispatched before the host saves a checkpoint, so the device trains
        # while orbax writes the state. The divergence check, any evaluation and the copy of the
        # members' states to the host come before it: on a GPU, orbax's own device-to-host copy
        # made after the dispatch waited for the chunk (`benchmarks/checkpoint_overlap.py`).
        t = time.perf_counter()
        pending = chunk_fn(ts, data) if step < cfg.train.steps else None
        while pending is not None:
            new_ts, metrics = pending
            metrics = jax.device_get(metrics)
            dt = time.perf_counter() - t
            if not bool(metrics.pop("finite")):
                raise _diverged(layout, records, metrics, step)
            ts = new_ts
            step = int(ts.step)
            rows = [
                {
                    _ns("train", k): float(np.mean(v))
                    for k, v in layout.member_metrics(metrics, d).items()
                }
                for d in range(len(records))
            ]
            for row in rows:
                row["train/iterations_per_s"] = cfg.train.chunk / dt
            if not deferred and (step % cfg.eval.every == 0 or step == cfg.train.steps):
                for row, m in zip(rows, run_eval(step), strict=True):
                    row.update(m)
                last_score = np.mean([row["eval/normalized_score"] for row in rows])
            for r, row in zip(records, rows, strict=True):
                r.write(step, row)
            due = step % ckpt_every == 0 or step == cfg.train.steps
            states = (
                jax.device_get([layout.member_state(ts, d) for d in range(len(records))])
                if due
                else []
            )
            t = time.perf_counter()
            pending = chunk_fn(ts, data) if step < cfg.train.steps else None
            if due:
                for r, state in zip(records, states, strict=True):
                    r.save(step, state, obs_dim, act_dim)
                for r in records:
                    r.progress(step, time.perf_counter() - t0)
            if bar is not None:
                bar.update(cfg.train.chunk)
                post = {"it/s": f"{rows[0]['train/iterations_per_s']:.0f}"}
                if last_score is not None:
                    post["score"] = f"{last_score:.1f}"
                bar.set_postfix(post)
            if on_chunk is not None:
                on_chunk(step)
    finally:
        if bar is not None:
            bar.close()
        run_s = time.perf_counter() - t0
        for r in records:
            r.close(step, run_s)
    return [r.run_dir for r in records]


def _choose_run_dirs(
    cfgs: list[RunConfig], digests: list[str]
) -> list[tuple[Path, bool, int | None]]:
    """(run directory, resuming?, step to resume from) of every member, checked before any file
    is written: distinct directories, a resumed run on the data it trained on (`digests`,
    `setup.data_digest`), and one resume step for all."""
    chosen = []
    for c, digest in zip(cfgs, digests, strict=True):
        path, resuming = rundir.choose(c, agent_record(c))
        rundir.check_data(path, resuming, digest, c.dataset)
        chosen.append((path, resuming, ck.latest_step(path) if resuming else None))
    paths = [str(p.resolve()) for p, _, _ in chosen]
    if len(set(paths)) < len(paths):
        raise ConfigError(f"members of one program need their own run directories, got {paths}")
    steps = {s for _, _, s in chosen}
    if len(steps) > 1:
        at = ", ".join(f"{p} at {'none' if s is None else s}" for p, _, s in chosen)
        raise ConfigError(
            f"members of one program resume from one step, but their last checkpoints differ "
            f"({at}); run them apart (each resumes alone) or in groups whose steps agree"
        )
    return chosen


def _diverged(layout, records, metrics: dict, step: int) -> TrainingDiverged:
    """The error naming, for every run whose chunk was not finite, the bad metrics and its last
    good checkpoint (prefixed by the run's directory name when several runs share the program)."""
    why, dirs = [], []
    for d, r in enumerate(records):
        m = layout.member_metrics(metrics, d)
        bad = [k for k, v in m.items() if not np.all(np.isfinite(v))]
        if not bad:
            continue
        last = r.ckpt.latest_step()
        kept = (
            f"the last good checkpoint is step {last} in {r.ckpt.directory}"
            if last is not None
            else "no checkpoint had been written yet"
        )
        msg = (
            f"non-finite loss ({', '.join(bad)}) in the updates {step + 1}-"
            f"{step + r.cfg.train.chunk}; stopped, {kept}"
        )
        why.append(f"{r.run_dir.name}: {msg}" if len(records) > 1 else msg)
        dirs.append(r.run_dir)
    return TrainingDiverged("; ".join(why), dirs)


def _sync(name: str) -> None:
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def _ns(space: str, key: str) -> str:
    return key if key.startswith(space + "/") else f"{space}/{key}"


def _progress(cfg: RunConfig, step: int, members: int):
    if not cfg.progress:
        return None
    from tqdm import tqdm

    desc = cfg.dataset if members == 1 else f"{cfg.dataset} +{members - 1} more"
    return tqdm(total=cfg.train.steps, initial=step, unit="it", desc=desc, smoothing=0.3)
