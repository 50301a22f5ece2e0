"""How faithfully each sampler draws from a target whose noise predictor is known exactly: DDPM,
DPM-Solver orders 1-3 (Lu et al., 2022a) and DPM-Solver++ 2M / 3S (Lu et al., 2022b) under each
outer-step spacing, at 5-50 network evaluations (NFE), on Gaussian mixtures inside [-1, 1].

    python benchmarks/sampler_fidelity.py --out benchmarks/results/sampler_fidelity_cpu.json
    python benchmarks/sampler_fidelity.py --samples 200000 --targets 6d_mixed   # GPU, less noise

The noise predictor is the exact one, so every error measured is the sampler's (discretisation),
not a network's. For a_0 ~ sum_j w_j N(mu_j, diag s_j^2) the forward process x_t = alpha_t a_0 +
sigma_t eps gives the marginal p_t(x) = sum_j w_j N(x; alpha_t mu_j, C_j), C_j = alpha_t^2 s_j^2 +
sigma_t^2, and the optimal predictor (Tweedie) is eps*(x, t) = -sigma_t grad log p_t(x) =
sum_j gamma_j(x) sigma_t C_j^{-1} (x - alpha_t mu_j): each component's exact predictor, weighted by
its posterior responsibility gamma_j(x) ∝ w_j N(x; alpha_t mu_j, C_j). alpha_t is the project's
(`schedules.log_alpha_at` on the agents' own schedule: EDP's linear K = 1000, and Diffusion-QL's
vp for its DDPM), evaluated where the samplers ask, so the samplers run as the agents run them:
`samplers.sample` with the predicted a_0 clipped to the box and the output clipped.

Samplers: DDPM over all K = 1000 steps of the linear schedule (EDP's native chain, 1000 NFE), and
DDPM with K = NFE on the vp schedule (Diffusion-QL's form; the linear schedule has beta > 1 for
K <= 20), then the ODE solvers on the linear K = 1000 schedule. Metrics against exact draws (also
clipped to the box, as the samplers' output is):
- `outlier`: the share of samples more than 3 sd from every mode (standardised distance to each
  component over chi^2_D's 99.73% point: 3 sd in 1-D); exact draws put 0.27% there;
- `mass_err`: max_j |share assigned to mode j - w_j|, each sample assigned to its most likely
  component; all shares in the JSON (the exact draws' shares show the Monte-Carlo floor);
- `sw1`: sliced Wasserstein-1 to an independent set of exact draws (W1 in 1-D; the mean W1 over
  `--projections` random directions in D > 1); `sw1_floor` is that of two exact sets;
- `ms`: wall time per jit-compiled call drawing `--samples` samples (best of `--repeats`, after a
  warm-up), with the device named; compile time is reported apart (the mixture's parameters are
  arguments, so targets of one dimension share each compiled sampler: "shared"). The exact
  predictor is cheap, so this times the sampler's own arithmetic; with a network each NFE costs
  a forward pass, and the time is that NFE's multiple of one.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from scipy import special, stats

from mjx_edp.run import runinfo

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from mjx_edp.diffusion import samplers  # noqa: E402
from mjx_edp.diffusion import schedules as sch  # noqa: E402
from mjx_edp.diffusion.samplers import SamplingConfig  # noqa: E402

NFES = (5, 10, 15, 25, 50)
EDP_SCHEDULE = ("linear", 1000)  # EDP's diffusion policy (agents.config.EDPConfig)
DQL_SCHEDULE = "vp"  # Diffusion-QL's (K = 5)


@dataclasses.dataclass(frozen=True)
class Mixture:
    """sum_j w_j N(mu_j, diag(sd_j^2)); means (J, D), sds (J, D)."""

    weights: tuple
    means: tuple
    sds: tuple

    @property
    def arrays(self):
        return (np.asarray(x, np.float64) for x in (self.weights, self.means, self.sds))

    @property
    def dim(self) -> int:
        return int(np.asarray(self.means).shape[1])


TARGETS = {
    # The failure case of EDP's sampler: two narrow modes, equal weights.
    "1d_two_narrow": Mixture(weights=(0.5, 0.5), means=((-0.3,), (0.3,)), sds=((0.05,), (0.05,))),
    # One wide and two narrow modes, unequal weights, every mode's 3 sd inside [-1, 1].
    "1d_mixed": Mixture(
        weights=(0.5, 0.3, 0.2),
        means=((-0.55,), (0.15,), (0.6,)),
        sds=((0.12,), (0.04,), (0.05,)),
    ),
    # An action-sized (6-D, as hopper/walker2d/halfcheetah) mixture: wide, narrow and
    # anisotropic modes, unequal weights, every mode's 3 sd box inside [-1, 1]^6.
    "6d_mixed": Mixture(
        weights=(0.4, 0.3, 0.2, 0.1),
        means=(
            (0.5, 0.5, -0.5, 0.0, 0.3, -0.3),
            (-0.5, 0.0, 0.5, 0.5, -0.3, 0.3),
            (0.0, -0.5, 0.0, -0.5, 0.5, 0.5),
            (-0.5, 0.5, 0.5, -0.5, 0.0, -0.6),
        ),
        sds=(
            (0.15,) * 6,
            (0.05,) * 6,
            (0.05,) * 6,
            (0.1, 0.05, 0.1, 0.05, 0.1, 0.05),
        ),
    ),
}


# ---------------------------------------------------------------- the exact predictor


def mixture_params(mix: Mixture, components: int | None = None):
    """(log w, mu, sd) as float32 arrays, padded with weightless components to `components` (so
    mixtures of one dimension share compiled samplers: the parameters are arguments)."""
    w, mu, sd = mix.arrays
    pad = (components or len(w)) - len(w)
    with np.errstate(divide="ignore"):
        log_w = np.log(np.concatenate([w, np.zeros(pad)]))  # -inf: responsibility 0
    mu = np.concatenate([mu, np.zeros((pad, mix.dim))])
    sd = np.concatenate([sd, np.ones((pad, mix.dim))])
    return tuple(jnp.asarray(v, jnp.float32) for v in (log_w, mu, sd))


def mixture_eps_fn(mix, schedule: sch.Schedule):
    """eps*(x, k) of the mixture (a `Mixture` or its `mixture_params`) under `schedule` (module
    docstring): the noise predictor with the samplers' signature (`k` a float step index,
    t_k = (k + 1) / K)."""
    ts, la = (jnp.asarray(v, jnp.float32) for v in sch.continuous_tables(schedule))
    log_w, mu, sd = mixture_params(mix) if isinstance(mix, Mixture) else mix

    def eps_fn(x, k):
        t = (k + 1.0) / schedule.num_steps
        log_alpha = jnp.interp(t, ts, la)
        alpha = jnp.exp(log_alpha)
        sigma2 = -jnp.expm1(2.0 * log_alpha)
        c = alpha**2 * sd**2 + sigma2  # (J, D)
        diff = x[..., None, :] - alpha * mu  # (..., J, D)
        logp = log_w - 0.5 * jnp.sum(diff**2 / c + jnp.log(c), -1)  # log w_j N(x; alpha mu_j, C_j)
        gamma = jax.nn.softmax(logp, axis=-1)
        return jnp.sqrt(sigma2) * jnp.sum(gamma[..., None] * diff / c, -2)

    return eps_fn


def exact_samples(mix: Mixture, n: int, seed: int) -> np.ndarray:
    w, mu, sd = mix.arrays
    rng = np.random.default_rng(seed)
    j = rng.choice(len(w), size=n, p=w)
    x = mu[j] + sd[j] * rng.standard_normal((n, mix.dim))
    return np.clip(x, -1.0, 1.0)  # as the samplers' output is


# ---------------------------------------------------------------- metrics


def _log_components(mix: Mixture, x: np.ndarray):
    """(standardised squared distance to each mode, log w_j N(x; mu_j, s_j)), each (n, J)."""
    w, mu, sd = mix.arrays
    z2 = np.sum(((x[:, None, :] - mu) / sd) ** 2, -1)
    return z2, np.log(w) - 0.5 * z2 - np.sum(np.log(sd), -1)


def outlier_share(mix: Mixture, x: np.ndarray) -> float:
    """Share of samples more than "3 sd" from every mode: z^2 over chi^2_D's 3-sigma point."""
    level = stats.chi2.ppf(special.erf(3.0 / np.sqrt(2.0)), mix.dim)  # 9.0 in 1-D
    z2, _ = _log_components(mix, x)
    return float(np.mean(z2.min(1) > level))


