"""Reverse-process samplers and action selection (appendix Alg. 2 and C.4).

- `ddpm_sample`: ancestral sampling over all K steps, posterior ("fixed small") variance,
  predicted a_0 clipped (Ho et al. 2020).
- `dpm_solver_sample`: DPM-Solver (Lu et al. 2022a) in noise-prediction form on the discrete VP
  schedule, single-step orders 1-3 ("DPM-Solver-fast" step plan), time-uniform outer steps and
  t_end = 1e-3 by default (EDP's). Order 1 is DDIM. All time points and coefficients are
  compile-time constants.
- `dpm_solver_pp_sample`: DPM-Solver++ (Lu et al. 2022b, arXiv 2211.01095): the same ODE solved
  in data-prediction form (the predicted a_0, thresholded to the action box), multistep order 2
  ("2M", Alg. 2) or single-step order 3 ("3S", DPM-Solver-fast's step plan).
- Outer-step spacings (`SPACINGS`): uniform in t (EDP's), uniform in half log-SNR lambda, or
  uniform in sqrt(t) ("time_quadratic"), the three of the DPM-Solver code.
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

METHODS = ("dpm_solver", "ddpm", "dpm_solver_pp_2m", "dpm_solver_pp_3s")
SPACINGS = ("time_uniform", "logsnr", "time_quadratic")


@dataclasses.dataclass(frozen=True)
class SamplingConfig:
    """How actions are drawn from a diffusion policy (every evaluation trick is a named option)."""

    method: str = "dpm_solver"  # one of METHODS; "ddpm" runs all K steps (nfe ignored)
    nfe: int = 15  # DPM-Solver / DPM-Solver++ network evaluations
    order: int = 3  # DPM-Solver order (1 = DDIM); the DPM-Solver++ method names fix theirs
    t_end: float = 1e-3  # where the ODE solvers stop (raised to 1/K, the cleanest trained step)
    spacing: str = "time_uniform"  # ODE solvers' steps, one of SPACINGS ("time_uniform": EDP's)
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


def spacing_name(spacing: str) -> str:
    """The canonical spelling of an outer-step spacing ("logSNR", the DPM-Solver code's, too)."""
    name = str(spacing).lower()
    if name not in SPACINGS:
        raise ValueError(f"unknown sampler spacing {spacing!r}; choose from {list(SPACINGS)}")
    return name


def time_grid(schedule: Schedule, n: int, t_end: float, spacing: str) -> np.ndarray:
    """n + 1 times from t = 1 down to t_end: uniform in t, in lambda (half log-SNR) or in sqrt(t)
    (the DPM-Solver code's "time_uniform", "logSNR" and "time_quadratic" skip types)."""
    spacing = spacing_name(spacing)
    if spacing == "time_uniform":
        return np.linspace(1.0, t_end, n + 1)
    if spacing == "time_quadratic":  # denser near t_end, where lambda changes fastest
        return np.linspace(1.0, np.sqrt(t_end), n + 1) ** 2
    lams = np.linspace(sch.lambda_at(schedule, 1.0), sch.lambda_at(schedule, t_end), n + 1)
    return sch.t_of_lambda(schedule, lams)


def _t_end(schedule: Schedule, t_end: float) -> float:
    # Never integrate below the cleanest trained step t = 1/K (for K < 1000, 1e-3 would need
    # extrapolating log alpha past 0).
    return max(t_end, 1.0 / schedule.num_steps)


def dpm_solver_plan(
    schedule: Schedule, nfe: int, order: int, t_end: float, spacing: str = "time_uniform"
):
    """[(order, s, intermediate points, t)] for each outer step.

    Time-based spacings as DPM-Solver-fast does them: the outer steps are the points of an
    `nfe`-step grid at the cumulative orders, so each step spans `order` grid cells (the final
    1st-order step spans one cell, not a sixth of the interval). logSNR: the outer steps
    themselves are uniform in lambda.
    """
    orders = dpm_solver_orders(nfe, order)
    t_end = _t_end(schedule, t_end)
    if spacing_name(spacing) == "logsnr":
        ts = time_grid(schedule, len(orders), t_end, spacing)
    else:
        ts = time_grid(schedule, nfe, t_end, spacing)[np.cumsum([0] + orders)]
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


# ---------------------------------------------------------------- DPM-Solver++


def dpm_solver_pp_sample(
    eps_fn: EpsFn,
    schedule: Schedule,
    a_t: jax.Array,
    nfe: int = 15,
    solver: str = "2m",
    t_end: float = 1e-3,
    clip_denoised: bool = True,
    policy_scale: float = 1.0,
    spacing: str = "time_uniform",
) -> jax.Array:
    """DPM-Solver++ (Lu et al., 2022b): the probability-flow ODE from t = 1 to t_end in
    data-prediction form, `nfe` network evaluations; `solver` "2m" (multistep, Alg. 2) or "3s"
    (single-step order 3 on DPM-Solver-fast's step plan, its last steps of order 2 (Alg. 1) and 1).

    The exact solution in lambda (Lu et al., 2022b, Sec. 4.1) is
        x_t = (sigma_t / sigma_s) x_s + sigma_t int_{lambda_s}^{lambda_t} e^l a_0(x_l) dl;
    with h = lambda_t - lambda_s its Taylor terms integrate to -alpha_t phi_1 a_0 + alpha_t h phi_2
    a_0' + ..., phi_1 = e^{-h} - 1, phi_2 = phi_1 / h + 1 (the functions below, of -h).

    Thresholding (Sec. 4.3): the paper's dynamic thresholding (Saharia et al., 2022) clips a_0 to
    [-s, s] and divides by s = max(1, p-th percentile of |a_0|), a statistic over many pixels.
    Actions have a known box and a handful of coordinates, so s is pinned at the box bound 1:
    static thresholding, a clip to [-1, 1]; the two coincide whenever that percentile lies inside
    the box. With `clip_denoised` every predicted a_0 and the returned action are clipped.
    """
    if solver not in ("2m", "3s"):
        raise ValueError(f"DPM-Solver++ solver must be '2m' or '3s', got {solver!r}")

    def model(a, p: _Point):
        # Data prediction from the noise predictor: a_0 = (a_t - sigma_t eps) / alpha_t.
        eps = eps_fn(a, jnp.float32(p.k)) * policy_scale
        a0 = (a - p.sigma * eps) * np.exp(-p.log_alpha)
        return jnp.clip(a0, -1.0, 1.0) if clip_denoised else a0

    def step(x, s: _Point, t: _Point, d):
        # x_t = (sigma_t / sigma_s) x_s - alpha_t (e^{-h} - 1) D: DPM-Solver++(1) (DDIM) with
        # D = a_0(x_s); Algs. 1 and 2 with their corrected D.
        h = t.lam - s.lam
        return (t.sigma / s.sigma) * x - np.exp(t.log_alpha) * np.expm1(-h) * d

    x = a_t
    if solver == "2m":
        pts = [
            _point(schedule, float(t))
            for t in time_grid(schedule, nfe, _t_end(schedule, t_end), spacing)
        ]
        m_prev = h_prev = None
        for s, t in zip(pts[:-1], pts[1:], strict=True):
            h = t.lam - s.lam
            m = model(x, s)
            if m_prev is None:  # Alg. 2, first step: first order
                d = m
            else:  # Alg. 2: r_i = h_{i-1} / h_i, D_i = (1 + 1/(2 r_i)) m_{i-1} - 1/(2 r_i) m_{i-2}
                r = h_prev / h
                d = (1.0 + 0.5 / r) * m - (0.5 / r) * m_prev
            x = step(x, s, t, d)
            m_prev, h_prev = m, h
        return jnp.clip(x, -1.0, 1.0) if clip_denoised else x

    for o, s, mids, t in dpm_solver_plan(schedule, nfe, 3, t_end, spacing):
        h = t.lam - s.lam
        m_s = model(x, s)
        if o == 1:
            x = step(x, s, t, m_s)
        elif o == 2:  # DPM-Solver++(2S), Alg. 1, r_1 = 1/2
            (s1,) = mids
            r1 = 0.5
            u = step(x, s, s1, m_s)
            m_1 = model(u, s1)
            x = step(x, s, t, (1.0 - 0.5 / r1) * m_s + (0.5 / r1) * m_1)
        else:  # third order, r_1 = 1/3, r_2 = 2/3 (the DPM-Solver-3 construction in a_0 form)
            s1, s2 = mids
            r1, r2 = 1.0 / 3.0, 2.0 / 3.0
            phi_22 = np.expm1(-r2 * h) / (r2 * h) + 1.0
            phi_2 = np.expm1(-h) / h + 1.0
            x1 = step(x, s, s1, m_s)
            m_1 = model(x1, s1)
            # x_{s2} = (sigma_{s2} / sigma_s) x_s - alpha_{s2} phi_1(r2 h) m_s
            #          + (r2 / r1) alpha_{s2} phi_22 (m_1 - m_s)
            x2 = step(x, s, s2, m_s) + (r2 / r1) * np.exp(s2.log_alpha) * phi_22 * (m_1 - m_s)
            m_2 = model(x2, s2)
            # x_t = (sigma_t / sigma_s) x_s - alpha_t phi_1(h) m_s
            #       + (1 / r2) alpha_t phi_2 (m_2 - m_s)
            x = step(x, s, t, m_s) + (1.0 / r2) * np.exp(t.log_alpha) * phi_2 * (m_2 - m_s)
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
    if cfg.method in ("dpm_solver_pp_2m", "dpm_solver_pp_3s"):
        return dpm_solver_pp_sample(
            eps_fn,
            schedule,
            a_t,
            cfg.nfe,
            cfg.method[-2:],
            cfg.t_end,
            cfg.clip_denoised,
            cfg.policy_scale,
            cfg.spacing,
        )
    raise ValueError(f"unknown sampling method {cfg.method!r}; choose from {list(METHODS)}")


def energy_based_selection(
    key: jax.Array, candidates: jax.Array, q_values: jax.Array, temperature: float = 1.0
) -> jax.Array:
    """Alg. 2: pick one of N candidates (N, B, A) per row with p ∝ exp(Q / T), Q of shape (N, B)."""
    if temperature <= 0:
        idx = jnp.argmax(q_values, axis=0)
    else:
        idx = jax.random.categorical(key, q_values / temperature, axis=0)
    return jnp.take_along_axis(candidates, idx[None, :, None], axis=0)[0]
