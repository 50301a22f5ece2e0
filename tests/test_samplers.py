"""Samplers against a Gaussian target whose exact noise predictor and probability-flow map are known.

For a_0 ~ N(mu, S) the noised marginal is N(alpha mu, C_t), C_t = alpha^2 S + sigma^2 I, so the
exact predictor is eps*(x, t) = sigma C_t^{-1} (x - alpha mu), and the ODE flow from t = 1 to t_end is
x -> alpha_e mu + C_e^{1/2} C_1^{-1/2} (x - alpha_1 mu) (all matrices commute: functions of S).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_edp.diffusion import samplers
from mjx_edp.diffusion import schedules as sch

# An action-like target: std ~0.5 inside [-1, 1], correlated.
MU = np.array([0.2, -0.1])
COV = np.array([[0.25, 0.1], [0.1, 0.2]])
N = 20000


def exact_eps_fn(schedule):
    ts, la = (jnp.asarray(v, jnp.float32) for v in sch.continuous_tables(schedule))
    d, u = (jnp.asarray(v, jnp.float32) for v in np.linalg.eigh(COV))
    mu = jnp.asarray(MU, jnp.float32)

    def eps_fn(x, k):
        t = (k + 1.0) / schedule.num_steps
        alpha = jnp.exp(jnp.interp(t, ts, la))
        sigma = jnp.sqrt(1.0 - alpha**2)
        # sigma C_t^{-1} (x - alpha mu) in the eigenbasis of S
        return sigma * (((x - alpha * mu) @ u) / (alpha**2 * d + sigma**2)) @ u.T

    return eps_fn


def exact_flow(schedule, x_t, t_end):
    d, u = np.linalg.eigh(COV)

    def sqrt_c(t):
        a = float(np.exp(sch.log_alpha_at(schedule, t)))
        return u @ np.diag(np.sqrt(a**2 * d + 1 - a**2)) @ u.T, a

    c1, a1 = sqrt_c(1.0)
    ce, ae = sqrt_c(t_end)
    return ae * MU + (np.asarray(x_t, np.float64) - a1 * MU) @ np.linalg.solve(c1, ce)


@pytest.fixture(scope="module")
def setup():
    schedule = sch.make_schedule("linear", 1000)
    x_t = jax.random.normal(jax.random.key(0), (N, 2))
    return schedule, x_t


_CACHE = {}


def _dpm(schedule, x_t, order, nfe=15, clip=False):
    key = (schedule.num_steps, order, nfe, clip, x_t.shape)
    if key in _CACHE:
        return _CACHE[key]
    fn = jax.jit(
        lambda x: samplers.dpm_solver_sample(
            exact_eps_fn(schedule), schedule, x, nfe=nfe, order=order, clip_denoised=clip
        )
    )
    _CACHE[key] = np.asarray(fn(x_t), np.float64)
    return _CACHE[key]


def test_dpm_solver_orders_plan():
    assert samplers.dpm_solver_orders(15, 3) == [3, 3, 3, 3, 2, 1]
    assert samplers.dpm_solver_orders(15, 2) == [2] * 7 + [1]
    assert samplers.dpm_solver_orders(15, 1) == [1] * 15
    for nfe in range(3, 20):
        for order in (1, 2, 3):
            assert sum(samplers.dpm_solver_orders(nfe, order)) == nfe


def test_dpm_solver_reproduces_gaussian(setup):
    schedule, x_t = setup
    # EDP's sampler (order 3, 15 NFE, time-uniform): the final 1st-order step over the steep end of
    # the schedule leaves a few per cent of variance error; it converges as NFE grows.
    out = _dpm(schedule, x_t, order=3)
    np.testing.assert_allclose(out.mean(0), MU, atol=5e-3)
    np.testing.assert_allclose(np.cov(out.T), COV, rtol=0.1)
    ref = exact_flow(schedule, x_t, 1e-3)  # same draws: removes the Monte-Carlo error
    fine = _dpm(schedule, x_t, order=3, nfe=60)
    np.testing.assert_allclose(np.cov(fine.T), np.cov(ref.T), rtol=0.015)
    np.testing.assert_allclose(np.cov(fine.T), COV, rtol=0.03)
    assert np.abs(fine - ref).mean() < 2e-3


def test_dpm_solver_third_order_beats_first(setup):
    schedule, x_t = setup
    ref = exact_flow(schedule, x_t, 1e-3)
    err = {o: np.abs(_dpm(schedule, x_t, order=o) - ref).mean() for o in (1, 3)}
    assert err[3] < 0.5 * err[1], err
    # and it converges faster: doubling NFE cuts order 3's error far more than order 1's
    err30 = {o: np.abs(_dpm(schedule, x_t, order=o, nfe=30) - ref).mean() for o in (1, 3)}
    assert err[1] / err30[1] < 2.5 < err[3] / err30[3], (err, err30)


def test_ddpm_reproduces_gaussian(setup):
    schedule, x_t = setup
    fn = jax.jit(
        lambda x, k: samplers.ddpm_sample(
            exact_eps_fn(schedule), schedule, x, k, clip_denoised=False
        )
    )
    out = np.asarray(fn(x_t, jax.random.key(1)), np.float64)
    np.testing.assert_allclose(out.mean(0), MU, atol=5e-3)
    np.testing.assert_allclose(np.cov(out.T), COV, rtol=0.05)


def test_clipping_and_initial_noise_scale(setup):
    schedule, _ = setup
    # A predictor that claims zero noise makes the implied a_0 = a_t / alpha, far outside the box.
    zero = lambda x, k: jnp.zeros_like(x)  # noqa: E731
    key = jax.random.key(2)
    for method in ("dpm_solver", "ddpm"):
        cfg = samplers.SamplingConfig(method=method)
        out = samplers.sample(zero, sch.make_schedule("linear", 100), key, (512, 3), cfg)
        assert float(jnp.abs(out).max()) <= 1.0
        # With init_noise_scale 0 the DPM-Solver ODE is deterministic: every row is identical.
    cfg = samplers.SamplingConfig(init_noise_scale=0.0)
    out = samplers.sample(exact_eps_fn(schedule), schedule, key, (8, 2), cfg)
    assert float(jnp.ptp(out, axis=0).max()) < 1e-6
    # ... and equals the exact flow of the zero noise: the mean of the target, up to t_end noise.
    np.testing.assert_allclose(
        np.asarray(out[0]), exact_flow(schedule, np.zeros((1, 2)), 1e-3)[0], atol=2e-3
    )


def test_policy_scaling_sharpens(setup):
    # tau > 1 scales the predicted noise: samples contract towards the mode (C.4).
    schedule, x_t = setup
    eps = exact_eps_fn(schedule)
    spread = {}
    for tau in (1.0, 1.5):
        out = samplers.dpm_solver_sample(
            eps, schedule, x_t[:4000], clip_denoised=False, policy_scale=tau
        )
        spread[tau] = float(jnp.std(out - out.mean(0)))
    assert spread[1.5] < 0.8 * spread[1.0], spread


def test_eas_prefers_higher_q_as_gap_grows():
    n_cand, batch = 5, 20000
    cands = jnp.broadcast_to(
        jnp.arange(n_cand, dtype=jnp.float32)[:, None, None], (n_cand, batch, 1)
    )
    freq = []
    for gap in (0.0, 1.0, 3.0):
        q = jnp.zeros((n_cand, batch)).at[n_cand - 1].set(gap)
        pick = samplers.energy_based_selection(jax.random.key(3), cands, q)[:, 0]
        f = float(jnp.mean(pick == n_cand - 1))
        expected = np.exp(gap) / (np.exp(gap) + n_cand - 1)  # the softmax of Alg. 2
        assert abs(f - expected) < 0.015, (gap, f, expected)
        freq.append(f)
    assert freq[0] < freq[1] < freq[2]
    # T <= 0 is the argmax
    q = jnp.zeros((n_cand, batch)).at[2].set(0.1)
    assert bool(jnp.all(samplers.energy_based_selection(jax.random.key(4), cands, q, 0.0) == 2))
