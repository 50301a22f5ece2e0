"""Finding a dataset's file and loading a PATH or NAME into `Transitions` (the names and
where each one's files may live: `catalog`).

Names follow D4RL (without the `-v2` suffix, which is accepted and ignored):
`{hopper,walker2d,halfcheetah}-{random,medium,medium-replay,medium-expert,expert}` and
`antmaze-{umaze,umaze-diverse,medium-play,medium-diverse,large-play,large-diverse}`.

A name is looked up, in this order, in
1. D4RL's directory `~/.d4rl/datasets` (`D4RL_DATASET_DIR`), under D4RL's own file names
   (`hopper_medium_replay-v2.hdf5`, `Ant_maze_big-maze_noisy_multistart_True_...hdf5`) or ours;
2. Minari's root `~/.minari/datasets` (`MINARI_DATASETS_PATH`): `mujoco/<env>/<quality>-vN`,
   `D4RL/antmaze/<maze-variant>-vN`, the highest version found;
3. our cache `~/.cache/mjx_edp` (`MJX_EDP_DATA_DIR`): `<name>.hdf5`, written by the generator,
so a user who already has real D4RL or Minari files uses them directly. When nothing is found,
`generate=True` runs the generator (`mjx_edp.data.generate`, imported lazily).

The env of a file is taken from the name it was asked by, else its metadata (`metadata/env` as
our writer stores it, Minari's `dataset_id` / `env_spec`), else its file name, else its shapes
when they fit one env only (halfcheetah and walker2d share 17/6). Shapes must fit that env.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import logging
import os
import re
from pathlib import Path
from typing import Any

from mjx_edp.data import minari, validate
from mjx_edp.data.catalog import (
    ENVS,
    META_ENV,
    META_MAZE,
    META_NAME,
    DatasetSpec,
    cache_path,
    d4rl_dir,
    dataset_spec,
    datasets,
    minari_dir,
    require_spec,
)
from mjx_edp.data.d4rl import open_hdf5, qlearning_transitions, read_d4rl
from mjx_edp.data.errors import DatasetError
from mjx_edp.data.flat import FlatDataset
from mjx_edp.envs.registry import ANTMAZE_VARIANTS, LOCOMOTION_QUALITIES  # noqa: F401 (re-exported)

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class Located:
    path: Path  # an HDF5 file (d4rl) or a Minari dataset directory
    format: str  # "d4rl" | "minari"
    source: str  # "path" | "d4rl" | "minari" | "generated"
    spec: DatasetSpec | None  # set when asked by name


def detect_format(path: Path) -> str:
    """'minari' for a Minari dataset dir or its main_data.hdf5, 'd4rl' for a flat HDF5 file."""
    if path.is_dir() or path.name == minari.MAIN_FILE:
        minari.main_file(path)  # raises a clear error if it is not one
        return "minari"
    with open_hdf5(path) as f:
        keys = list(f.keys())
    if "observations" not in keys and any(minari.EPISODE_GROUP.fullmatch(k) for k in keys):
        return "minari"
    return "d4rl"


def _minari_candidates(spec: DatasetSpec) -> list[Path]:
    parent = minari_dir() / Path(spec.minari_id).parent
    stem = Path(spec.minari_id).name
    found = []
    if parent.is_dir():
        for p in parent.iterdir():
            m = re.fullmatch(re.escape(stem) + r"-v(\d+)", p.name)
            if m and p.is_dir():
                found.append((int(m.group(1)), p))
    return [p for _, p in sorted(found, reverse=True)]


def _candidates(spec: DatasetSpec, sources: tuple[str, ...]) -> list[tuple[str, Path]]:
    out: list[tuple[str, Path]] = []
    for source in sources:
        if source == "d4rl":
            out += [("d4rl", d4rl_dir() / f) for f in spec.d4rl_files]
        elif source == "minari":
            out += [("minari", p) for p in _minari_candidates(spec)]
            out.append(("minari", minari_dir() / f"{spec.minari_id}-v*"))  # shown when missing
        elif source == "generated":
            out.append(("generated", cache_path(spec.name)))
        else:
            raise ValueError(f"unknown source {source!r}; use d4rl, minari, generated")
    return out


def locate(
    path_or_name: str | os.PathLike,
    *,
    generate: bool = False,
    sources: tuple[str, ...] = ("d4rl", "minari", "generated"),
    generate_options: dict[str, Any] | None = None,
) -> Located:
    """Resolve a path (file or Minari dir) or a dataset name (module doc for the search order);
    `generate_options` go to `generate_dataset` (e.g. backend="c") when it generates."""
    text = os.fspath(path_or_name)
    path = Path(text).expanduser()
    spec = dataset_spec(text) if not path.exists() else None
    if spec is None:
        if not path.exists() and (os.sep in text or path.suffix):
            raise DatasetError(path, None, "file not found", "check the path")
        if not path.exists():
            raise DatasetError(
                path,
                None,
                "no such file, and not a dataset name",
                f"pass an existing file or one of: {', '.join(datasets())}",
            )
        return Located(path, detect_format(path), "path", None)
    tried = _candidates(spec, sources)
    for source, candidate in tried:
        if candidate.exists():
            return Located(candidate, detect_format(candidate), source, spec)
    looked = "; ".join(str(p) for _, p in tried)
    if not generate:
        raise DatasetError(
            cache_path(spec.name),
            None,
            f"dataset '{spec.name}' not found (looked in: {looked}): not generated yet",
            f"run `python -m mjx_edp.data generate {spec.name}`, or put D4RL's "
            f"{spec.d4rl_files[0]} in {d4rl_dir()}",
        )
    log.warning("dataset %s not found (looked in: %s); generating it now", spec.name, looked)
    out = generate_dataset(spec.name, **(generate_options or {}))
    return Located(Path(out), "d4rl", "generated", spec)


def generate_dataset(name: str, **options: Any) -> Path:
    """Generate dataset `name` into `cache_path(name)` with `mjx_edp.data.generate`.

    The generator's contract: `mjx_edp.data.generate.generate_dataset(name, path=..., **options)`
    writes `path` with `d4rl.write_d4rl_hdf5` (metadata `env`, `dataset_name`, `maze`, and its
    provenance) and returns the path.
    """
    spec = require_spec(name)
    try:
        module = importlib.import_module("mjx_edp.data.generate")
    except ModuleNotFoundError as e:
        if e.name != "mjx_edp.data.generate":
            raise  # the generator exists but one of its own imports is missing: show that
        module = None
    generate = getattr(module, "generate_dataset", None)
    if generate is None:
        raise DatasetError(
            cache_path(spec.name),
            None,
            f"dataset '{spec.name}' is not generated yet, and this install has no generator "
            "(mjx_edp.data.generate.generate_dataset)",
            "install a version of mjx_edp that ships mjx_edp/data/generate, or put D4RL's "
            f"{spec.d4rl_files[0]} in {d4rl_dir()}",
        )
    return Path(generate(spec.name, path=cache_path(spec.name), **options))


# --------------------------------------------------------------------------- loading


@dataclasses.dataclass
class Loaded:
    data: FlatDataset
    located: Located
    spec: DatasetSpec | None  # from the name asked, the metadata or the file name
    env: str | None  # key of ENVS, None when it cannot be told

    @property
    def maze(self) -> str | None:
        return self.spec.maze if self.spec else self.data.metadata.get(META_MAZE)


def _spec_from_metadata(meta: dict[str, Any]) -> DatasetSpec | None:
    for key in (META_NAME, "dataset_id"):
        value = meta.get(key)
        if isinstance(value, str):
            # Minari ids: "mujoco/hopper/medium-v0", "D4RL/antmaze/umaze-v1".
            parts = value.split("/")
            candidate = value if len(parts) == 1 else f"{parts[-2]}-{parts[-1]}"
            spec = dataset_spec(candidate)
            if spec:
                return spec
    return None


def _env_from_metadata(meta: dict[str, Any]) -> str | None:
    env = meta.get(META_ENV)
    if isinstance(env, str) and env in ENVS:
        return env
    spec = meta.get("env_spec")
    if isinstance(spec, str):  # Minari stores the gymnasium EnvSpec as a JSON string
        try:
            env_id = str(json.loads(spec).get("id", ""))
        except (json.JSONDecodeError, AttributeError):
            env_id = ""
        low = env_id.lower()
        for env in ENVS.values():
            if low.startswith(env.dataset_prefix):
                return env.name
    return None


def _spec_from_file_name(path: Path) -> DatasetSpec | None:
    for spec in datasets().values():
        if path.name in spec.d4rl_files:
            return spec
    return dataset_spec(path.stem) if path.suffix in (".hdf5", ".h5") else None


def load_flat(path_or_name: str | os.PathLike, *, generate: bool = False, **kw: Any) -> Loaded:
    """Locate, read and check a dataset; tell its env and check that the shapes fit it."""
    located = locate(path_or_name, generate=generate, **kw)
    if located.format == "minari":
        hint = located.spec.env if located.spec else None
        data = minari.read_minari(located.path, env=hint)
    else:
        data = read_d4rl(located.path)
    meta_spec = _spec_from_metadata(data.metadata)
    meta_env = _env_from_metadata(data.metadata) or (meta_spec.env if meta_spec else None)
    spec = located.spec or meta_spec or _spec_from_file_name(located.path)
    env = spec.env if spec else meta_env
    if spec and meta_env and meta_env != spec.env:
        raise DatasetError(
            data.path,
            META_ENV if META_ENV in data.metadata else "dataset_id",
            f"says env '{meta_env}' but the dataset was asked for as '{spec.name}' (env '{spec.env}')",
            "use the right file for that name",
        )
    if env is None:
        fits = [e for e in ENVS.values() if (e.obs_dim, e.act_dim) == (data.obs_dim, data.act_dim)]
        if len(fits) == 1:
            env = fits[0].name
            data.notes.append(f"env '{env}' inferred from shapes {data.obs_dim}/{data.act_dim}")
    if env is not None:
        e = ENVS[env]
        validate.check_env(data, env, e.obs_dim, e.act_dim)
    return Loaded(data, located, spec, env)


def load_transitions(
    path_or_name: str | os.PathLike, *, timeouts: str = "auto", generate: bool = True, **kw: Any
):
    """PATH or NAME -> numpy `Transitions` (D4RL's q-learning convention, `d4rl` module doc).

    Follow with `dataset.prepare_for_training` and `dataset.to_device`.
    """
    loaded = load_flat(path_or_name, generate=generate, **kw)
    transitions = qlearning_transitions(loaded.data, timeouts)
    for note in loaded.data.notes:
        log.info("%s: %s", loaded.data.path, note)
    return transitions
