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


def exact_eps_fn(schedule, mu=MU):
    ts, la = (jnp.asarray(v, jnp.float32) for v in sch.continuous_tables(schedule))
    d, u = (jnp.asarray(v, jnp.float32) for v in np.linalg.eigh(COV))
    mu = jnp.asarray(mu, jnp.float32)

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
    # Eager, not jitted: a jitted sampler is one program per NFE with every step unrolled (seconds
    # of XLA compile each); eager, every step reuses the same few small cached kernels.
    out = samplers.dpm_solver_sample(
        exact_eps_fn(schedule), schedule, x_t, nfe=nfe, order=order, clip_denoised=clip
    )
    _CACHE[key] = np.asarray(out, np.float64)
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


# ---------------------------------------------------------------- DPM-Solver++


def _pp(schedule, x_t, solver, nfe, spacing, clip=False):
    key = ("pp", solver, nfe, spacing, clip, x_t.shape)
    if key not in _CACHE:  # eager, as `_dpm` (jit under vmap: test_new_methods_under_jit_and_vmap)
        out = samplers.dpm_solver_pp_sample(
            exact_eps_fn(schedule), schedule, x_t, nfe, solver, clip_denoised=clip, spacing=spacing
        )
        _CACHE[key] = np.asarray(out, np.float64)
    return _CACHE[key]


@pytest.mark.parametrize("solver, order", [("2m", 2), ("3s", 3)])
def test_dpm_solver_pp_converges_to_the_exact_flow(setup, solver, order):
    # Steps uniform in lambda: the error falls at the solver's order as NFE doubles
    # (2M: ~4x per doubling; 3S: >= 8x), and reaches the exact map's mean and covariance.
    schedule, x_t = setup
    x_t = x_t[:5000]
    ref = exact_flow(schedule, x_t, 1e-3)
    err = {n: np.abs(_pp(schedule, x_t, solver, n, "logsnr") - ref).mean() for n in (15, 30, 60)}
    assert err[15] > err[30] > err[60], err
    assert err[30] / err[60] > 2.0**order - 1.0, err
    assert err[60] < {2: 1e-3, 3: 1e-4}[order], err
    fine = _pp(schedule, x_t, solver, 60, "logsnr")
    np.testing.assert_allclose(np.cov(fine.T), np.cov(ref.T), rtol=0.01)
    # Time-uniform steps (EDP's) converge too, slowly: the last step spans most of lambda's range.
    tu = {n: np.abs(_pp(schedule, x_t, solver, n, "time_uniform") - ref).mean() for n in (30, 60)}
    assert tu[60] < 0.5 * tu[30] and tu[60] < 2e-2, tu


def test_dpm_solver_pp_thresholds_to_the_box():
    # A predictor that claims zero noise makes the predicted a_0 = a_t / alpha, far outside the
    # box: thresholded, every sample stays in [-1, 1]; unthresholded it does not.
    zero = lambda x, k: jnp.zeros_like(x)  # noqa: E731
    schedule = sch.make_schedule("linear", 1000)
    x_t = jax.random.normal(jax.random.key(5), (512, 3))
    for solver in ("2m", "3s"):
        out = samplers.dpm_solver_pp_sample(zero, schedule, x_t, 15, solver, clip_denoised=True)
        assert float(jnp.abs(out).max()) <= 1.0 and bool(jnp.all(jnp.isfinite(out)))
        free = samplers.dpm_solver_pp_sample(zero, schedule, x_t, 15, solver, clip_denoised=False)
        assert float(jnp.abs(free).max()) > 10.0
    # A target with much of its mass past the box edge: samples in the box, none lost to NaN.
    eps = exact_eps_fn(schedule, mu=np.array([0.9, -0.9]))
    for method in ("dpm_solver_pp_2m", "dpm_solver_pp_3s"):
        cfg = samplers.SamplingConfig(method=method)
        out = samplers.sample(eps, schedule, jax.random.key(6), (4000, 2), cfg)
        assert float(jnp.abs(out).max()) <= 1.0 and bool(jnp.all(jnp.isfinite(out)))
        assert float(jnp.mean(out[:, 0] > 0.5)) > 0.7 and float(jnp.mean(out[:, 1] < -0.5)) > 0.7


