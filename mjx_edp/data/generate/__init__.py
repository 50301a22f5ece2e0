"""Regenerating D4RL-style datasets in our MJX envs (D4RL's recipe, Fu et al. 2020).

    python -m mjx_edp.data generate hopper-random --transitions 10000
    generate_dataset("hopper-random", path=..., transitions=10_000, seed=0)

Recipes, by dataset quality:
- `random`: uniform actions in [-1, 1].
- `medium` / `expert`: the committed behaviour policy `policies/{env}-medium.npz` /
  `{env}-expert.npz` (tanh-Gaussian MLP, actions sampled), trained by `train_behaviour`.
- `medium-replay`: Brax's SAC keeps its replay buffer inside the compiled program, so the buffer
  is *reconstructed*: every snapshot the training run saved up to the medium one
  (`policies/{env}-replay.json`) collects a share of the data proportional to the environment
  steps during which it was the acting policy (from its step to the next snapshot's). This is
  the data distribution of the run until medium level, re-sampled, not the original samples.
- `medium-expert`: `medium` then `expert` (each half of the size), concatenated.
- ant-maze: the goal-reaching controller `policies/antmaze-controller.npz` driven by the BFS
  waypoint planner, action noise 0.2, 1000-step episodes, goals per `goal_mode`, multi-start
  except plain umaze, rewards/terminals relabelled against the evaluation goal (`antmaze.py`).

Sizes default to D4RL's (`DEFAULT_SIZES`); `transitions=` makes smaller ones. Output: D4RL
layout via `write_d4rl_hdf5` (atomic), with provenance under `metadata/`. On CPU the envs run
MuJoCo C physics (`backend="c"`), on an accelerator MJX; the choice is recorded.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import logging
import os
import re
import subprocess
import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from mjx_edp.data import catalog
from mjx_edp.data.errors import DatasetError

log = logging.getLogger(__name__)

GENERATOR_VERSION = "1"
DEFAULT_SIZES = {
    "random": 1_000_000,
    "medium": 1_000_000,
    "expert": 1_000_000,
    "medium-expert": 2_000_000,
    "antmaze": 1_000_000,
}
# D4RL's medium-replay sizes: the replay buffers of its runs until medium level.
MEDIUM_REPLAY_SIZES = {"hopper": 400_000, "walker2d": 300_000, "halfcheetah": 202_000}
CONTROLLER_STEM = "antmaze-controller"
TRAIN_STEPS = {"hopper": 3_000_000, "walker2d": 5_000_000, "halfcheetah": 5_000_000}


def default_backend() -> str:
    import jax

    return "c" if jax.default_backend() == "cpu" else "mjx"


def default_num_envs(backend: str) -> int:
    """Parallel lanes: 64 is the CPU sweet spot (batch 32-64 on 2 cores, measured 2026-12-14;
    larger batches got slower per step); an accelerator wants thousands, but each lane's
    unfinished last episode is dropped, so more lanes also waste more steps."""
    return 64 if backend == "c" else 1024


def device_name() -> str:
    import jax

    return f"{device_label(jax.devices()[0])} x{jax.device_count()}"


def device_label(d) -> str:
    return f"{d.platform}:{getattr(d, 'device_kind', d.platform)}"


# x86 vector instruction sets in XLA's `--xla_cpu_max_isa` names, narrowest first.
_ISAS = ("SSE4_2", "AVX", "AVX2", "AVX512")
_ISA_FLAGS = {"SSE4_2": "sse4_2", "AVX": "avx", "AVX2": "avx2", "AVX512": "avx512f"}


def cpu_isa(cpu_flags: str | None = None, xla_flags: str | None = None) -> str:
    """The widest vector instruction set XLA's CPU compiler uses here: the CPU's (Linux
    /proc/cpuinfo), capped by `--xla_cpu_max_isa` in XLA_FLAGS. A CPU policy's actions differ
    in their last bits from one instruction set to another (FMA, vector width), and the chaotic
    episodes make those bits another sample of the recipe: hopper-medium has 2914 episodes in
    docs/datasets.md, 2902 generated with AVX2, 2913 with AVX or SSE4_2 (docs/datasets.md,
    "Samples and CPUs"). Recorded with every generated dataset; "" where unknown (not x86)."""
    if cpu_flags is None:
        try:
            text = Path("/proc/cpuinfo").read_text()
        except OSError:
            text = ""
        line = next((ln for ln in text.splitlines() if ln.startswith("flags")), "")
        cpu_flags = line.partition(":")[2]
    have = set(cpu_flags.split())
    found = [isa for isa in _ISAS if _ISA_FLAGS[isa] in have]
    if not found:
        return ""
    isa = found[-1]
    xla_flags = os.environ.get("XLA_FLAGS", "") if xla_flags is None else xla_flags
    cap = re.search(r"--xla_cpu_max_isa=(\w+)", xla_flags)
    if cap and cap.group(1).upper() in _ISAS:
        isa = min(isa, cap.group(1).upper(), key=_ISAS.index)
    return isa


def policy_device(backend: str):
    """Where a recipe's policy runs: with MuJoCo C physics (`c`) always on the CPU, so that
    `c` data is the same on a GPU machine as on a CPU one. The episodes are chaotic: a GPU
    matmul's last-bit differences in the behaviour MLP's actions gave a different sample of the
    same recipe (walker2d-medium: 2610 episodes on an H200 vs 2650 on the CPU, 2026-12-16);
    on the CPU the physics callback also needs no device-host copy per step."""
    import jax

    return jax.devices("cpu")[0] if backend == "c" else jax.devices()[0]


def policy_isa(backend: str) -> str:
    """`cpu_isa()` where the recipe's policy runs on the CPU, else "" (a GPU's arithmetic)."""
    return cpu_isa() if policy_device(backend).platform == "cpu" else ""


def train_behaviour_command(
    env: str, steps: int | None = None, out: str = "mjx_edp/data/generate/policies"
) -> str:
    return (
        f"python -m mjx_edp.data.generate.train_behaviour {env} "
        f"--steps {steps or TRAIN_STEPS[env]} --expert best --out {out}"
    )


def train_controller_command() -> str:
    return (
        "python -m mjx_edp.data.generate.train_antmaze --steps 10000000 "
        "--checkpoint-dir runs/ppo-antmaze --out mjx_edp/data/generate/policies"
    )


def quality_of(name: str) -> tuple[str, str]:
    spec = catalog.dataset_spec(name)
    if spec is None:
        raise DatasetError(None, None, f"unknown dataset name {name!r}")
    return spec.env, spec.name.removeprefix(f"{spec.env_spec.dataset_prefix}-")


def default_size(name: str) -> int:
    env, quality = quality_of(name)
    if _maze_recipe(env):
        return DEFAULT_SIZES["antmaze"]
    if quality == "medium-replay":
        return MEDIUM_REPLAY_SIZES[env]
    return DEFAULT_SIZES[quality]


def _maze_recipe(env: str) -> bool:
    """Maze datasets are collected by the goal-reaching controller (`_antmaze`), the others by
    the behaviour policies of their quality (`_locomotion`)."""
    return catalog.ENVS[env].has_maze


def chunk_steps_for(n: int, num_envs: int) -> int:
    """Scan length per compiled chunk: short for small datasets (less overshoot), 1000 for big
    ones. It changes only how often the progress bar moves, never the data."""
    return int(min(1000, max(64, -(-n // (8 * num_envs)))))


def name_seed(name: str, seed: int) -> int:
    """Distinct streams per dataset for the same user seed."""
    return (zlib.crc32(name.encode()) + 1_000_003 * int(seed)) % (2**31 - 1)


def required_policies(name: str) -> list[tuple[Path, str]]:
    """(policy file, command that trains it) for every file dataset `name` needs."""
    from mjx_edp.data.generate import policy

    env, quality = quality_of(name)
    if _maze_recipe(env):
        return [(policy.policy_path(CONTROLLER_STEM), train_controller_command())]
    cmd = train_behaviour_command(env)
    if quality == "random":
        return []
    if quality == "medium-replay":
        return [(policy.policy_dir() / f"{env}-replay.json", cmd)]
    parts = ("medium", "expert") if quality == "medium-expert" else (quality,)
    return [(policy.policy_path(f"{env}-{q}"), cmd) for q in parts]


def check_policies(name: str) -> None:
    for path, cmd in required_policies(name):
        if not path.exists():
            raise DatasetError(
                path,
                None,
                f"dataset '{name}' needs the behaviour policy file {path.name}, which is missing",
                f"train it (GPU recommended): `{cmd}`",
            )


# --------------------------------------------------------------------------- recipes


def _env(env_name: str, backend: str, **overrides):
    from mjx_edp import envs

    return envs.make(env_name, backend=backend, **overrides)


_COLLECTORS: dict[tuple, Any] = {}


def _collector(env, kind: str, n: int, num_envs: int):
    """One compiled collector per (env config, policy kind, batch, chunk), reused in-process:
    medium, expert and every replay snapshot share it (only the params differ)."""
    from mjx_edp.data.generate import antmaze, collector, policy

    chunk = chunk_steps_for(n, num_envs)
    key = (
        env.unwrapped.name,
        env.unwrapped.backend,  # c and MJX programs live on different devices (`policy_device`)
        json.dumps(_env_config(env), sort_keys=True),
        kind,
        num_envs,
        chunk,
    )
    if key not in _COLLECTORS:
        if kind == "uniform":
            fn, observe = collector.uniform_policy(env.action_size), collector.default_observe
        elif kind == "mlp":
            fn, observe = policy.sample_action, collector.default_observe
        else:  # "antmaze"
            planner = antmaze.Planner.for_maze(env.unwrapped.config.maze)
            fn = antmaze.make_collection_policy(planner, policy.sample_action)
            observe = antmaze.observe_with_goal
        _COLLECTORS[key] = collector.Collector(
            env, fn, num_envs=num_envs, chunk_steps=chunk, observe=observe
        )
    return _COLLECTORS[key]


def _env_config(env) -> dict[str, Any]:
    return dataclasses.asdict(env.unwrapped.config)


def _locomotion(name, env_name, quality, n, seed, num_envs, backend, progress, overrides):
    from mjx_edp.data.generate import policy

    env = _env(env_name, backend, **overrides)
    provenance: dict[str, Any] = {"env_config": json.dumps(_env_config(env))}
    if quality == "random":
        col = _collector(env, "uniform", n, num_envs)
        data = col.run(None, n, name_seed(name, seed), progress=progress, desc=name)
        provenance["policy"] = "uniform"
        return data, provenance
    if quality in ("medium", "expert"):
        params, prov = policy.load_policy(
            policy.policy_path(f"{env_name}-{quality}"),
            train_command=train_behaviour_command(env_name),
        )
        col = _collector(env, "mlp", n, num_envs)
        data = col.run(params, n, name_seed(name, seed), progress=progress, desc=name)
        provenance["policy"] = {
            "file": f"{env_name}-{quality}.npz",
            "sha256": prov["sha256"],
            "provenance": json.dumps(prov),
        }
        return data, provenance
    if quality == "medium-expert":
        parts, prov, reused = [], {}, []
        for i, q in enumerate(("medium", "expert")):
            size = n // 2 if i == 0 else n - n // 2
            part = f"{env_name}-{q}"
            cached = _cached_part(part, size, seed, num_envs, backend, provenance["env_config"])
            if cached is not None:
                d, p = cached
                reused.append(part)
            else:
                d, p = _locomotion(
                    part, env_name, q, size, seed, num_envs, backend, progress, overrides
                )
            parts.append(d)
            prov[q] = p["policy"]
        keys = [k for k in parts[0] if all(k in p for p in parts)]
        data = {k: np.concatenate([p[k] for p in parts]) for k in keys}
        provenance["policy"] = prov
        provenance["note"] = "medium then expert, each generated as its own dataset with this seed"
        if reused:
            provenance["reused_from_cache"] = ", ".join(reused)
        return data, provenance
    if quality == "medium-replay":
        return _medium_replay(name, env, env_name, n, seed, num_envs, progress, provenance)
    raise ValueError(quality)


def _cached_part(name, n, seed, num_envs, backend, env_config):
    """(arrays, provenance) of dataset `name` from our cache when that file is exactly what
    generating it here would produce (generator version, seed, size, lanes, backend, policy
    device, env config and policy file), else None: medium-expert then costs only the half that
    is not there yet (`scripts/gpu/run_cells.sh` generates the halves in parallel first)."""
    from mjx_edp.data.d4rl import open_hdf5, read_d4rl, read_metadata
    from mjx_edp.data.generate import policy

    path = catalog.cache_path(name)
    if not path.is_file():
        return None
    want = {
        "generator/version": GENERATOR_VERSION,
        "generator/seed": int(seed),
        "generator/transitions": int(n),
        "generator/num_envs": int(num_envs),
        "generator/backend": backend,
        "generator/policy_device": device_label(policy_device(backend)),
        "generator/policy_isa": policy_isa(backend),
        "provenance/env_config": env_config,
        "provenance/policy/sha256": policy.sha256(policy.policy_path(name)),
    }
    try:
        with open_hdf5(path) as f:
            meta = read_metadata(f, path)
        if any(meta.get(k) != v for k, v in want.items()):
            return None
        flat = read_d4rl(path)
    except (DatasetError, OSError, KeyError):
        return None
    arrays = {
        "observations": flat.observations,
        "actions": flat.actions,
        "rewards": flat.rewards,
        "terminals": flat.terminals,
        "timeouts": flat.timeouts,
        **flat.infos,
    }
    if flat.next_observations is not None:
        arrays["next_observations"] = flat.next_observations
    prov = {
        "file": f"{name}.npz",
        "sha256": meta["provenance/policy/sha256"],
        "provenance": meta.get("provenance/policy/provenance", ""),
    }
    log.info("medium-expert: reusing the cached %s (%d transitions) as its half", name, n)
    return arrays, {"policy": prov}


def replay_shares(steps: list[int], n: int) -> list[int]:
    """Rows per snapshot, proportional to the env steps each stands for: snapshot k (saved at
    `steps[k]`) represents the policy that acted from `steps[k-1]` (0 for the first) to it."""
    prev = [0, *steps[:-1]]
    used = np.array([max(s - p, 0) for s, p in zip(steps, prev, strict=True)], np.float64)
    if used.sum() <= 0:
        used = np.ones(len(steps))
    raw = used / used.sum() * n
    counts = np.floor(raw).astype(int)
    for i in np.argsort(-(raw - counts), kind="stable")[: n - counts.sum()]:
        counts[i] += 1
    return counts.tolist()


def _medium_replay(name, env, env_name, n, seed, num_envs, progress, provenance):
    from mjx_edp.data.generate import policy

    manifest_path = policy.policy_dir() / f"{env_name}-replay.json"
    manifest = json.loads(manifest_path.read_text())
    snaps = manifest["snapshots"]  # [{"file", "step"}], ordered by step, the last is medium
    counts = replay_shares([s["step"] for s in snaps], n)
    col = _collector(env, "mlp", n, num_envs)
    parts, used = [], []
    for i, (snap, count) in enumerate(zip(snaps, counts, strict=True)):
        if count == 0:
            continue
        params, prov = policy.load_policy(
            policy.policy_dir() / snap["file"], train_command=train_behaviour_command(env_name)
        )
        seed_i = name_seed(f"{name}/{i}", seed)
        parts.append(col.run(params, count, seed_i, progress=progress, desc=f"{name} [{i}]"))
        used.append({"file": snap["file"], "step": snap["step"], "rows": count, **prov})
    data = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    # A part cut mid-episode would run into the next part's first episode: mark the cut as a
    # timeout (the episode was cut, not terminated; its true next obs is stored).
    stop = 0
    for p in parts[:-1]:
        stop += len(p["rewards"])
        if not (data["terminals"][stop - 1] or data["timeouts"][stop - 1]):
            data["timeouts"][stop - 1] = True
    provenance["policy"] = {
        "manifest": manifest_path.name,
        "manifest_sha256": policy.sha256(manifest_path),
        "snapshots": json.dumps(used),
    }
    provenance["note"] = (
        "reconstructed replay buffer: each snapshot up to medium re-collects rows in proportion "
        "to the env steps it acted during training; parts cut mid-episode end with a timeout"
    )
    return data, provenance


def _antmaze(name, variant, n, seed, num_envs, backend, progress, overrides):
    from mjx_edp.data.generate import antmaze, policy

    maze = variant.split("-")[0]
    kind = variant.split("-")[1] if "-" in variant else "eval"
    goal_mode = {"eval": "eval", "play": "play", "diverse": "diverse"}[kind]
    start_mode = "fixed" if variant == "umaze" else "multi"
    env = _env(
        "ant_maze",
        backend,
        maze=maze,
        goal_mode=goal_mode,
        start_mode=start_mode,
        terminate_at_goal=False,
        episode_length=1000,
        **overrides,
    )
    params, prov = policy.load_policy(
        policy.policy_path(CONTROLLER_STEM), train_command=train_controller_command()
    )
    col = _collector(env, "antmaze", n, num_envs)
    data = col.run(params, n, name_seed(name, seed), progress=progress, desc=name)
    goal = env.unwrapped.eval_goal_cell_xy
    data["rewards"], data["terminals"] = antmaze.relabel(data["next_observations"], goal)
    return data, {
        "env_config": json.dumps(_env_config(env)),
        "policy": {"file": f"{CONTROLLER_STEM}.npz", "sha256": prov["sha256"]},
        "relabel_goal": np.asarray(goal, np.float64),
        "note": "rewards/terminals relabelled: 1 where ||next_obs[:2] - relabel_goal|| <= 0.5 "
        "(the evaluation goal cell's centre); episodes end only at timeouts",
    }


def _git_revision() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).parent,
            timeout=5,
        )
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def generate_arrays(
    name: str,
    *,
    transitions: int | None = None,
    seed: int = 0,
    num_envs: int | None = None,
    backend: str | None = None,
    progress: bool = True,
    env_overrides: dict[str, Any] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays and metadata of dataset `name`, without writing anything."""
    import jax

    spec = catalog.dataset_spec(name)
    if spec is None:
        raise DatasetError(None, None, f"unknown dataset name {name!r}")
    check_policies(spec.name)
    env_name, quality = quality_of(spec.name)
    n = int(transitions or default_size(spec.name))
    backend = backend or default_backend()
    num_envs = int(num_envs or default_num_envs(backend))
    overrides = dict(env_overrides or {})
    device = policy_device(backend)
    t0 = time.perf_counter()
    with jax.default_device(device):
        if _maze_recipe(env_name):
            data, prov = _antmaze(
                spec.name, quality, n, seed, num_envs, backend, progress, overrides
            )
        else:
            data, prov = _locomotion(
                spec.name, env_name, quality, n, seed, num_envs, backend, progress, overrides
            )
    meta = {
        catalog.META_ENV: spec.env,
        catalog.META_NAME: spec.name,
        catalog.META_MAZE: spec.maze,
        "generator": {
            "version": GENERATOR_VERSION,
            "seed": int(seed),
            "stream_seed": name_seed(spec.name, seed),
            "transitions": n,
            "num_envs": int(num_envs),
            "backend": backend,
            "device": device_name(),
            "policy_device": device_label(device),
            "policy_isa": policy_isa(backend),
            "git_revision": _git_revision(),
            "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(),
            "seconds": round(time.perf_counter() - t0, 3),
        },
        "provenance": prov,
    }
    return data, meta


def generate_dataset(name: str, path: str | Path | None = None, **options: Any) -> Path:
    """Generate dataset `name` and write it to `path` (default `catalog.cache_path(name)`)."""
    from mjx_edp.data.d4rl import write_d4rl_hdf5

    path = Path(path) if path is not None else catalog.cache_path(name)
    data, meta = generate_arrays(name, **options)
    write_d4rl_hdf5(path, data, meta)
    log.warning("wrote %s (%d transitions)", path, len(data["rewards"]))
    return path


__all__ = [
    "DEFAULT_SIZES",
    "check_policies",
    "default_size",
    "generate_arrays",
    "generate_dataset",
    "required_policies",
]