def mode_masses(mix: Mixture, x: np.ndarray) -> np.ndarray:
    _, logp = _log_components(mix, x)
    return np.bincount(np.argmax(logp, 1), minlength=len(mix.weights)) / x.shape[0]


def projections(dim: int, count: int, seed: int = 0) -> np.ndarray:
    """Unit directions (count, dim); the axis itself in 1-D (sliced W1 is W1 there)."""
    if dim == 1:
        return np.ones((1, 1))
    v = np.random.default_rng(seed).standard_normal((count, dim))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def sorted_projections(x: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """The samples projected on each direction, sorted: (n, directions)."""
    return np.sort(x @ dirs.T, axis=0)


def sliced_w1(px: np.ndarray, py: np.ndarray) -> float:
    """Mean over directions of W1 between two equal-sized sets of `sorted_projections`."""
    n = min(len(px), len(py))
    return float(np.mean(np.abs(px[:n] - py[:n])))


def fidelity(mix: Mixture, x: np.ndarray, ref_proj: np.ndarray, dirs: np.ndarray) -> dict:
    """The metrics of samples `x` against exact draws (their `sorted_projections` on `dirs`)."""
    masses = mode_masses(mix, x)
    w = np.asarray(mix.weights)
    return dict(
        outlier=outlier_share(mix, x),
        mass_err=float(np.max(np.abs(masses - w))),
        masses=[float(m) for m in masses],
        sw1=sliced_w1(sorted_projections(x, dirs), ref_proj),
    )


# ---------------------------------------------------------------- samplers


@dataclasses.dataclass(frozen=True)
class Sampler:
    label: str  # e.g. "dpm_solver-3", "dpm_solver_pp_2m", "ddpm"
    spacing: str  # "-" for DDPM
    nfe: int
    schedule: tuple[str, int]
    config: SamplingConfig


def sampler_grid(nfes=NFES, spacings=samplers.SPACINGS) -> list[Sampler]:
    out = [Sampler("ddpm", "-", EDP_SCHEDULE[1], EDP_SCHEDULE, SamplingConfig(method="ddpm"))]
    for n in nfes:
        cfg = SamplingConfig(method="ddpm")
        out.append(Sampler(f"ddpm (vp K={n})", "-", n, (DQL_SCHEDULE, n), cfg))
    for spacing in spacings:
        for order in (1, 2, 3):
            for n in nfes:
                cfg = SamplingConfig(method="dpm_solver", nfe=n, order=order, spacing=spacing)
                out.append(Sampler(f"dpm_solver-{order}", spacing, n, EDP_SCHEDULE, cfg))
        for method in ("dpm_solver_pp_2m", "dpm_solver_pp_3s"):
            for n in nfes:
                cfg = SamplingConfig(method=method, nfe=n, spacing=spacing)
                out.append(Sampler(method, spacing, n, EDP_SCHEDULE, cfg))
    return out


_COMPILED: dict = {}


def compiled_sampler(s: Sampler, n: int, dim: int, components: int):
    """(compiled fn(key, mixture params) -> (n, dim) samples, compile seconds; 0 when cached)."""
    key = (s, n, dim, components)
    if key in _COMPILED:
        return _COMPILED[key], 0.0
    schedule = sch.make_schedule(*s.schedule)

    def draw(key, params):
        eps_fn = mixture_eps_fn(params, schedule)
        return samplers.sample(eps_fn, schedule, key, (n, dim), s.config)

    params = (
        jnp.zeros(components),
        jnp.zeros((components, dim)),
        jnp.ones((components, dim)),
    )
    t = time.perf_counter()
    _COMPILED[key] = jax.jit(draw).lower(jax.random.key(0), params).compile()
    return _COMPILED[key], time.perf_counter() - t


def run_sampler(mix: Mixture, s: Sampler, n: int, seed: int = 0, repeats: int = 0, components=None):
    """(samples as float64 numpy, compile s, best ms per call or None when repeats == 0)."""
    components = components or len(mix.weights)
    fn, compile_s = compiled_sampler(s, n, mix.dim, components)
    params = mixture_params(mix, components)
    x = np.asarray(jax.block_until_ready(fn(jax.random.key(seed), params)), np.float64)  # warm-up
    best = None
    for r in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(jax.random.key(seed + 1 + r), params))
        dt = (time.perf_counter() - t) * 1e3
        best = dt if best is None else min(best, dt)
    return x, compile_s, best


