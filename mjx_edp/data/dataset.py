"""The on-device offline dataset: a `Transitions` pytree and batch sampling inside `jit`.

Convention (D4RL's `qlearning_dataset`): row i is (s_i, a_i, r_i, s'_i). `terminal` marks a true
termination (no bootstrapping through it); `timeout` marks a time-limit cut, which is *not* a
terminal. Everything is float32 so a batch can go straight into the networks.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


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
