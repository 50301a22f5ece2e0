"""Helpers shared by the training and evaluation tests (no tests here): tiny D4RL files made by
rolling the MuJoCo C env with random actions, and a tiny run configuration."""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mjx_edp.data.d4rl import write_d4rl_hdf5
from mjx_edp.run.config import (
    RUN_SAMPLING,
    AlgoSection,
    EnvSection,
    EvalSection,
    RunConfig,
    TrainSection,
)

_MADE: dict[tuple, Path] = {}  # (env_name, episodes, horizon, seed, reward_scale) -> a file


def write_tiny_dataset(path, env_name="hopper", episodes=8, horizon=40, seed=0, reward_scale=1.0):
    """Random-action episodes in D4RL's flat layout (terminals / timeouts kept apart). A file of
    the same arguments made before in this process is copied (rolling out the C env takes
    seconds, and most test modules use the default dataset)."""
    key = (env_name, episodes, horizon, seed, reward_scale)
    path = Path(path)
    if key in _MADE:
        path.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(_MADE[key], path)
        return path
    out = Path(_write_tiny_dataset(path, env_name, episodes, horizon, seed, reward_scale))
    kept = Path(tempfile.mkdtemp(prefix="tiny-dataset-")) / out.name
    shutil.copyfile(out, kept)
    _MADE[key] = kept
    return out


def _write_tiny_dataset(path, env_name, episodes, horizon, seed, reward_scale):
    from mjx_edp.envs import make

    env = make(env_name, backend="c", episode_length=horizon)
    reset, step = jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))
    rng = np.random.default_rng(seed)
    s = reset(jax.random.split(jax.random.PRNGKey(seed), episodes))
    cols = {k: [] for k in ("observations", "actions", "rewards", "terminals", "timeouts")}
    for _ in range(horizon):
        a = rng.uniform(-1, 1, (episodes, env.action_size)).astype(np.float32)
        ns = step(s, jnp.asarray(a))
        for k, v in zip(
            cols,
            (s.obs, a, ns.reward * reward_scale, ns.done > 0, ns.truncation > 0),
            strict=True,
        ):
            cols[k].append(np.asarray(v))
        s = ns
    per_ep = {k: np.stack(v, 1) for k, v in cols.items()}
    out = {k: [] for k in cols}
    for e in range(episodes):
        ends = np.flatnonzero(per_ep["terminals"][e] | per_ep["timeouts"][e])
        stop = int(ends[0]) + 1 if ends.size else horizon
        for k in cols:
            out[k].append(per_ep[k][e, :stop])
        if not per_ep["terminals"][e, stop - 1]:
            out["timeouts"][-1][-1] = True  # the episode was cut here
    arrays = {k: np.concatenate(v) for k, v in out.items()}
    return write_d4rl_hdf5(path, arrays, {"env": env_name})


def tiny_config(dataset_path, run_dir, **sections) -> RunConfig:
    """A run that compiles and trains in seconds on CPU: IQL (no sampling in the TD target),
    2 x 32 networks, chunks of 10 updates, 4 evaluation episodes of 20 steps, EAS over 4 with a
    3-step DPM-Solver chain. These are the sizes of tests/test_experiments.py's TINY too, so
    that a run here and the experiment runner's run of one algorithm and seed count are the same
    programs (compiled once per test session through the persistent compilation cache)."""
    cfg = RunConfig(
        env=EnvSection("hopper", episode_length=20),
        algo=AlgoSection("edp_iql", {"hidden": (32, 32), "batch_size": 32}),
        train=TrainSection(steps=40, chunk=10),
        eval=EvalSection(every=20, episodes=4),
        sampling=dataclasses.replace(RUN_SAMPLING, num_candidates=4, nfe=3),
        dataset_path=None if dataset_path is None else str(dataset_path),
        run_dir=None if run_dir is None else str(run_dir),
        progress=False,
    )
    for name, kw in sections.items():
        value = getattr(cfg, name)
        if name == "algo":  # flat, as on the CLI: the name and fields to set over the above
            kw = dict(kw)
            algo = AlgoSection(kw.pop("name", value.name), {**value.params, **kw})
            cfg = dataclasses.replace(cfg, algo=algo)
        elif dataclasses.is_dataclass(value):
            cfg = dataclasses.replace(cfg, **{name: dataclasses.replace(value, **kw)})
        else:
            cfg = dataclasses.replace(cfg, **{name: kw})
    return cfg


TIMING_KEYS = ("train/iterations_per_s", "eval/seconds", "eval/env_steps_per_s")


def without_timing(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in rows]
