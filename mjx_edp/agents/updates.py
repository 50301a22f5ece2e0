"""Building blocks shared by the agents' updates, and `run_updates`: n updates fused in one scan.

`run_updates` samples every batch inside the compiled loop from an on-device `Transitions`
dataset (no host-to-device copy per step). It is pure, so it composes with
`jax.vmap` over seeds:

    step = jax.jit(jax.vmap(lambda s, k: run_updates(edp.update, s, data, k, 1000, 256)))
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import optax

from mjx_edp.data.dataset import Transitions, sample_batch


def make_optimizer(lr: float, grad_clip: float | None) -> optax.GradientTransformation:
    """Adam (= AdamW with weight decay 0), after global-norm clipping when `grad_clip` is set."""
    adam = optax.adam(lr)
    return optax.chain(optax.clip_by_global_norm(grad_clip), adam) if grad_clip else adam


def gradient_step(tx: optax.GradientTransformation, params, opt_state, grads):
    updates, opt_state = tx.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state


def polyak(target, online, tau: float):
    """target <- target + tau (online - target)."""
    return jax.tree.map(lambda t, p: t + tau * (p - t), target, online)


def polyak_if(cond: jax.Array, target, online, tau: float):
    """Polyak step where `cond` holds, else keep `target` (a select: works under vmap)."""
    return jax.tree.map(lambda t, p: jnp.where(cond, t + tau * (p - t), t), target, online)


def transform_reward(reward: jax.Array, kind: str) -> jax.Array:
    """Antmaze reward transforms (authors' code): IQL uses r - 1, TD3/CRR use (r - 0.5) * 4."""
    if kind == "none":
        return reward
    if kind == "minus_one":
        return reward - 1.0
    if kind == "shift_scale":
        return (reward - 0.5) * 4.0
    raise ValueError(f"unknown reward transform {kind!r}")


def run_updates(
    update_fn: Callable,
    state,
    data: Transitions,
    key: jax.Array,
    num_updates: int,
    batch_size: int,
    sample: Callable = sample_batch,
    unroll: int = 1,
):
    """`num_updates` calls of `update_fn(state, batch, key)` in one `lax.scan`, batches drawn inside
    by `sample(data, key, batch_size)` (default: uniform over a whole `Transitions`; grouped
    training passes one over a cell's own rows, `experiments.group.sample_rows`).

    `unroll` is `lax.scan`'s: on a GPU, where one update at batch 256 is a few hundred
    microseconds of small kernels, unrolling trades compile time for less loop overhead
    (`benchmarks/train_step.py --unroll` measures it). Results are the same for any value.

    Returns the final state and the metrics of every step, stacked on a leading axis.
    """

    def body(state, key):
        k_batch, k_update = jax.random.split(key)
        return update_fn(state, sample(data, k_batch, batch_size), k_update)

    return jax.lax.scan(body, state, jax.random.split(key, num_updates), unroll=unroll)


# jit-compiled form; the update function and the shapes are static.
fused_updates = jax.jit(
    run_updates, static_argnames=("update_fn", "num_updates", "batch_size", "sample", "unroll")
)
