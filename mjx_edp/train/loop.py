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
"""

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
from mjx_edp.data import dataset as ds
from mjx_edp.data import registry as data_registry
from mjx_edp.eval import metrics as em
from mjx_edp.eval.evaluator import make_evaluator, over_policies
from mjx_edp.train import rundir, runinfo
from mjx_edp.train.checkpoint import Checkpointer
from mjx_edp.train.config import ConfigError, RunConfig
from mjx_edp.train.program import eval_key, make_train, state_sharding
from mjx_edp.train.setup import build_agent, build_env, eval_sampling, load_dataset, obs_stats
from mjx_edp.train.sinks import MetricSink

log = logging.getLogger(__name__)


class TrainingDiverged(RuntimeError):
    """A non-finite loss; the run stops, keeping its last good checkpoint."""


def _timed_compile(jitted, *args):
    t0 = time.perf_counter()
    compiled = jitted.lower(*args).compile()
    return compiled, time.perf_counter() - t0


def _write_json(path: Path, obj) -> None:
    if jax.process_index() != 0:  # several hosts: process 0 writes the run's files
        return
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=str))
    tmp.replace(path)


def train(cfg: RunConfig, *, on_chunk: Callable[[int], None] | None = None) -> Path:
    """Run (or resume) training for a config; returns the run directory. `on_chunk(step)` is
    called after every chunk's metrics are written (tests use it to interrupt a run)."""
    p = cfg.parallel
    if p.wants_distributed:  # before anything touches a device
        cfg.validate_parallel()
        try:
            parallel.initialize_distributed(p.coordinator_address, p.num_processes, p.process_id)
        except (ValueError, RuntimeError) as e:
            raise ConfigError(f"parallel: jax.distributed.initialize failed: {e}") from None
    primary = jax.process_index() == 0
    if jax.process_count() > 1 and not (cfg.run_dir or cfg.name):
        raise ConfigError(
            f"{jax.process_count()} processes: give every one the same run_dir=... (or name=...) "
            "on a shared file system"
        )
    cfg = cfg.resolve()
    agent = build_agent(cfg)
    shapes = data_registry.ENVS[cfg.env.name]
    obs_dim, act_dim = shapes.obs_dim, shapes.act_dim
    transitions, label = load_dataset(cfg, obs_dim, act_dim)  # fails before any file is touched
    if cfg.dataset is None:
        cfg = dataclasses.replace(cfg, dataset=label)
    env = build_env(cfg)  # after the label: an ant-maze file names its maze
    if (int(env.observation_size), int(env.action_size)) != (obs_dim, act_dim):
        raise ConfigError(f"env {cfg.env.name} has shapes {env.observation_size}/{env.action_size}")
    # Seeds split over the devices; the dataset and the scalars on every one of them.
    try:
        mesh = parallel.make_mesh(cfg.num_seeds, devices=p.devices)
        eval_mesh = parallel.make_mesh(cfg.num_seeds, cfg.eval.episodes, devices=p.devices)
    except ValueError as e:
        raise ConfigError(f"parallel.{e}") from None
    if not primary:  # the others follow process 0's choice (new run or resume)
        _sync("mjx_edp.train.run_dir")
    run_dir, resuming = rundir.choose(cfg)
    mean, std = obs_stats(transitions)
    sampling = eval_sampling(cfg, agent)

    if primary:
        run_dir.mkdir(parents=True, exist_ok=True)
        _write_json(run_dir / rundir.CONFIG_FILE, {"config": cfg.to_dict()})
        _sync("mjx_edp.train.run_dir")
    info_path = run_dir / "run_info.json"
    info = json.loads(info_path.read_text()) if resuming and info_path.exists() else {}
    info.update(git=runinfo.git_revision(), versions=runinfo.versions(), device=runinfo.device())
    sessions = info.setdefault("sessions", [])

    ts_sharding, whole = state_sharding(mesh), parallel.replicated(mesh)
    init, train_chunk = make_train(cfg, agent, obs_dim, act_dim)
    data = ds.to_device(transitions, whole)
    ts = jax.jit(init, out_shardings=ts_sharding)(
        jax.random.PRNGKey(cfg.seed), jnp.asarray(mean), jnp.asarray(std)
    )
    ckpt = Checkpointer(run_dir, keep=cfg.train.keep_checkpoints)
    history: list[list[float]] = []  # per evaluation: per-seed mean score
    history_steps: list[int] = []
    resume_step = None
    if resuming and ckpt.latest_step() is not None:
        resume_step = ckpt.latest_step()
        ts, meta = ckpt.restore(resume_step, ts)
        ts = jax.device_put(ts, ts_sharding)
        history, history_steps = meta["eval_history"], meta["eval_steps"]
        log.info("resuming %s from step %d", run_dir, resume_step)
    sink = MetricSink(run_dir, resume_step=resume_step if resuming else None) if primary else None

    evaluate = make_evaluator(
        env,
        agent.act,
        sampling,
        cfg.eval.episodes,
        policy_block=cfg.eval.policy_block,
        mesh=eval_mesh,
    )
    jit_chunk = jax.jit(
        train_chunk, in_shardings=(ts_sharding, whole), out_shardings=(ts_sharding, whole)
    )

    def eval_args(step: int):
        return parallel.shard((ts.agent, eval_key(cfg, step)), eval_mesh, parallel.SEEDS)

    chunk_fn, t_chunk = _timed_compile(jit_chunk, ts, data)
    eval_fn, t_eval = _timed_compile(over_policies(evaluate, eval_mesh), *eval_args(0))
    session = {
        "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "from_step": int(ts.step),
        "compile_s": {"train_chunk": round(t_chunk, 3), "evaluate": round(t_eval, 3)},
        "eval_sampling": dataclasses.asdict(sampling) if sampling else None,
        "eval_backend": cfg.eval.backend,
        "parallel": {"train": parallel.describe(mesh), "eval": parallel.describe(eval_mesh)},
    }
    sessions.append(session)
    _write_json(info_path, info)
    log.info("compiled in %.1f s (chunk %.1f s, eval %.1f s)", t_chunk + t_eval, t_chunk, t_eval)
    log.info(
        "devices: training %s, evaluation %s of %d %s",
        dict(mesh.shape),
        dict(eval_mesh.shape),
        jax.device_count(),
        jax.devices()[0].device_kind,
    )

    def run_eval(step: int) -> dict:
        t = time.perf_counter()
        result = jax.device_get(eval_fn(*eval_args(step)))
        dt = time.perf_counter() - t
        s = em.summarize(cfg.env.name, result)
        history.append([float(x) for x in s.pop("per_seed")])
        history_steps.append(step)
        h = np.asarray(history)
        env_steps = float(np.sum(result["lengths"]))
        out = {f"eval/{k}": v for k, v in s.items()}
        out["eval/oms"] = float(em.oms(h).mean())
        out["eval/rat"] = float(em.rat(h).mean())
        out["eval/oms_seed_std"] = float(em.oms(h).std())
        out["eval/rat_seed_std"] = float(em.rat(h).std())
        out["eval/seconds"] = dt
        out["eval/env_steps_per_s"] = env_steps / max(dt, 1e-9)
        if primary:
            runinfo.plot_curve(
                run_dir / "learning_curve.png",
                history_steps,
                history,
                f"{cfg.dataset} {cfg.algo.name} ({cfg.num_seeds} seeds x {cfg.eval.episodes} ep.)",
            )
        return out

    def save(step: int) -> None:
        meta = {
            "step": step,
            "config": cfg.to_dict(),
            "obs_dim": obs_dim,
            "act_dim": act_dim,
            "eval_history": history,
            "eval_steps": history_steps,
        }
        ckpt.save(step, ts, meta)

    ckpt_every = cfg.train.checkpoint_every or cfg.eval.every
    t0 = time.perf_counter()
    step = int(ts.step)
    bar = _progress(cfg, step) if primary else None
    last_score = None
    try:
        if step == 0 and cfg.eval.at_start and not history_steps:
            m = run_eval(0)
            _write(sink, 0, m)
        while step < cfg.train.steps:
            t = time.perf_counter()
            new_ts, metrics = chunk_fn(ts, data)
            metrics = jax.device_get(metrics)
            dt = time.perf_counter() - t
            if not bool(metrics.pop("finite")):
                bad = [k for k, v in metrics.items() if not np.all(np.isfinite(v))]
                last = ckpt.latest_step()
                kept = (
                    f"the last good checkpoint is step {last} in {ckpt.directory}"
                    if last is not None
                    else "no checkpoint had been written yet"
                )
                raise TrainingDiverged(
                    f"non-finite loss ({', '.join(bad)}) in the updates {step + 1}-"
                    f"{step + cfg.train.chunk}; stopped, {kept}"
                )
            ts = new_ts
            step = int(ts.step)
            row = {_ns("train", k): float(np.mean(v)) for k, v in metrics.items()}
            row["train/iterations_per_s"] = cfg.train.chunk / dt
            if step % cfg.eval.every == 0 or step == cfg.train.steps:
                row.update(run_eval(step))
                last_score = row["eval/normalized_score"]
            _write(sink, step, row)
            if step % ckpt_every == 0 or step == cfg.train.steps:
                save(step)
            if bar is not None:
                bar.update(cfg.train.chunk)
                post = {"it/s": f"{row['train/iterations_per_s']:.0f}"}
                if last_score is not None:
                    post["score"] = f"{last_score:.1f}"
                bar.set_postfix(post)
            if on_chunk is not None:
                on_chunk(step)
    finally:
        if bar is not None:
            bar.close()
        if sink is not None:
            sink.close()
        session["to_step"] = step
        session["run_s"] = round(time.perf_counter() - t0, 3)
        _write_json(info_path, info)
        ckpt.close()
    return run_dir


def _write(sink: MetricSink | None, step: int, row: dict) -> None:
    if sink is not None:
        sink.write(step, row)


def _sync(name: str) -> None:
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def _ns(space: str, key: str) -> str:
    return key if key.startswith(space + "/") else f"{space}/{key}"


def _progress(cfg: RunConfig, step: int):
    if not cfg.progress:
        return None
    from tqdm import tqdm

    return tqdm(total=cfg.train.steps, initial=step, unit="it", desc=cfg.dataset, smoothing=0.3)
