"""Noise schedules of the discrete forward process q(a_k | a_0).

`linear` is DDPM's (Ho et al. 2020), rescaled by 1000/K so that any K spans the same noise range
(EDP uses K = 1000); `cosine` is improved-DDPM's (Nichol & Dhariwal 2021, s = 0.008, beta <= 0.999);
`vp` is the variance-preserving SDE discretised the way Diffusion-QL does it (b_min 0.1, b_max 10).

The tables are computed once in float64 with numpy and stored in a `Schedule` pytree. They are
static facts of the config, so the agents build them at trace time (`make_schedule` is cached)
and the samplers may read them as numpy (DPM-Solver's time points are compile-time constants).
"""

from __future__ import annotations

import functools

import numpy as np
from flax import struct

SCHEDULES = ("linear", "cosine", "vp")


@struct.dataclass
class Schedule:
    """Per-step tables, index k = 0..K-1 (k = 0 is the least noisy step)."""

    betas: np.ndarray
    alphas_cumprod: np.ndarray  # abar_k = prod_{i<=k} (1 - beta_i)
    sqrt_abar: np.ndarray
    sqrt_one_minus_abar: np.ndarray
    sqrt_recip_abar: np.ndarray  # 1 / sqrt(abar_k)
    sqrt_recipm1_abar: np.ndarray  # sqrt(1 / abar_k - 1): the Eqn 9 noise coefficient
    posterior_variance: np.ndarray  # beta_k (1 - abar_{k-1}) / (1 - abar_k), "fixed small"
    posterior_log_variance_clipped: np.ndarray
    posterior_mean_coef1: np.ndarray  # multiplies a_0 in the posterior mean
    posterior_mean_coef2: np.ndarray  # multiplies a_k
    name: str = struct.field(pytree_node=False, default="linear")

    @property
    def num_steps(self) -> int:
        return int(self.betas.shape[0])


def linear_betas(num_steps: int) -> np.ndarray:
    scale = 1000.0 / num_steps
    return np.linspace(scale * 1e-4, scale * 0.02, num_steps, dtype=np.float64)


def cosine_betas(num_steps: int, s: float = 0.008, max_beta: float = 0.999) -> np.ndarray:
    t = np.arange(num_steps + 1, dtype=np.float64) / num_steps
    f = np.cos((t + s) / (1 + s) * np.pi / 2) ** 2
    return np.minimum(1.0 - f[1:] / f[:-1], max_beta)


def vp_betas(num_steps: int, b_min: float = 0.1, b_max: float = 10.0) -> np.ndarray:
    # alpha_k = exp(-int beta(t) dt) over the k-th of K equal slices of [0, 1] (Diffusion-QL's form).
    t = np.arange(1, num_steps + 1, dtype=np.float64)
    big_t = float(num_steps)
    alpha = np.exp(-b_min / big_t - 0.5 * (b_max - b_min) * (2 * t - 1) / big_t**2)
    return 1.0 - alpha


@functools.lru_cache(maxsize=32)
def make_schedule(name: str, num_steps: int) -> Schedule:
    """The tables for schedule `name` with K = `num_steps` steps (float64 numpy leaves)."""
    if name == "linear":
        betas = linear_betas(num_steps)
    elif name == "cosine":
        betas = cosine_betas(num_steps)
    elif name == "vp":
        betas = vp_betas(num_steps)
    else:
        raise ValueError(f"unknown schedule {name!r}; choose from {SCHEDULES}")
    if not np.all((betas > 0) & (betas < 1)):
        # linear's 1000/K rescaling pushes beta past 1 for K <= 20
        raise ValueError(f"schedule {name!r} with K={num_steps} has betas outside (0, 1)")
    abar = np.cumprod(1.0 - betas)
    abar_prev = np.concatenate([[1.0], abar[:-1]])
    post_var = betas * (1.0 - abar_prev) / (1.0 - abar)
    # post_var[0] == 0; DDPM clips its log at the next value (the k = 0 step adds no noise anyway).
    log_var = (
        np.log(np.concatenate([post_var[1:2], post_var[1:]])) if num_steps > 1 else np.zeros(1)
    )
    return Schedule(
        betas=betas,
        alphas_cumprod=abar,
        sqrt_abar=np.sqrt(abar),
        sqrt_one_minus_abar=np.sqrt(1.0 - abar),
        sqrt_recip_abar=np.sqrt(1.0 / abar),
        sqrt_recipm1_abar=np.sqrt(1.0 / abar - 1.0),
        posterior_variance=post_var,
        posterior_log_variance_clipped=log_var,
        posterior_mean_coef1=betas * np.sqrt(abar_prev) / (1.0 - abar),
        posterior_mean_coef2=(1.0 - abar_prev) * np.sqrt(1.0 - betas) / (1.0 - abar),
        name=name,
    )


# ---- the continuous-time view used by DPM-Solver (Lu et al. 2022, "discrete" VP schedule) ----
# Step k sits at t_k = (k + 1) / K; log alpha(t) = 0.5 log abar is piecewise linear in t, extended
# linearly beyond the ends (so t_end = 1e-3 is defined for any K).


def _interp_extrap(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Piecewise-linear interpolation with linear extrapolation; xp increasing."""
    x = np.asarray(x, dtype=np.float64)
    i = np.clip(np.searchsorted(xp, x) - 1, 0, len(xp) - 2)
    w = (x - xp[i]) / (xp[i + 1] - xp[i])
    return fp[i] + w * (fp[i + 1] - fp[i])


def continuous_tables(schedule: Schedule) -> tuple[np.ndarray, np.ndarray]:
    """(t_k, log alpha_k): the knots of the piecewise-linear log alpha(t)."""
    try:
        abar = np.asarray(schedule.alphas_cumprod, dtype=np.float64)
    except Exception as err:  # a tracer: the schedule must come from `make_schedule`, not a jit arg
        raise TypeError("Schedule tables must be concrete (build them with make_schedule)") from err
    k = abar.shape[0]
    t = np.arange(1, k + 1, dtype=np.float64) / k
    if k == 1:  # a single step: extend with the clean point (t = 0, abar = 1)
        return np.array([0.0, 1.0]), np.array([0.0, 0.5 * np.log(abar[0])])
    return t, 0.5 * np.log(abar)


def log_alpha_at(schedule: Schedule, t) -> np.ndarray:
    """log alpha(t) (alpha = sqrt(abar)) of the continuous-time VP view, t in (0, 1]."""
    ts, la = continuous_tables(schedule)
    return _interp_extrap(t, ts, la)


def lambda_at(schedule: Schedule, t) -> np.ndarray:
    """Half log-SNR lambda(t) = log alpha - log sigma."""
    la = log_alpha_at(schedule, t)
    return la - 0.5 * np.log(-np.expm1(2.0 * la))


def t_of_lambda(schedule: Schedule, lam) -> np.ndarray:
    """Inverse of `lambda_at` (lambda is decreasing in t)."""
    ts, la = continuous_tables(schedule)
    log_alpha = -0.5 * np.logaddexp(0.0, -2.0 * np.asarray(lam, dtype=np.float64))
    return _interp_extrap(log_alpha, la[::-1], ts[::-1])


def model_time(schedule: Schedule, t) -> np.ndarray:
    """The network's (float) step index for continuous time t: t_k = (k + 1) / K  <=>  k."""
    return np.asarray(t, dtype=np.float64) * schedule.num_steps - 1.0
