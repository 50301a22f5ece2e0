"""A small version of benchmarks/sampler_fidelity.py: the samplers on two narrow modes (+-0.3,
sd 0.05, equal weights) in 1-D with the exact noise predictor of the mixture, so every error is the
sampler's. The orderings asserted are the ones the benchmark measures (its JSON under
benchmarks/results/): more NFE is not worse for the DPM-Solver family members below, DPM-Solver++
with steps uniform in log-SNR puts far fewer samples between the modes than EDP's DPM-Solver-15
(time-uniform steps) at the same 15 NFE, and DDPM over its full K = 1000 steps is near exact.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_edp.diffusion import schedules as sch
from mjx_edp.diffusion.samplers import SamplingConfig

ROOT = Path(__file__).resolve().parents[1]
N = 8000
NFES = (5, 10, 15, 25)
# (method, order, spacing): EDP's sampler and the two DPM-Solver++ variants on log-SNR steps.
FAMILY = {
    "dpm_solver-3 time_uniform": ("dpm_solver", 3, "time_uniform"),
    "dpm_solver_pp_2m logsnr": ("dpm_solver_pp_2m", 3, "logsnr"),
    "dpm_solver_pp_3s logsnr": ("dpm_solver_pp_3s", 3, "logsnr"),
}
TOL = 0.005  # on the between-mode share and on SW1 (its Monte-Carlo floor here is ~0.003)


def _load_benchmark():
    path = ROOT / "benchmarks" / "sampler_fidelity.py"
    spec = importlib.util.spec_from_file_location("sampler_fidelity", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def bench():
    return _load_benchmark()


@pytest.fixture(scope="module")
def measured(bench):
    mix = bench.TARGETS["1d_two_narrow"]
    dirs = bench.projections(1, 1)
    ref = bench.sorted_projections(bench.exact_samples(mix, N, seed=1), dirs)

    def run(label, nfe, schedule, cfg):
        s = bench.Sampler(label, cfg.spacing, nfe, schedule, cfg)
        x, _, _ = bench.run_sampler(mix, s, N, seed=0)
        return bench.fidelity(mix, x, ref, dirs)

    out = {"ddpm": run("ddpm", 1000, ("linear", 1000), SamplingConfig(method="ddpm"))}
    for name, (method, order, spacing) in FAMILY.items():
        for nfe in NFES:
            cfg = SamplingConfig(method=method, nfe=nfe, order=order, spacing=spacing)
            out[name, nfe] = run(name, nfe, ("linear", 1000), cfg)
    return out


def test_mixture_noise_predictor_is_minus_sigma_times_the_score(bench):
    # eps*(x, t) = -sigma_t grad log p_t(x), p_t the noised mixture, checked with autodiff.
    mix = bench.TARGETS["1d_mixed"]
    schedule = sch.make_schedule("linear", 1000)
    eps_fn = bench.mixture_eps_fn(mix, schedule)
    w, mu, sd = (jnp.asarray(v, jnp.float32) for v in mix.arrays)
    x = jnp.linspace(-1.2, 1.2, 25)[:, None]

    def log_p(x1, alpha, sigma):
        c = alpha**2 * sd[:, 0] ** 2 + sigma**2
        z = (x1[0] - alpha * mu[:, 0]) ** 2 / c
        return jax.nn.logsumexp(jnp.log(w) - 0.5 * (z + jnp.log(c)))

    score = jax.jit(jax.vmap(jax.grad(log_p), in_axes=(0, None, None)))
    for k in (0.0, 10.0, 200.0, 999.0):
        alpha = float(np.exp(sch.log_alpha_at(schedule, (k + 1) / 1000)))
        sigma = float(np.sqrt(1 - alpha**2))
        want = -sigma * score(x, alpha, sigma)
        np.testing.assert_allclose(eps_fn(x, jnp.float32(k)), want, rtol=2e-3, atol=2e-4)


@pytest.mark.parametrize("name", list(FAMILY))
def test_more_nfe_is_not_worse(measured, name):
    for lo, hi in zip(NFES[:-1], NFES[1:], strict=True):
        a, b = measured[name, lo], measured[name, hi]
        assert b["outlier"] <= a["outlier"] + TOL, (name, lo, hi, a, b)
        assert b["sw1"] <= a["sw1"] + TOL, (name, lo, hi, a, b)


def test_dpm_solver_pp_beats_edps_sampler_at_15_nfe(measured):
    edp = measured["dpm_solver-3 time_uniform", 15]
    assert edp["outlier"] > 0.08  # the failure being fixed: ~16% between the modes
    for name in ("dpm_solver_pp_2m logsnr", "dpm_solver_pp_3s logsnr"):
        pp = measured[name, 15]
        assert pp["outlier"] < 0.25 * edp["outlier"] and pp["sw1"] < 0.5 * edp["sw1"], (name, pp)


def test_full_ddpm_is_near_exact(measured):
    # SW1's floor at this N is ~0.005-0.01: the two modes' masses in two exact draws differ by
    # ~1% (the sd of a share is 0.5 / sqrt(N)), moved 0.6 apart. EDP's DPM-Solver-15: ~0.05.
    d = measured["ddpm"]
    assert d["outlier"] < 0.01 and d["sw1"] < 0.02 and d["mass_err"] < 0.03, d
    assert d["sw1"] < 0.5 * measured["dpm_solver-3 time_uniform", 15]["sw1"]


@pytest.mark.slow
def test_benchmark_smoke(bench, tmp_path):
    out = tmp_path / "fidelity.json"
    args = ["--samples", "256", "--nfe", "5", "--spacings", "logsnr", "--repeats", "1"]
    result = bench.main([*args, "--targets", "1d_two_narrow,6d_mixed", "--out", str(out)])
    assert json.loads(out.read_text()) == json.loads(json.dumps(result))
    rows = result["targets"]["6d_mixed"]["rows"]
    assert {r["sampler"] for r in rows} >= {"ddpm", "dpm_solver-3", "dpm_solver_pp_2m"}
    assert all(0 <= r["outlier"] <= 1 and r["sw1"] >= 0 and r["ms"] > 0 for r in rows)
    assert result["targets"]["1d_two_narrow"]["best"][0]["nfe"] == 5
