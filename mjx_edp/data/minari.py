"""Minari datasets (HDF5 storage) read with h5py alone — the `minari` package is not needed.

Layout (Minari 0.4–0.5): `<root>/<namespace>/<name>-vN/data/main_data.hdf5` next to
`data/metadata.json`; one group `episode_{i}` per episode holding `observations` (T+1 rows: the
last is the state after the final step), `actions`, `rewards` (float64), `terminations`,
`truncations` (T rows each) and `infos` (often empty; ignored here).

Episodes are flattened into D4RL's layout (`d4rl.FlatDataset`) with `next_observations` taken
from the same episode's rows 1..T, so no transition is lost at a truncation: `qlearning_transitions`
then keeps truncated steps with `timeout = 1`. Groups are ordered by episode number, not by name
(h5py lists `episode_10` before `episode_2`).

Dict observations (goal-conditioned envs): the `observation` entry is used and the goal entries
are left out, as D4RL does (its policies do not observe the goal). For ant-maze, Minari's
`observation` lacks the torso x, y that D4RL's 29-dim observation starts with; they are Minari's
`achieved_goal`, so it is put in front to rebuild D4RL's layout. Both are recorded in `notes`.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from mjx_edp.data import validate
from mjx_edp.data.d4rl import open_hdf5, read_array
from mjx_edp.data.errors import DatasetError
from mjx_edp.data.flat import FlatDataset
from mjx_edp.envs.spec import SPECS

MAIN_FILE = "main_data.hdf5"
METADATA_FILE = "metadata.json"
EPISODE_GROUP = re.compile(r"episode_(\d+)")
# Our names for Minari's per-episode keys (errors report the Minari key).
_MINARI_KEY = {
    "observations": "observations",
    "next_observations": "observations",
    "actions": "actions",
    "rewards": "rewards",
    "terminals": "terminations",
    "timeouts": "truncations",
}


def main_file(path: str | os.PathLike) -> Path:
    """`main_data.hdf5` of a Minari dataset given its directory, its `data/` dir, or the file."""
    path = Path(path)
    for candidate in (path / "data" / MAIN_FILE, path / MAIN_FILE, path):
        if candidate.is_file() and candidate.name == MAIN_FILE:
            return candidate
    raise DatasetError(
        path,
        None,
        f"not a Minari dataset: no data/{MAIN_FILE} found",
        "pass `<root>/<namespace>/<name>-vN` (Minari's hdf5 storage) or a D4RL .hdf5 file",
    )


def read_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """`metadata.json` beside `main_data.hdf5` (or one level up); {} when there is none."""
    main = main_file(path)
    for candidate in (main.parent / METADATA_FILE, main.parent.parent / METADATA_FILE):
        if candidate.is_file():
            try:
                meta = json.loads(candidate.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError) as e:
                raise DatasetError(
                    candidate, None, f"is not valid JSON ({e})", "restore the file"
                ) from None
            if not isinstance(meta, dict):
                raise DatasetError(candidate, None, "is not a JSON object", "restore the file")
            return meta
    return {}


def is_antmaze(metadata: dict[str, Any]) -> bool:
    text = f"{metadata.get('dataset_id', '')} {metadata.get('env_spec', '')}".lower()
    return "antmaze" in text


def read_minari(path: str | os.PathLike, env: str | None = None) -> FlatDataset:
    """Read a Minari dataset into a checked `FlatDataset` with `next_observations` and
    `episode_ends`. `env` ('ant_maze', ...) only matters for dict observations (module doc)."""
    main = main_file(path)
    metadata = read_metadata(main)
    if metadata.get("data_format", "hdf5") != "hdf5":
        raise DatasetError(
            main.parent / METADATA_FILE,
            "data_format",
            f"is {metadata['data_format']!r}; only hdf5 is read",
            "re-create the dataset with Minari's data_format='hdf5'",
        )
    antmaze = SPECS[env].goal_conditioned if env in SPECS else env is None and is_antmaze(metadata)
    notes: list[str] = []
    with open_hdf5(main) as f:
        names = sorted(
            (k for k in f.keys() if EPISODE_GROUP.fullmatch(k)), key=lambda k: int(k[8:])
        )
        if not names:
            raise DatasetError(
                main, "episode_0", "missing: the file holds no episode_* groups", _fix()
            )
        episodes = [_read_episode(f, main, name, antmaze, notes) for name in names]
    lengths = np.array([len(ep["actions"]) for ep in episodes])
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    ends = np.zeros(int(lengths.sum()), dtype=bool)
    ends[starts + lengths - 1] = True
    cat = {k: np.concatenate([ep[k] for ep in episodes]) for k in episodes[0]}
    unflagged = ~(cat["terminals"][ends] | cat["timeouts"][ends])
    if unflagged.any():
        # Minari closes episodes at a termination or truncation; an episode that ends on neither
        # (collection stopped) is a time cut for our purposes: its next state is still stored.
        cat["timeouts"][np.flatnonzero(ends)[unflagged]] = True
        notes.append(
            f"{int(unflagged.sum())} episodes end with neither termination nor truncation: marked as timeouts"
        )

    def locate(key: str, row: int) -> tuple[str, int]:
        e = int(np.searchsorted(starts, row, side="right")) - 1
        local = row - int(starts[e]) + (key == "next_observations")
        return f"{names[e]}/{_MINARI_KEY.get(key, key)}", local

    data = FlatDataset(
        path=str(main),
        format="minari",
        observations=cat["observations"],
        actions=cat["actions"],
        rewards=cat["rewards"],
        terminals=cat["terminals"],
        timeouts=cat["timeouts"],
        next_observations=cat["next_observations"],
        metadata=metadata,
        episode_ends=ends,
        notes=list(dict.fromkeys(notes)),  # one note per kind, not per episode
    )
    return validate.check_flat(data, locate)


def _fix() -> str:
    return "re-create the dataset with Minari, or regenerate it (`python -m mjx_edp.data generate NAME`)"


def _read_episode(
    f: h5py.File, path: Path, name: str, antmaze: bool, notes: list[str]
) -> dict[str, np.ndarray]:
    group = f[name]
    if not isinstance(group, h5py.Group):
        raise DatasetError(path, name, "is an array, expected an episode group", _fix())
    obs = _observations(group, path, name, antmaze, notes)
    actions = _array(group, path, name, "actions")
    steps = actions.shape[0] if actions.ndim else 0
    if steps == 0:
        raise DatasetError(path, f"{name}/actions", "has no steps (empty episode)", _fix())
    if obs.shape[0] != steps + 1:
        raise DatasetError(
            path,
            f"{name}/observations",
            f"has {obs.shape[0]} rows, expected {steps + 1} (T+1 for {steps} actions)",
            _fix(),
        )
    out = {"observations": obs[:-1], "next_observations": obs[1:], "actions": actions}
    for ours, theirs in (
        ("rewards", "rewards"),
        ("terminals", "terminations"),
        ("timeouts", "truncations"),
    ):
        value = _array(group, path, name, theirs)
        if value.ndim == 2 and value.shape[1] == 1:
            value = value[:, 0]
        if value.shape != (steps,):
            raise DatasetError(
                path, f"{name}/{theirs}", f"has shape {value.shape}, expected ({steps},)", _fix()
            )
        out[ours] = value
    return out


def _array(group: h5py.Group, path: Path, name: str, key: str) -> np.ndarray:
    node = group.get(key)
    if isinstance(node, h5py.Group):
        raise DatasetError(
            path,
            f"{name}/{key}",
            f"is a dict space (keys: {sorted(node.keys())}); only Box spaces are read",
            "flatten the space (gymnasium.wrappers.FlattenObservation) before collecting",
        )
    return read_array(group, path, key)


def _observations(
    group: h5py.Group, path: Path, name: str, antmaze: bool, notes: list[str]
) -> np.ndarray:
    node = group.get("observations")
    if not isinstance(node, h5py.Group):
        return read_array(group, path, "observations")
    keys = sorted(node.keys())
    if "observation" not in keys:
        raise DatasetError(
            path,
            f"{name}/observations",
            f"is a dict without an 'observation' entry (keys: {keys})",
            "flatten the observation space (gymnasium.wrappers.FlattenObservation) before collecting",
        )
    obs = read_array(node, path, "observation")
    used = ["observation"]
    if antmaze and "achieved_goal" in keys:
        xy = read_array(node, path, "achieved_goal")
        if xy.ndim == 2 and xy.shape[1] == 2 and xy.shape[0] == obs.shape[0]:
            notes.append(
                "ant-maze dict observations: used [achieved_goal (x, y), observation] (D4RL's 29-dim layout)"
            )
            obs = np.concatenate([xy, obs], axis=1)
            used.append("achieved_goal")
    left_out = [k for k in keys if k not in used]
    if left_out:
        notes.append(
            f"dict observations: left out {left_out} (the goal is not observed, as in D4RL)"
        )
    return obs
