"""The on-device offline dataset: a `Transitions` pytree and batch sampling inside `jit`.

Convention (D4RL's `qlearning_dataset`): row i is (s_i, a_i, r_i, s'_i). `terminal` marks a true
termination (no bootstrapping through it); `timeout` marks a time-limit cut, which is *not* a
terminal. Everything is float32 so a batch can go straight into the networks.
"""

from __future__ import annotations

import logging

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjx_edp.data.errors import DatasetError
from mjx_edp.data.validate import ACTION_TOLERANCE

log = logging.getLogger(__name__)


@struct.dataclass
class Transitions:
    obs: jax.Array  # (N, obs_dim)
    action: jax.Array  # (N, act_dim), in [-1, 1]
    reward: jax.Array  # (N,)
    next_obs: jax.Array  # (N, obs_dim)
    terminal: jax.Array  # (N,) float32 1.0 where the episode truly ended at s'
    timeout: jax.Array  # (N,) float32 1.0 where the episode was cut by the time limit at s'

    @property
    def size(self) -> int:
        return self.obs.shape[0]


def sample_batch(data: Transitions, key: jax.Array, batch_size: int) -> Transitions:
    """Uniformly sample `batch_size` rows (with replacement) — pure, jit/scan friendly."""
    idx = jax.random.randint(key, (batch_size,), 0, data.obs.shape[0])
    return jax.tree.map(lambda x: jnp.take(x, idx, axis=0), data)


def prepare_for_training(data: Transitions, clip: float = 0.999) -> Transitions:
    """Clip actions to [-clip, clip] (so that the box clip never sees exactly ±1).

    Runs on numpy after the readers' checks; actions beyond the readers' tolerance of [-1, 1]
    are an error here too, never clipped quietly. The number of clipped entries is logged.
    """
    action = np.asarray(data.action, dtype=np.float32)
    worst = float(np.abs(action).max(initial=0.0))
    if worst > 1.0 + ACTION_TOLERANCE:
        raise DatasetError(
            None,
            "action",
            f"reaches {worst:.4g}, outside [-1, 1]",
            "read the dataset with its checks",
        )
    n_clipped = int((np.abs(action) > clip).sum())
    log.info(
        "prepare_for_training: clipped %d of %d action entries to ±%g", n_clipped, action.size, clip
    )
    return data.replace(action=np.clip(action, -clip, clip))


def episode_returns(data: Transitions) -> np.ndarray:
    """Undiscounted return of every episode piece in the rows' order. A piece ends at a
    terminal, a timeout, the last row, or where row i's s' is not row i+1's s (a new episode
    started without a flag: D4RL's own `dones_float` rule, as IQL's and the EDP authors' code)."""
    obs, next_obs = np.asarray(data.obs), np.asarray(data.next_obs)
    reward = np.asarray(data.reward, dtype=np.float64)
    ends = (np.asarray(data.terminal) > 0) | (np.asarray(data.timeout) > 0)
    if reward.size > 1:
        ends[:-1] |= np.linalg.norm(obs[1:] - next_obs[:-1], axis=-1) > 1e-6
    if reward.size:
        ends[-1] = True
    cum = np.concatenate([[0.0], np.cumsum(reward)])
    stops = np.flatnonzero(ends) + 1
    starts = np.concatenate([[0], stops[:-1]])
    return cum[stops] - cum[starts]


def reward_scale(data: Transitions, kind: str, source=None) -> float:
    """The factor a dataset's rewards are multiplied by before training.

    "none": 1. "return_range": 1000 / (max - min episode return), IQL's locomotion normalization
    (Kostrikov et al. 2022), which the EDP authors' code applies for EDP-IQL (`--norm_reward`):
    it sets the scale of Q - V, and so of the weights exp(beta (Q - V)), independently of the
    task's reward units."""
    if kind == "none":
        return 1.0
    if kind != "return_range":
        raise ValueError(f"reward_normalization must be 'none' or 'return_range', got {kind!r}")
    returns = episode_returns(data)
    spread = float(returns.max() - returns.min()) if returns.size else 0.0
    if not np.isfinite(spread) or spread <= 0.0:
        raise DatasetError(
            source,
            "rewards",
            f"has {returns.size} episode(s) whose returns span {spread:.4g}: no range to normalize by",
            "use reward_normalization=none for this dataset",
        )
    return 1000.0 / spread


def to_device(data: Transitions, device=None) -> Transitions:
    """Copy a numpy `Transitions` to the device once, as float32 jnp arrays (no copy per step).
    `device`: a device or a sharding (`parallel.replicated(mesh)`: a copy on every device)."""
    return jax.tree.map(lambda x: jax.device_put(np.asarray(x, np.float32), device), data)


def observation_stats(data: Transitions, eps: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Dataset mean and std (+ eps) of observations, for state normalization (TD3+BC's eps)."""
    obs = np.asarray(data.obs, dtype=np.float64)
    return obs.mean(0).astype(np.float32), (obs.std(0) + eps).astype(np.float32)