def test_spacings_and_default_plan():
    schedule = sch.make_schedule("linear", 1000)
    # The default (EDP's) outer steps: a 15-cell time-uniform grid at the cumulative orders.
    plan = samplers.dpm_solver_plan(schedule, 15, 3, 1e-3)
    ts = np.linspace(1.0, 1e-3, 16)[[0, 3, 6, 9, 12, 14, 15]]
    got = [plan[0][1].k] + [t.k for *_, t in plan]
    np.testing.assert_allclose(got, sch.model_time(schedule, ts), rtol=0, atol=1e-9)
    for spacing in samplers.SPACINGS:
        g = samplers.time_grid(schedule, 10, 1e-3, spacing)
        assert (
            g[0] == pytest.approx(1.0) and g[-1] == pytest.approx(1e-3) and np.all(np.diff(g) < 0)
        )
    lam = sch.lambda_at(schedule, samplers.time_grid(schedule, 10, 1e-3, "logsnr"))
    np.testing.assert_allclose(np.diff(lam), np.diff(lam)[0], rtol=1e-6)
    assert samplers.spacing_name("logSNR") == "logsnr"  # the DPM-Solver code's spelling
    with pytest.raises(ValueError, match="time_quadratic"):
        samplers.dpm_solver_plan(schedule, 15, 3, 1e-3, "uniform")


def test_new_methods_under_jit_and_vmap():
    schedule = sch.make_schedule("linear", 1000)
    eps = exact_eps_fn(schedule)
    keys = jax.random.split(jax.random.key(7), 3)
    for method in ("dpm_solver_pp_2m", "dpm_solver_pp_3s"):
        cfg = samplers.SamplingConfig(method=method, nfe=6, spacing="logsnr")
        many = jax.jit(jax.vmap(lambda k, cfg=cfg: samplers.sample(eps, schedule, k, (4, 2), cfg)))
        out = many(keys)
        one = samplers.sample(eps, schedule, keys[1], (4, 2), cfg)
        np.testing.assert_allclose(out[1], one, atol=1e-5)
    with pytest.raises(ValueError, match="dpm_solver_pp_2m"):
        samplers.sample(eps, schedule, keys[0], (4, 2), samplers.SamplingConfig(method="pp"))


def test_agents_sample_with_dpm_solver_pp():
    """The critic's target a' (EDP-TD3 samples it from the target policy) and EAS candidates."""
    from mjx_edp.agents import edp, make_agent
    from mjx_edp.data.dataset import Transitions

    n = 64
    k1, k2 = jax.random.split(jax.random.key(8))
    obs = jax.random.normal(k1, (n, 2))
    batch = Transitions(
        obs=obs,
        action=jnp.tanh(jax.random.normal(k2, (n, 1))),
        reward=jnp.ones(n),
        next_obs=obs,
        terminal=jnp.zeros(n),
        timeout=jnp.zeros(n),
    )
    target = samplers.SamplingConfig(method="dpm_solver_pp_2m", nfe=3, spacing="logsnr")
    agent = make_agent("edp_td3", hidden=(32, 32), sampling=target)
    state = agent.init(jax.random.key(9), 2, 1)
    y = jax.jit(edp._sampled_target)(state, batch, batch.reward, jax.random.key(0))
    assert y.shape == (n,) and bool(jnp.all(jnp.isfinite(y)))
    eas = samplers.SamplingConfig(method="dpm_solver_pp_3s", nfe=4, num_candidates=4)
    act = jax.jit(lambda st, o, k: agent.act(st, o, k, eas))(state, obs[:5], jax.random.key(1))
    assert act.shape == (5, 1) and float(jnp.abs(act).max()) <= 1.0


