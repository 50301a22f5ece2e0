"""The forward process, the diffusion loss (Eqn 5) and the action approximation (Eqn 9) of EDP.

All take a concrete `Schedule` and traced integer step indices k (any shape broadcastable to the
batch); the tables become float32 constants of the compiled program.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_edp.diffusion.schedules import Schedule


def _at(table, k: jax.Array, like: jax.Array) -> jax.Array:
    """table[k], shaped to broadcast over the trailing action axis of `like`."""
    v = jnp.take(jnp.asarray(table, jnp.float32), k)
    return v.reshape(v.shape + (1,) * (like.ndim - v.ndim))


def q_sample(schedule: Schedule, a0: jax.Array, k: jax.Array, eps: jax.Array) -> jax.Array:
    """a_k = sqrt(abar_k) a_0 + sqrt(1 - abar_k) eps  (the forward process, Ho et al. 2020)."""
    return _at(schedule.sqrt_abar, k, a0) * a0 + _at(schedule.sqrt_one_minus_abar, k, a0) * eps


def diffusion_loss(eps: jax.Array, eps_pred: jax.Array) -> jax.Array:
    """L_diff, Eqn 5: E ||eps - eps_theta(a_k, k; s)||^2, mean over batch and action dims."""
    return jnp.mean(jnp.square(eps - eps_pred))


def approximate_action(
    schedule: Schedule, a_k: jax.Array, k: jax.Array, eps_pred: jax.Array, clip: bool = True
) -> jax.Array:
    """a_hat0 = a_k / sqrt(abar_k) - sqrt(1/abar_k - 1) eps_theta, Eqn 9.

    Why: it reuses the single forward pass of L_diff, so policy improvement needs no reverse chain.
    Clipped to the action box [-1, 1] because the critic is only trained inside it.
    """
    a0 = (
        _at(schedule.sqrt_recip_abar, k, a_k) * a_k
        - _at(schedule.sqrt_recipm1_abar, k, a_k) * eps_pred
    )
    return jnp.clip(a0, -1.0, 1.0) if clip else a0
