"""D4RL's flat HDF5 layout: reading, writing, and `qlearning_dataset`'s transition convention.

Layout (D4RL v2, Fu et al. 2020): one row per environment step, keys `observations` (N, obs_dim),
`actions` (N, act_dim), `rewards` (N,), `terminals` (N,) bool, `timeouts` (N,) bool, optional
`next_observations` (N, obs_dim), `infos/qpos`, `infos/qvel`, `infos/goal`, and `metadata/*`.
`FlatDataset` holds that layout in numpy; the Minari reader produces the same class.

Transition convention (D4RL's `qlearning_dataset`): row i becomes (s_i, a_i, r_i, s'_i) with
s'_i = observations[i+1]. A row whose `timeouts[i]` is set is the last step of an episode cut by
the time limit; observations[i+1] then belongs to the *next* episode, so D4RL drops the row, and
the final row is dropped because it has no successor. We choose per file (`timeouts=`):

- `"drop"`: D4RL's rows exactly — every row with `timeouts[i]` set is removed, and (only when
  `next_observations` is absent) the final row too. s'_i comes from `next_observations` when the
  file has them (identical to observations[i+1] except right after a terminal, where D4RL's value
  is the next episode's first state, which the (1 - terminal) factor ignores anyway). The
  `timeout` field is then all zero: those rows are gone.
- `"keep"`: needs `next_observations` (the true s' of the cut step is stored). Timeout rows are
  kept with `timeout = 1`, `terminal = 0` (unless the file also set the terminal), so a learner
  bootstraps through them as it should: a time limit is not a terminal. Nothing is dropped.
- `"auto"` (default): `"keep"` when `next_observations` exist, else `"drop"`.

Every row removed is counted in `notes`; nothing is dropped silently.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from mjx_edp.data import validate
from mjx_edp.data.errors import DatasetError
from mjx_edp.data.flat import FlatDataset

REQUIRED_KEYS = ("observations", "actions", "rewards", "terminals", "timeouts")
INFO_KEYS = ("infos/qpos", "infos/qvel", "infos/goal")
TIMEOUT_MODES = ("auto", "drop", "keep")
FORMAT_TAG = "mjx_edp-d4rl-v1"  # written to metadata/format by `write_d4rl_hdf5`

_FIX_REGENERATE = "re-download or regenerate the file (`python -m mjx_edp.data generate NAME`)"


# --------------------------------------------------------------------------- HDF5 access


@contextlib.contextmanager
def open_hdf5(path: str | os.PathLike) -> Iterator[h5py.File]:
    """Open an HDF5 file for reading, turning every failure into a `DatasetError`."""
    path = Path(path)
    if not path.exists():
        raise DatasetError(path, None, "file not found", "check the path, or " + _FIX_REGENERATE)
    if not path.is_file():
        raise DatasetError(
            path, None, "is not a file", "pass an .hdf5 file or a Minari dataset dir"
        )
    if path.stat().st_size == 0:
        raise DatasetError(path, None, "file is empty (0 bytes)", _FIX_REGENERATE)
    try:
        f = h5py.File(path, "r")
    except OSError as e:  # h5py reports a bad signature / truncation as OSError
        raise DatasetError(path, None, f"not a readable HDF5 file ({e})", _FIX_REGENERATE) from None
    with f:
        yield f


def read_array(f: h5py.Group, path: str | os.PathLike, key: str) -> np.ndarray:
    """`f[key]` as a numpy array; a missing key, a group, or an unreadable block is an error."""
    try:
        node = f.get(key)
    except (OSError, RuntimeError, KeyError) as e:
        raise DatasetError(path, key, f"cannot be read ({e})", _FIX_REGENERATE) from None
    if node is None:
        raise DatasetError(path, key, "missing", _FIX_REGENERATE)
    if not isinstance(node, h5py.Dataset):
        raise DatasetError(path, key, "is a group, expected an array", _FIX_REGENERATE)
    try:
        return np.asarray(node[()])
    except (OSError, RuntimeError, ValueError) as e:
        raise DatasetError(
            path, key, f"cannot be read, the file is corrupt or truncated ({e})", _FIX_REGENERATE
        ) from None


def read_metadata(f: h5py.File, path: str | os.PathLike) -> dict[str, Any]:
    """`metadata/*` flattened to 'a/b' keys; bytes become str and scalars Python values."""
    if "metadata" not in f:
        return {}
    out: dict[str, Any] = {}

    def visit(name: str, node: Any) -> None:
        if isinstance(node, h5py.Dataset):
            out[name] = _plain(read_array(f["metadata"], path, name))

    f["metadata"].visititems(visit)
    return out


def _plain(value: np.ndarray) -> Any:
    if value.ndim == 0:
        value = value.item()
        return value.decode() if isinstance(value, bytes) else value
    return value


# --------------------------------------------------------------------------- reading


def read_d4rl(path: str | os.PathLike) -> FlatDataset:
    """Read a D4RL-layout HDF5 file; shapes, finiteness, flags and action range are checked."""
    path = Path(path)
    with open_hdf5(path) as f:
        if len(f.keys()) == 0:
            raise DatasetError(path, None, "the HDF5 file holds no datasets", _FIX_REGENERATE)
        if "observations" not in f and any(k.startswith("episode_") for k in f.keys()):
            raise DatasetError(
                path,
                "observations",
                "missing: this is a Minari file (episode_* groups)",
                "pass the Minari dataset directory, or use mjx_edp.data.minari.read_minari",
            )
        arrays = {k: read_array(f, path, k) for k in REQUIRED_KEYS}
        next_obs = read_array(f, path, "next_observations") if "next_observations" in f else None
        infos = {k: read_array(f, path, k) for k in INFO_KEYS if k in f}
        metadata = read_metadata(f, path)
    data = FlatDataset(
        path=str(path),
        format="d4rl",
        observations=arrays["observations"],
        actions=arrays["actions"],
        rewards=arrays["rewards"],
        terminals=arrays["terminals"],
        timeouts=arrays["timeouts"],
        next_observations=next_obs,
        infos=infos,
        metadata=metadata,
    )
    return validate.check_flat(data)


# --------------------------------------------------------------------------- transitions


def qlearning_rows(data: FlatDataset, timeouts: str = "auto") -> tuple[np.ndarray, str]:
    """Indices of the rows that become transitions, and the resolved mode (module doc).

    Appends to `data.notes` how many rows are dropped and why.
    """
    if timeouts not in TIMEOUT_MODES:
        raise ValueError(f"timeouts must be one of {TIMEOUT_MODES}, got {timeouts!r}")
    has_next = data.next_observations is not None
    if timeouts == "auto":
        timeouts = "keep" if has_next else "drop"
    if timeouts == "keep" and not has_next:
        raise DatasetError(
            data.path,
            "next_observations",
            "missing, so timeout rows cannot be kept (their next state is not stored)",
            "use timeouts='drop' (D4RL's qlearning_dataset convention)",
        )
    keep = np.ones(data.size, dtype=bool)
    n_timeouts = int(data.timeouts.sum())
    if timeouts == "drop":
        keep &= ~data.timeouts
        if n_timeouts:
            data.notes.append(
                f"dropped {n_timeouts} rows flagged by 'timeouts' (D4RL qlearning_dataset: "
                "their next observation is not stored)"
            )
        if not has_next and keep[-1]:
            keep[-1] = False
            data.notes.append("dropped the final row (no next observation stored)")
    elif n_timeouts:
        data.notes.append(
            f"kept {n_timeouts} timeout rows (timeout=1), next state from next_observations"
        )
    return np.flatnonzero(keep), timeouts


def qlearning_transitions(data: FlatDataset, timeouts: str = "auto"):
    """`FlatDataset` -> `Transitions` of float32 numpy arrays, D4RL's q-learning convention.

    Use `dataset.prepare_for_training` (action clip) and `dataset.to_device` (jnp) after it.
    """
    # Imported here so that `python -m mjx_edp.data info` never pays for importing JAX.
    from mjx_edp.data.dataset import Transitions

    rows, mode = qlearning_rows(data, timeouts)
    if data.next_observations is not None:
        next_obs = data.next_observations[rows]
    else:
        next_obs = data.observations[rows + 1]  # the last row is never among `rows` here
    timeout = data.timeouts[rows] if mode == "keep" else np.zeros(rows.size, dtype=bool)
    return Transitions(
        obs=data.observations[rows].astype(np.float32),
        action=data.actions[rows].astype(np.float32),
        reward=data.rewards[rows].astype(np.float32),
        next_obs=next_obs.astype(np.float32),
        terminal=data.terminals[rows].astype(np.float32),
        timeout=timeout.astype(np.float32),
    )


def load_d4rl(path: str | os.PathLike, timeouts: str = "auto"):
    """Read a D4RL file straight into numpy `Transitions` (`read_d4rl` + `qlearning_transitions`)."""
    return qlearning_transitions(read_d4rl(path), timeouts)


# --------------------------------------------------------------------------- writing


def write_d4rl_hdf5(
    path: str | os.PathLike,
    arrays: Mapping[str, np.ndarray],
    metadata: Mapping[str, Any] | None = None,
) -> Path:
    """Write our generated datasets in D4RL's layout, with provenance under `metadata/`.

    `arrays` takes the keys of `REQUIRED_KEYS`, optionally `next_observations` and `INFO_KEYS`;
    `metadata` maps names (nested dicts or 'a/b' names) to str, numbers, bools or arrays — put the
    env, dataset name, seed, policy file, git revision, device there. `metadata/format` and
    `metadata/mjx_edp_version` are added. The data are checked as the reader checks them, and the
    file is written to a temporary name then renamed, so an interrupted run leaves no broken file.
    """
    path = Path(path)
    unknown = set(arrays) - set(REQUIRED_KEYS) - {"next_observations", *INFO_KEYS}
    if unknown:
        raise DatasetError(path, sorted(unknown)[0], "is not a D4RL key", f"use {REQUIRED_KEYS}")
    missing = [k for k in REQUIRED_KEYS if k not in arrays]
    if missing:
        raise DatasetError(path, missing[0], "missing from the arrays to write")
    data = validate.check_flat(
        FlatDataset(
            path=str(path),
            format="d4rl",
            observations=np.asarray(arrays["observations"], np.float32),
            actions=np.asarray(arrays["actions"], np.float32),
            rewards=np.asarray(arrays["rewards"], np.float32),
            terminals=np.asarray(arrays["terminals"]),
            timeouts=np.asarray(arrays["timeouts"]),
            next_observations=(
                None
                if arrays.get("next_observations") is None
                else np.asarray(arrays["next_observations"], np.float32)
            ),
            infos={k: np.asarray(arrays[k], np.float32) for k in INFO_KEYS if k in arrays},
        )
    )
    from mjx_edp import __version__

    meta = {"format": FORMAT_TAG, "mjx_edp_version": __version__, **_flatten(metadata or {})}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    with h5py.File(tmp, "w") as f:
        for key in REQUIRED_KEYS:
            f.create_dataset(key, data=getattr(data, key))
        if data.next_observations is not None:
            f.create_dataset("next_observations", data=data.next_observations)
        for key, value in data.infos.items():
            f.create_dataset(key, data=value)
        for key, value in meta.items():
            f.create_dataset(f"metadata/{key}", data=value)
    os.replace(tmp, path)
    return path


def _flatten(meta: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in meta.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten(value, name + "/"))
        elif value is None:
            continue  # HDF5 has no null; absence says the same
        else:
            out[name] = value
    return out
