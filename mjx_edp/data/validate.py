"""Checks every reader runs before a dataset is used: shapes, flags, finiteness, action range.

Each failure is a `DatasetError` naming the file, the key, the first bad row and the fix. Nothing
is repaired here: clipping to ±0.999 for training is `dataset.prepare_for_training`, a separate,
logged step, and only within `ACTION_TOLERANCE` of the box (float rounding); actions further out
mean the data were not produced for a [-1, 1] action space, which is an error.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from mjx_edp.data.errors import DatasetError

if TYPE_CHECKING:
    from mjx_edp.data.flat import FlatDataset

ACTION_TOLERANCE = 1e-4
# Maps (key, flat row) to (key as stored, row as stored): Minari files name rows by episode.
Locate = Callable[[str, int], tuple[str, int]]

_FIX = "regenerate the dataset (`python -m mjx_edp.data generate NAME`) or fix the file"


def _same_place(key: str, row: int) -> tuple[str, int]:
    return key, row


def check_flat(data: FlatDataset, locate: Locate | None = None) -> FlatDataset:
    """Check `data` in place (flags become bool, (N, 1) columns become (N,)); return it."""
    locate = locate or _same_place
    path = data.path
    obs = data.observations
    if obs.ndim != 2 or not np.issubdtype(obs.dtype, np.number):
        raise DatasetError(
            path,
            "observations",
            f"has shape {obs.shape} dtype {obs.dtype}, expected (N, obs_dim) numbers",
            _FIX,
        )
    n = obs.shape[0]
    if n == 0:
        raise DatasetError(path, "observations", "has no rows (empty dataset)", _FIX)
    act = data.actions
    if act.ndim != 2 or act.shape[0] != n or not np.issubdtype(act.dtype, np.number):
        raise DatasetError(
            path,
            "actions",
            f"has shape {act.shape}, expected ({n}, act_dim) to match observations",
            _FIX,
        )
    data.rewards = _column(path, "rewards", data.rewards, n)
    data.terminals = _flags(
        path, "terminals", _column(path, "terminals", data.terminals, n), locate
    )
    data.timeouts = _flags(path, "timeouts", _column(path, "timeouts", data.timeouts, n), locate)
    if data.next_observations is not None and data.next_observations.shape != obs.shape:
        raise DatasetError(
            path,
            "next_observations",
            f"has shape {data.next_observations.shape}, expected {obs.shape}",
            _FIX,
        )
    for key, value in data.infos.items():
        if value.ndim == 0 or value.shape[0] != n:
            raise DatasetError(path, key, f"has shape {value.shape}, expected {n} rows", _FIX)
    for key in ("observations", "next_observations", "actions", "rewards"):
        value = getattr(data, key)
        if value is not None:
            _finite(path, key, value, locate)
    _action_range(path, act, locate)
    return data


def _column(path: str, key: str, value: np.ndarray, n: int) -> np.ndarray:
    if value.ndim == 2 and value.shape[1] == 1:
        value = value[:, 0]  # some writers store (N, 1); same data
    if value.shape != (n,):
        raise DatasetError(path, key, f"has shape {value.shape}, expected ({n},)", _FIX)
    return value


def _flags(path: str, key: str, value: np.ndarray, locate: Locate) -> np.ndarray:
    if value.dtype == bool:
        return value
    if not np.issubdtype(value.dtype, np.number):
        raise DatasetError(path, key, f"has dtype {value.dtype}, expected bool", _FIX)
    bad = np.flatnonzero((value != 0) & (value != 1))
    if bad.size:
        where, row = locate(key, int(bad[0]))
        raise DatasetError(
            path,
            where,
            f"has {bad.size} values that are neither 0 nor 1 (first: {value[bad[0]].item()!r} at row {row})",
            _FIX,
        )
    return value.astype(bool)


def _finite(path: str, key: str, value: np.ndarray, locate: Locate) -> None:
    ok = np.isfinite(value)
    if ok.all():
        return
    bad_rows = np.flatnonzero(~ok.reshape(ok.shape[0], -1).all(axis=1))
    where, row = locate(key, int(bad_rows[0]))
    raise DatasetError(
        path, where, f"has NaN or inf values in {bad_rows.size} rows (first at row {row})", _FIX
    )


def _action_range(path: str, actions: np.ndarray, locate: Locate) -> None:
    over = np.abs(actions) > 1.0 + ACTION_TOLERANCE
    if not over.any():
        return
    bad_rows = np.flatnonzero(over.any(axis=1))
    where, row = locate("actions", int(bad_rows[0]))
    raise DatasetError(
        path,
        where,
        f"has values outside [-1, 1] in {bad_rows.size} rows (first at row {row}: "
        f"{actions[bad_rows[0]].max():.4g} max, {actions[bad_rows[0]].min():.4g} min; "
        f"tolerance {ACTION_TOLERANCE})",
        "rescale actions to [-1, 1] when writing the dataset; they are not clipped on read",
    )


def check_env(data: FlatDataset, env: str, obs_dim: int, act_dim: int) -> None:
    """Shapes must fit the env the dataset is for (from its name, metadata or file name)."""
    for key, got, want in (
        ("observations", data.obs_dim, obs_dim),
        ("actions", data.act_dim, act_dim),
    ):
        if got != want:
            raise DatasetError(
                data.path,
                key,
                f"has {got} columns but env '{env}' has {want}",
                "use the dataset of the right env, or fix the env recorded in metadata/env",
            )
