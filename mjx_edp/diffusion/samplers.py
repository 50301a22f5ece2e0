"""Reverse-process samplers and action selection (SPEC §1.5, appendix Alg. 2 and C.4).

- `ddpm_sample`: ancestral sampling over all K steps, posterior ("fixed small") variance,
  predicted a_0 clipped (Ho et al. 2020).
- `dpm_solver_sample`: DPM-Solver (Lu et al. 2022) in noise-prediction form on the discrete VP
  schedule, single-step orders 1-3 ("DPM-Solver-fast" step plan), time-uniform outer steps,
  t_end = 1e-3. Order 1 is DDIM. All time points and coefficients are compile-time constants.
- `energy_based_selection`: Alg. 2, a categorical over N candidates with logits min(Q1, Q2).
- Policy scaling (C.4: the predicted noise times tau) and the initial-noise scale (C.4:
  a_K = scale * N(0, I)) are options of `SamplingConfig`.

An `eps_fn(a_k, k)` is the noise predictor with the state already bound; `k` is a float step index
(integers for DDPM, continuous for DPM-Solver: t_k = (k + 1) / K).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from mjx_edp.diffusion import schedules as sch
from mjx_edp.diffusion.schedules import Schedule

EpsFn = Callable[[jax.Array, jax.Array], jax.Array]


@dataclasses.dataclass(frozen=True)
class SamplingConfig:
    """How actions are drawn from a diffusion policy (every evaluation trick is a named option)."""

    method: str = "dpm_solver"  # "dpm_solver" | "ddpm"
    nfe: int = 15  # DPM-Solver network evaluations
    order: int = 3  # DPM-Solver order (1 = DDIM)
    t_end: float = 1e-3
    spacing: str = "time_uniform"  # DPM-Solver outer steps: "time_uniform" (EDP's) | "logSNR"
    clip_denoised: bool = True  # keep the implied a_0 inside [-1, 1]
    policy_scale: float = 1.0  # C.4 policy scaling tau: eps_theta * tau
    init_noise_scale: float = 1.0  # C.4: a_K = scale * N(0, I); 0 = "deterministic sampling"
    num_candidates: int = 1  # EAS N (Alg. 2); 1 = no selection. The authors evaluate with 50.
    eas_temperature: float = 1.0  # p ∝ exp(Q / T); T <= 0 takes the argmax
    # Applied by the evaluator, not here: True gives every step of an episode the episode's one
    # random key, so a_K (of each candidate) and EAS's draw are frozen per episode - a diagnostic
    # of a policy that switches between modes of its data from one step to the next.
    episode_noise: bool = False


# ---------------------------------------------------------------- DDPM


def ddpm_sample(
    eps_fn: EpsFn,
    schedule: Schedule,
    a_t: jax.Array,
    key: jax.Array,
    clip_denoised: bool = True,
    policy_scale: float = 1.0,
) -> jax.Array:
    """Ancestral sampling a_{K-1} -> ... -> a_0 from a_t (= a_K's draw), all K steps."""
    n = schedule.num_steps
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    c_x0 = (f32(schedule.sqrt_recip_abar), f32(schedule.sqrt_recipm1_abar))
    c_mean = (f32(schedule.posterior_mean_coef1), f32(schedule.posterior_mean_coef2))
    std = f32(np.exp(0.5 * schedule.posterior_log_variance_clipped))

    def step(a, inp):
        k, key = inp
        eps = eps_fn(a, k.astype(jnp.float32)) * policy_scale
        a0 = c_x0[0][k] * a - c_x0[1][k] * eps
        if clip_denoised:
            a0 = jnp.clip(a0, -1.0, 1.0)
        mean = c_mean[0][k] * a0 + c_mean[1][k] * a
        noise = jax.random.normal(key, a.shape, a.dtype)
        # The k = 0 step returns the posterior mean: no noise is added to the final action.
        return mean + jnp.where(k > 0, std[k], 0.0) * noise, None

    ks = jnp.arange(n - 1, -1, -1)
    # Short chains (Diffusion-QL's K = 5) are unrolled: cheaper, and cost analysis sees every step.
    out, _ = jax.lax.scan(step, a_t, (ks, jax.random.split(key, n)), unroll=n if n <= 16 else 1)
    return out


# ---------------------------------------------------------------- DPM-Solver


def dpm_solver_orders(nfe: int, order: int) -> list[int]:
    """DPM-Solver-fast's step plan: 15 NFE at order 3 is [3, 3, 3, 3, 2, 1]."""
    if order == 3:
        n = nfe // 3 + 1
        tail = {0: [2, 1], 1: [1], 2: [2]}[nfe % 3]
        return [3] * (n - len(tail)) + tail
    if order == 2:
        return [2] * (nfe // 2) + ([1] if nfe % 2 else [])
    if order == 1:
        return [1] * nfe
    raise ValueError(f"DPM-Solver order must be 1, 2 or 3, got {order}")


@dataclasses.dataclass(frozen=True)
class _Point:
    """One time point of the solver: model time, log alpha, sigma, lambda."""

    k: float
    log_alpha: float
    sigma: float
    lam: float


def _point(schedule: Schedule, t: float) -> _Point:
    la = float(sch.log_alpha_at(schedule, t))
    return _Point(
        k=float(sch.model_time(schedule, t)),
        log_alpha=la,
        sigma=float(np.sqrt(-np.expm1(2.0 * la))),
        lam=float(sch.lambda_at(schedule, t)),
    )


def dpm_solver_plan(
    schedule: Schedule, nfe: int, order: int, t_end: float, spacing: str = "time_uniform"
):
    """[(order, s, intermediate points, t)] for each outer step.

    Time-uniform spacing as DPM-Solver-fast does it: the outer steps are the points of an
    `nfe`-step uniform grid in t at the cumulative orders, so each step spans `order` grid cells
    (the final 1st-order step spans one cell, not a sixth of the interval).
    """
    orders = dpm_solver_orders(nfe, order)
    # Never integrate below the cleanest trained step t = 1/K (for K < 1000, 1e-3 would need
    # extrapolating log alpha past 0).
    t_end = max(t_end, 1.0 / schedule.num_steps)
    if spacing == "time_uniform":
        ts = np.linspace(1.0, t_end, nfe + 1)[np.cumsum([0] + orders)]
    elif spacing == "logSNR":  # outer steps uniform in lambda
        lams = np.linspace(
            sch.lambda_at(schedule, 1.0), sch.lambda_at(schedule, t_end), len(orders) + 1
        )
        ts = sch.t_of_lambda(schedule, lams)
    else:
        raise ValueError(f"unknown DPM-Solver spacing {spacing!r}")
    plan = []
    for i, o in enumerate(orders):
        s, t = _point(schedule, ts[i]), _point(schedule, ts[i + 1])
        h = t.lam - s.lam
        rs = {1: (), 2: (0.5,), 3: (1.0 / 3.0, 2.0 / 3.0)}[o]
        mids = tuple(_point(schedule, float(sch.t_of_lambda(schedule, s.lam + r * h))) for r in rs)
        plan.append((o, s, mids, t))
    return plan


def dpm_solver_sample(
    eps_fn: EpsFn,
    schedule: Schedule,
    a_t: jax.Array,
    nfe: int = 15,
    order: int = 3,
    t_end: float = 1e-3,
    clip_denoised: bool = True,
    policy_scale: float = 1.0,
    spacing: str = "time_uniform",
) -> jax.Array:
    """Integrate the probability-flow ODE from t = 1 to t_end with `nfe` network evaluations."""

    def model(a, p: _Point):
        eps = eps_fn(a, jnp.float32(p.k)) * policy_scale
        if clip_denoised:
            # Clip the implied a_0 to the action box and re-derive the noise consistent with it.
            alpha = np.exp(p.log_alpha)
            a0 = jnp.clip((a - p.sigma * eps) / alpha, -1.0, 1.0)
            eps = (a - alpha * a0) / p.sigma
        return eps

    x = a_t
    for o, s, mids, t in dpm_solver_plan(schedule, nfe, order, t_end, spacing):
        h = t.lam - s.lam
        e_s = model(x, s)
        if o == 1:  # DDIM
            x = np.exp(t.log_alpha - s.log_alpha) * x - t.sigma * np.expm1(h) * e_s
        elif o == 2:
            (s1,) = mids
            r1 = 0.5
            x1 = np.exp(s1.log_alpha - s.log_alpha) * x - s1.sigma * np.expm1(r1 * h) * e_s
            e_1 = model(x1, s1)
            x = (
                np.exp(t.log_alpha - s.log_alpha) * x
                - t.sigma * np.expm1(h) * e_s
                - (0.5 / r1) * t.sigma * np.expm1(h) * (e_1 - e_s)
            )
        else:
            s1, s2 = mids
            r1, r2 = 1.0 / 3.0, 2.0 / 3.0
            phi_22 = np.expm1(r2 * h) / (r2 * h) - 1.0
            phi_2 = np.expm1(h) / h - 1.0
            x1 = np.exp(s1.log_alpha - s.log_alpha) * x - s1.sigma * np.expm1(r1 * h) * e_s
            e_1 = model(x1, s1)
            x2 = (
                np.exp(s2.log_alpha - s.log_alpha) * x
                - s2.sigma * np.expm1(r2 * h) * e_s
                - (r2 / r1) * s2.sigma * phi_22 * (e_1 - e_s)
            )
            e_2 = model(x2, s2)
            x = (
                np.exp(t.log_alpha - s.log_alpha) * x
                - t.sigma * np.expm1(h) * e_s
                - (1.0 / r2) * t.sigma * phi_2 * (e_2 - e_s)
            )
    return jnp.clip(x, -1.0, 1.0) if clip_denoised else x


# ---------------------------------------------------------------- entry points


def sample(
    eps_fn: EpsFn, schedule: Schedule, key: jax.Array, shape: tuple, cfg: SamplingConfig
) -> jax.Array:
    """Draw a_K = init_noise_scale * N(0, I) of `shape` and run the configured reverse process."""
    k_init, k_chain = jax.random.split(key)
    a_t = cfg.init_noise_scale * jax.random.normal(k_init, shape, jnp.float32)
    if cfg.method == "ddpm":
        return ddpm_sample(eps_fn, schedule, a_t, k_chain, cfg.clip_denoised, cfg.policy_scale)
    if cfg.method == "dpm_solver":
        return dpm_solver_sample(
            eps_fn,
            schedule,
            a_t,
            cfg.nfe,
            cfg.order,
            cfg.t_end,
            cfg.clip_denoised,
            cfg.policy_scale,
            cfg.spacing,
        )
    raise ValueError(f"unknown sampling method {cfg.method!r}")


def energy_based_selection(
    key: jax.Array, candidates: jax.Array, q_values: jax.Array, temperature: float = 1.0
) -> jax.Array:
    """Alg. 2: pick one of N candidates (N, B, A) per row with p ∝ exp(Q / T), Q of shape (N, B)."""
    if temperature <= 0:
        idx = jnp.argmax(q_values, axis=0)
    else:
        idx = jax.random.categorical(key, q_values / temperature, axis=0)
    return jnp.take_along_axis(candidates, idx[None, :, None], axis=0)[0]