# ---------------------------------------------------------------- the config keys


def test_spacing_and_t_end_are_config_keys_of_every_cli():
    from hydra import compose, initialize_config_module
    from omegaconf import OmegaConf

    from mjx_edp.conf import register_base
    from mjx_edp.eval import __main__ as eval_cli
    from mjx_edp.experiments import runner, tables
    from mjx_edp.run.config import ConfigError, RunConfig, parse_override
    from mjx_edp.run.setup import build_agent, eval_sampling

    # Defaults: today's sampler, unchanged.
    default = RunConfig().resolve()
    s = eval_sampling(default, build_agent(default))
    assert (s.method, s.nfe, s.order, s.spacing, s.t_end) == (
        "dpm_solver",
        15,
        3,
        "time_uniform",
        1e-3,
    )
    assert s == samplers.SamplingConfig(num_candidates=50)

    # Training CLI (Hydra).
    register_base()
    keys = ["sampling.spacing=logsnr", "sampling.t_end=0.002", "sampling.method=dpm_solver_pp_3s"]
    with initialize_config_module("mjx_edp.conf", version_base=None):
        tree = OmegaConf.to_container(compose("config", keys))
    cfg = RunConfig.from_dict(tree).resolve()
    cfg.validate_basic()
    s = eval_sampling(cfg, build_agent(cfg))
    assert (s.method, s.spacing, s.t_end) == ("dpm_solver_pp_3s", "logsnr", 0.002)

    # Evaluation CLI.
    args = eval_cli.parse(["run=r", "sampling.spacing=time_quadratic", "sampling.t_end=0.002"])
    assert args.sampling == (("spacing", "time_quadratic"), ("t_end", 0.002))
    RunConfig().with_sampling(**dict(args.sampling)).validate_basic()

    # Experiments runner (--set).
    settings = runner.Settings(overrides=(parse_override("sampling.spacing=logsnr"),))
    cfg = runner.train_config(tables.TABLES["locomotion"][0], settings)
    assert cfg.sampling.spacing == "logsnr"

    # Bad values: one line naming the key and the valid choices.
    for kw, message in (
        (
            {"spacing": "logSNR"},
            "sampling.spacing='logSNR' is not valid; choose from "
            "['time_uniform', 'logsnr', 'time_quadratic']",
        ),
        ({"method": "dpm_solver_pp"}, "'dpm_solver_pp_2m', 'dpm_solver_pp_3s'"),
        ({"t_end": 0.0}, "sampling.t_end=0.0: must be in (0, 1)"),
    ):
        with pytest.raises(ConfigError) as e:
            RunConfig().with_sampling(**kw).validate_basic()
        assert message in str(e.value) and "\n" not in str(e.value)
    bad = runner.Settings(overrides=(("sampling.spacing", "uniform"),))
    with pytest.raises(runner.ExperimentError, match="sampling.spacing"):
        runner.train_config(tables.TABLES["locomotion"][0], bad)


def test_a_stored_config_keeps_the_sampler_it_ran_with():
    """A config.json or summary written before `sampling.spacing` / `t_end` were keys loads with
    the steps it was sampled with (time-uniform to 1e-3), not with today's defaults; one that
    names them keeps its own."""
    from mjx_edp.run.config import RunConfig

    old = RunConfig().to_dict()
    del old["sampling"]["spacing"], old["sampling"]["t_end"]
    cfg = RunConfig.from_stored(old)
    assert (cfg.sampling.spacing, cfg.sampling.t_end) == ("time_uniform", 1e-3)
    new = RunConfig().with_sampling(spacing="logsnr", t_end=2e-3).to_dict()
    cfg = RunConfig.from_stored(new)
    assert (cfg.sampling.spacing, cfg.sampling.t_end) == ("logsnr", 2e-3)
