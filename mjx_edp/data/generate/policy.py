"""Behaviour-policy files and the jittable tanh-Gaussian MLP they hold.

A policy file is `NAME.npz` (float32 arrays `w0, b0, w1, b1, ..., obs_mean, obs_std`) plus a JSON
sidecar `NAME.json` (provenance: script, algorithm, seed, steps, device, measured return and
normalized score, env config). The network is D4RL's SAC actor shape (2 x 256 ReLU by default):
`h = relu(W h + b)` over the normalized observation, a final layer to `2 * act_dim` outputs
`(loc, raw_scale)`, `scale = softplus(raw_scale) + min_std`, and the action is
`tanh(loc + scale * N(0, 1))` (sampled, as D4RL collected its data) or `tanh(loc)` (the mode).
This is exactly Brax's `NormalTanhDistribution` over Brax's `MLP`, so weights trained by Brax's
SAC or PPO convert without change (`from_brax`).

Committed files live in `mjx_edp/data/generate/policies/` (`policy_dir()`; override with
`MJX_EDP_POLICY_DIR`).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjx_edp.data.errors import DatasetError

MIN_STD = 0.001  # Brax's NormalTanhDistribution default


def policy_dir() -> Path:
    env = os.environ.get("MJX_EDP_POLICY_DIR")
    return Path(env) if env else Path(__file__).parent / "policies"


def policy_path(stem: str) -> Path:
    return policy_dir() / f"{stem}.npz"


# --------------------------------------------------------------------------- network


def n_layers(params: dict[str, Any]) -> int:
    return sum(1 for k in params if k.startswith("w"))


def init_params(key: jax.Array, obs_dim: int, act_dim: int, hidden=(256, 256)) -> dict:
    """Random weights (lecun-uniform, zero bias): tests, and the `step 0` snapshot."""
    sizes = (obs_dim, *hidden, 2 * act_dim)
    params = {}
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        key, k = jax.random.split(key)
        lim = np.sqrt(3.0 / a)
        params[f"w{i}"] = jax.random.uniform(k, (a, b), minval=-lim, maxval=lim)
        params[f"b{i}"] = jnp.zeros(b)
    params["obs_mean"] = jnp.zeros(obs_dim)
    params["obs_std"] = jnp.ones(obs_dim)
    return params


def distribution_params(params: dict, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(loc, scale) of the pre-tanh Gaussian."""
    h = (obs - params["obs_mean"]) / params["obs_std"]
    last = n_layers(params) - 1
    for i in range(last + 1):
        h = h @ params[f"w{i}"] + params[f"b{i}"]
        if i < last:
            h = jax.nn.relu(h)
    loc, raw = jnp.split(h, 2, axis=-1)
    return loc, jax.nn.softplus(raw) + MIN_STD


def sample_action(params: dict, obs: jax.Array, key: jax.Array) -> jax.Array:
    """The stochastic action D4RL collected with: tanh(loc + scale * eps)."""
    loc, scale = distribution_params(params, obs)
    return jnp.tanh(loc + scale * jax.random.normal(key, loc.shape))


def mode_action(params: dict, obs: jax.Array, key: jax.Array | None = None) -> jax.Array:
    del key
    return jnp.tanh(distribution_params(params, obs)[0])


# --------------------------------------------------------------------------- conversion


def from_brax(normalizer_params, policy_params, normalize_observations: bool) -> dict:
    """Brax (SAC or PPO) `(normalizer_params, policy_params)` -> our params dict (numpy)."""
    layers = policy_params["params"]
    names = sorted(layers, key=lambda k: int(k.split("_")[-1]))
    out = {}
    for i, name in enumerate(names):
        out[f"w{i}"] = np.asarray(layers[name]["kernel"], np.float32)
        out[f"b{i}"] = np.asarray(layers[name]["bias"], np.float32)
    obs_dim = out["w0"].shape[0]
    if normalize_observations:
        # Brax's running_statistics.normalize: (x - mean) / std, std floored at its std_eps.
        out["obs_mean"] = np.asarray(normalizer_params.mean, np.float32)
        out["obs_std"] = np.asarray(normalizer_params.std, np.float32)
    else:
        out["obs_mean"] = np.zeros(obs_dim, np.float32)
        out["obs_std"] = np.ones(obs_dim, np.float32)
    return out


# --------------------------------------------------------------------------- files


def sha256(path: str | os.PathLike) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def save_policy(path: str | os.PathLike, params: dict, provenance: dict[str, Any]) -> Path:
    """Write `path` (.npz) and its `.json` sidecar (provenance + the npz's sha256)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {k: np.asarray(v, np.float32) for k, v in params.items()}
    tmp = path.with_name(path.stem + ".partial.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)
    meta = dict(provenance, file=path.name, sha256=sha256(path))
    meta["shapes"] = {k: list(v.shape) for k, v in arrays.items()}
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return path


def load_policy(path: str | os.PathLike, *, train_command: str | None = None):
    """(params as jnp arrays, provenance dict). A missing file raises a `DatasetError` that
    names the file and, when given, the command that trains it."""
    path = Path(path)
    if not path.exists():
        fix = f"train it: `{train_command}`" if train_command else "train or copy the policy"
        raise DatasetError(path, None, "behaviour policy file is missing", fix)
    with np.load(path) as z:
        params = {k: jnp.asarray(z[k]) for k in z.files}
    sidecar = path.with_suffix(".json")
    provenance = json.loads(sidecar.read_text()) if sidecar.exists() else {}
    provenance["sha256"] = sha256(path)  # of the file actually read
    return params, provenance