# ---------------------------------------------------------------- the run


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--targets", default=",".join(TARGETS), help=f"of {list(TARGETS)}")
    p.add_argument("--samples", type=int, default=20000, help="samples per sampler and target")
    p.add_argument("--nfe", default=",".join(map(str, NFES)), help="NFE values, comma-separated")
    p.add_argument("--spacings", default=",".join(samplers.SPACINGS))
    p.add_argument("--projections", type=int, default=500, help="sliced-W1 directions (D > 1)")
    p.add_argument("--repeats", type=int, default=3, help="timed calls per sampler (best kept)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="write the results as JSON here")
    return p.parse_args(argv)


def _fmt_row(r: dict) -> str:
    ms = "-" if r["ms"] is None else f"{r['ms']:8.2f}"
    compile_s = "shared" if r["compile_s"] is None else f"{r['compile_s']:6.2f}"
    return (
        f"  {r['sampler']:<18} {r['spacing']:<14} {r['nfe']:5d}  {100 * r['outlier']:7.2f}%  "
        f"{r['mass_err']:8.4f}  {r['sw1']:8.4f}  {ms:>8}  {compile_s:>7}"
    )


HEADER = (
    f"  {'sampler':<18} {'spacing':<14} {'NFE':>5}  {'outlier':>8}  {'mass_err':>8}  "
    f"{'SW1':>8}  {'ms/call':>8}  {'compile':>7}"
)


def best_at(rows: list[dict], nfe: int) -> dict:
    """The best ODE solver at `nfe` by SW1 and by outlier share, beside EDP's own sampler
    (DPM-Solver-3 time-uniform) and DDPM (vp, K = nfe); ratios are EDP's over the best's."""
    at = [r for r in rows if r["nfe"] == nfe]
    ode = [r for r in at if not r["sampler"].startswith("ddpm")]

    def pick(r):
        return dict(sampler=f"{r['sampler']} {r['spacing']}", sw1=r["sw1"], outlier=r["outlier"])

    edp = [r for r in ode if r["sampler"] == "dpm_solver-3" and r["spacing"] == "time_uniform"]
    by_sw1 = min(ode, key=lambda r: r["sw1"])
    by_out = min(ode, key=lambda r: (r["outlier"], r["sw1"]))
    out = dict(nfe=nfe, best_sw1=pick(by_sw1), best_outlier=pick(by_out))
    out["ddpm_vp"] = [pick(r) for r in at if r["sampler"].startswith("ddpm")]
    if edp:
        e = edp[0]
        out["edp_default"] = pick(e)
        out["sw1_ratio_default_over_best"] = e["sw1"] / by_sw1["sw1"]
        out["outlier_ratio_default_over_best"] = (
            e["outlier"] / by_out["outlier"] if by_out["outlier"] > 0 else None
        )
    return out


def main(argv=None) -> dict:
    args = parse_args(argv)
    names = [t for t in args.targets.split(",") if t]
    unknown = sorted(set(names) - set(TARGETS))
    if unknown:
        raise SystemExit(f"unknown target(s) {unknown}; choose from {list(TARGETS)}")
    nfes = tuple(int(x) for x in args.nfe.split(","))
    spacings = tuple(samplers.spacing_name(s) for s in args.spacings.split(","))
    device = f"{jax.devices()[0].device_kind} ({jax.default_backend()}, {os.cpu_count()} cores)"
    print(f"device: {device}; {args.samples} samples per sampler; jax {jax.__version__}")
    grid = sampler_grid(nfes, spacings)
    # Targets of one dimension share compiled samplers (mixture parameters are arguments).
    components = {}
    for name in names:
        mix = TARGETS[name]
        components[mix.dim] = max(components.get(mix.dim, 0), len(mix.weights))
    start = time.perf_counter()
    results = {}
    for name in names:
        mix = TARGETS[name]
        dirs = projections(mix.dim, args.projections, args.seed)
        ref = sorted_projections(exact_samples(mix, args.samples, args.seed + 1), dirs)
        other = exact_samples(mix, args.samples, args.seed + 2)
        exact = fidelity(mix, other, ref, dirs)
        print(
            f"\n{name} (D={mix.dim}, weights {list(mix.weights)}): exact draws: outlier "
            f"{100 * exact['outlier']:.2f}%, mass_err {exact['mass_err']:.4f}, "
            f"SW1 floor {exact['sw1']:.4f}"
        )
        print(HEADER)
        rows = []
        for s in grid:
            x, compile_s, ms = run_sampler(
                mix, s, args.samples, args.seed, args.repeats, components[mix.dim]
            )
            compile_s = compile_s or None  # None: compiled for an earlier target of this D
            row = dict(sampler=s.label, spacing=s.spacing, nfe=s.nfe, schedule=list(s.schedule))
            row |= fidelity(mix, x, ref, dirs) | dict(ms=ms, compile_s=compile_s)
            rows.append(row)
            print(_fmt_row(row), flush=True)
        summary = [best_at(rows, n) for n in nfes]
        for b in summary:
            if b["nfe"] == 15 and "edp_default" in b:
                print(
                    f"  at 15 NFE: best SW1 {b['best_sw1']['sampler']} ({b['best_sw1']['sw1']:.4f}"
                    f" vs EDP's {b['edp_default']['sw1']:.4f}, "
                    f"{b['sw1_ratio_default_over_best']:.1f}x); fewest outliers "
                    f"{b['best_outlier']['sampler']} ({100 * b['best_outlier']['outlier']:.2f}% "
                    f"vs {100 * b['edp_default']['outlier']:.2f}%)"
                )
        w, mu, sd = mix.arrays
        results[name] = dict(
            dim=mix.dim,
            weights=w.tolist(),
            means=mu.tolist(),
            sds=sd.tolist(),
            exact=exact,
            rows=rows,
            best=summary,
        )
    result = dict(
        **runinfo.provenance(__file__, argv),
        device=device,
        jax=jax.__version__,
        samples=args.samples,
        projections=args.projections,
        repeats=args.repeats,
        nfe=list(nfes),
        spacings=list(spacings),
        wall_s=time.perf_counter() - start,
        targets=results,
    )
    print(f"\n{result['wall_s']:.0f} s in all")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=2)
    return result


if __name__ == "__main__":
    main()
