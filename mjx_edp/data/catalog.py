"""The dataset catalog: every dataset name the envs register (`EnvSpec.datasets`), the file names
each may have in D4RL's and Minari's directories, and where the generator caches it. Pure names
and paths: the generator (`data.generate`) and the loader (`data.registry`) both read it, so
neither imports the other's module for them."""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path

from mjx_edp.data.errors import DatasetError
from mjx_edp.envs.spec import SPECS, EnvSpec

# The envs' own registrations (`mjx_edp.envs.registry`): shapes, episode ends, dataset names.
ENVS: dict[str, EnvSpec] = SPECS
# D4RL's antmaze-v2 files, named after the maze and the collection flags.
_ANTMAZE_D4RL_FILE = {
    "umaze": "Ant_maze_u-maze_noisy_multistart_False_multigoal_False_sparse_fixed.hdf5",
    "umaze-diverse": "Ant_maze_u-maze_noisy_multistart_True_multigoal_True_sparse_fixed.hdf5",
    "medium-play": "Ant_maze_big-maze_noisy_multistart_True_multigoal_False_sparse_fixed.hdf5",
    "medium-diverse": "Ant_maze_big-maze_noisy_multistart_True_multigoal_True_sparse_fixed.hdf5",
    "large-play": "Ant_maze_hardest-maze_noisy_multistart_True_multigoal_False_sparse_fixed.hdf5",
    "large-diverse": "Ant_maze_hardest-maze_noisy_multistart_True_multigoal_True_sparse_fixed.hdf5",
}
# Metadata keys our writer's callers (the generator) store, read back here.
META_ENV, META_NAME, META_MAZE = "env", "dataset_name", "maze"


@dataclasses.dataclass(frozen=True)
class DatasetSpec:
    name: str  # "hopper-medium-replay", "antmaze-large-play"
    env: str  # key of ENVS
    maze: str | None  # "umaze" | "medium" | "large" for ant_maze
    d4rl_files: tuple[str, ...]  # file names to look for in D4RL's directory
    minari_id: str  # without version: "mujoco/hopper/medium-replay", "D4RL/antmaze/umaze"

    @property
    def env_spec(self) -> EnvSpec:
        return ENVS[self.env]


def _make_specs() -> dict[str, DatasetSpec]:
    specs = {}
    for env in ENVS.values():
        for name in env.datasets:
            variant = name.removeprefix(f"{env.dataset_prefix}-")
            if env.has_maze:  # antmaze-v2: "{maze}[-{goals}]", files named after the maze
                files = (_ANTMAZE_D4RL_FILE[variant], f"{name}-v2.hdf5", f"{name}.hdf5")
                maze = variant.split("-")[0]
                minari_id = f"D4RL/{env.dataset_prefix}/{variant}"
            else:
                d4rl_file = f"{env.name}_{variant.replace('-', '_')}-v2.hdf5"  # D4RL's download
                files, maze = (d4rl_file, f"{name}-v2.hdf5", f"{name}.hdf5"), None
                minari_id = f"mujoco/{env.name}/{variant}"
            specs[name] = DatasetSpec(name, env.name, maze, files, minari_id)
    return specs


_BUILT: dict[tuple[int, ...], dict[str, DatasetSpec]] = {}


def datasets() -> dict[str, DatasetSpec]:
    """Every registered env's datasets by name, in registration order; rebuilt when an env is
    registered later (a user's module), so its datasets are names like the built-in ones."""
    key = tuple(id(e) for e in ENVS.values())
    if key not in _BUILT:
        _BUILT.clear()
        _BUILT[key] = _make_specs()
    return _BUILT[key]


def dataset_spec(name: str) -> DatasetSpec | None:
    """The spec of a D4RL-style name ('hopper-medium', 'hopper-medium-v2', 'hopper_medium-v2')."""
    specs, key = datasets(), re.sub(r"-v\d+$", "", name.strip().lower())
    return specs.get(key) or specs.get(key.replace("_", "-"))  # a registered name may hold "_"


def d4rl_dir() -> Path:
    return Path(os.environ.get("D4RL_DATASET_DIR") or "~/.d4rl/datasets").expanduser()


def minari_dir() -> Path:
    return Path(os.environ.get("MINARI_DATASETS_PATH") or "~/.minari/datasets").expanduser()


def cache_dir() -> Path:
    return Path(os.environ.get("MJX_EDP_DATA_DIR") or "~/.cache/mjx_edp").expanduser()


def require_spec(name: str) -> DatasetSpec:
    spec = dataset_spec(name)
    if spec is None:
        raise DatasetError(
            None, None, f"unknown dataset name {name!r}", f"use one of: {', '.join(datasets())}"
        )
    return spec


def cache_path(name: str) -> Path:
    """Where the generator writes dataset `name` (the canonical name, D4RL layout)."""
    spec = require_spec(name)
    return cache_dir() / f"{spec.name}.hdf5"
