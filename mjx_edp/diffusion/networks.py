"""All networks of the package, as Flax Linen modules (3-layer MLPs of 256, appendix C.5).

- `NoiseNet`: eps_theta(a_k, k; s) = MLP(concat(s, a_k, time_embedding(k))), 3 x 256 mish.
- `MLP`: the shared body of the critics Q(s, a), the IQL value V(s) and the TD3+BC actor.
- Critics Q1/Q2 are one `MLP` whose parameters are stacked on a leading axis of size 2 and applied
  with `jax.vmap` (`ensemble_init` / `ensemble_apply`): one batched matmul per layer instead of two.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

HIDDEN = (256, 256, 256)


def mish(x: jax.Array) -> jax.Array:
    """mish(x) = x tanh(softplus(x)) = x n / (n + 2) with n = e^x (e^x + 2).

    Why this form: one exp and one divide instead of exp, log1p and tanh; on CPU the activations
    are a visible share of a 256-wide MLP's time. Above x = 20 the ratio is 1 to float32 precision.
    """
    e = jnp.exp(jnp.minimum(x, 20.0))
    n = e * (e + 2.0)
    return x * (n / (n + 2.0))


class MLP(nn.Module):
    """Dense -> [LayerNorm] -> mish, repeated, then a linear output layer."""

    hidden: Sequence[int] = HIDDEN
    out_dim: int = 1
    layer_norm: bool = False

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden:
            x = nn.Dense(width)(x)
            if self.layer_norm:
                x = nn.LayerNorm()(x)
            x = mish(x)
        return nn.Dense(self.out_dim)(x)


def sinusoidal_embedding(k: jax.Array, dim: int = 16) -> jax.Array:
    """concat(cos(k w_i), sin(k w_i)), w_i = exp(-ln(10000) i / (dim/2)), i < dim/2."""
    half = dim // 2
    freqs = jnp.exp(-jnp.log(10000.0) * jnp.arange(half, dtype=jnp.float32) / half)
    arg = k[..., None].astype(jnp.float32) * freqs
    return jnp.concatenate([jnp.cos(arg), jnp.sin(arg)], axis=-1)


class TimeEmbedding(nn.Module):
    """Sinusoidal(16) -> Dense(32) -> mish -> Dense(16)."""

    dim: int = 16

    @nn.compact
    def __call__(self, k: jax.Array) -> jax.Array:
        h = nn.Dense(2 * self.dim)(sinusoidal_embedding(k, self.dim))
        return nn.Dense(self.dim)(mish(h))


class NoiseNet(nn.Module):
    """eps_theta(a_k, k; s) = MLP(concat(s, a_k, temb(k))). `k` is the (float) step index: a
    scalar (one k for the batch, as in every sampler step) or one per row.

    The first layer is Dense(concat(...)) written as s W_s + a_k W_a + temb W_t + b with one
    (d_s + d_a + 16, 256) kernel. Why: identical maths and parameters, but no concatenated copy,
    s W_s is the same in every sampler step (XLA merges the repeats), and a scalar k's embedding
    term is a single bias row instead of a (B, 16) matmul.
    """

    act_dim: int
    hidden: Sequence[int] = HIDDEN
    layer_norm: bool = False
    time_dim: int = 16

    @nn.compact
    def __call__(self, obs: jax.Array, a_k: jax.Array, k: jax.Array) -> jax.Array:
        k = jnp.asarray(k, jnp.float32)
        temb = TimeEmbedding(self.time_dim)(k[None] if k.ndim == 0 else k)
        d_s, d_a = obs.shape[-1], a_k.shape[-1]
        dense = nn.Dense(self.hidden[0])  # its kernel is (d_s + d_a + time_dim, hidden[0])
        kernel = self.param(
            "kernel_in", dense.kernel_init, (d_s + d_a + self.time_dim, self.hidden[0])
        )
        bias = self.param("bias_in", dense.bias_init, (self.hidden[0],))
        t_term = temb @ kernel[d_s + d_a :] + bias
        if k.ndim == 0:
            t_term = t_term[0]
        h = obs @ kernel[:d_s] + a_k @ kernel[d_s : d_s + d_a] + t_term
        if self.layer_norm:
            h = nn.LayerNorm()(h)
        return MLP(self.hidden[1:], self.act_dim, self.layer_norm)(mish(h))


class Actor(nn.Module):
    """TD3+BC's deterministic policy: tanh(MLP(s))."""

    act_dim: int
    hidden: Sequence[int] = HIDDEN

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return jnp.tanh(MLP(self.hidden, self.act_dim)(obs))


# ---- ensembles (Q1, Q2) ----


def ensemble_init(module: nn.Module, key: jax.Array, size: int, *args) -> dict:
    """Independent initialisations of `module`, stacked on a leading axis of length `size`."""
    return jax.vmap(lambda k: module.init(k, *args))(jax.random.split(key, size))


def ensemble_apply(module: nn.Module, params: dict, *args) -> jax.Array:
    """Apply every member to the same inputs: output has the ensemble axis first."""
    return jax.vmap(lambda p: module.apply(p, *args))(params)


def ensemble_member(params: dict, j: jax.Array) -> dict:
    """The parameters of member j (j may be traced)."""
    return jax.tree.map(lambda p: jnp.take(p, j, axis=0), params)


class Critic:
    """Q1/Q2 as one vmapped MLP on concat(s, a); `__call__` returns (2, ...) Q values."""

    def __init__(self, hidden: Sequence[int] = HIDDEN, layer_norm: bool = False, size: int = 2):
        self.module = MLP(tuple(hidden), 1, layer_norm)
        self.size = size

    def init(self, key: jax.Array, obs: jax.Array, act: jax.Array) -> dict:
        return ensemble_init(self.module, key, self.size, jnp.concatenate([obs, act], -1))

    def __call__(self, params: dict, obs: jax.Array, act: jax.Array) -> jax.Array:
        return ensemble_apply(self.module, params, jnp.concatenate([obs, act], -1))[..., 0]

    def member(self, params: dict, j: jax.Array, obs: jax.Array, act: jax.Array) -> jax.Array:
        """Q_j(s, a) alone: one network's cost when only one critic is needed (TD3's L_pi)."""
        return self.module.apply(ensemble_member(params, j), jnp.concatenate([obs, act], -1))[
            ..., 0
        ]
