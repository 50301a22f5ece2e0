"""Where along the diffusion chain an EDP checkpoint's noise model is accurate, and where its
training gradient goes: a diagnostic for EDP-CRR / EDP-IQL's Gaussian surrogate.

    python scripts/diffusion_loss_by_step.py runs/hopper-medium__edp_iql --step 40000 \
        [--compare runs/hopper-medium__diffusion_bc] [--states 2048] [--bins 10] [--seed-index 0]

For `--states` dataset transitions it noises the dataset action at every diffusion step k of
`--bins` equal ranges of [0, K) and reports per range, as one JSON object:
- `l_diff`: L_diff (Eqn 5), E||eps - eps_theta(a_k, k; s)||^2 / d, of the checkpoint (and of
  `--compare`'s checkpoint at the same step);
- `grad_l_diff` / `grad_surrogate`: the mean norm of the gradient, with respect to the network's
  output eps_theta, of L_diff and of the surrogate -w log N(a; a_hat0, I) (Eqn 13 with a_hat0 from
  Eqn 9, clipped to the box), w = 1 and, for an IQL run, w = its weights (Eqn 20/22). The surrogate is
  a re-weighted diffusion loss, w (1 - abar_k) / abar_k ||eps - eps_theta||^2 / 2 where a_hat0 is
  inside the box and zero where it is clipped: its gradient share per range says which steps the
  improvement term trains;
- `clipped`: the fraction of a_hat0 entries at the +-1 bound (their surrogate gradient is zero);
- `param_grad_norm`: over training batches of 256 (k ~ U{0..K-1}, as in training), the global norm
  of the parameter gradient of L_diff, of the (weighted) surrogate and of their sum, beside the
  run's `grad_clip` (global-norm clipping scales the sum down to it).
"""

from __future__ import annotations

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np
import optax

from mjx_edp.agents import edp
from mjx_edp.diffusion import losses
from mjx_edp.diffusion.schedules import make_schedule
from mjx_edp.eval import probe


def _iql_weight(state: edp.EDPState, obs, act) -> jax.Array:
    cfg = state.config
    _, critic, value_net = edp._nets(cfg, state.act_dim)
    q_t = critic(state.critic_target, obs, act).min(0)
    v_s = value_net.apply(state.value, obs)[..., 0]
    return jnp.minimum(cfg.iql_weight_max, jnp.exp(cfg.iql_beta * (q_t - v_s)))


def per_step(state: edp.EDPState, obs, act, ks: np.ndarray, key, weight=None) -> dict:
    """Per diffusion step k (rows of `ks`): L_diff, both gradients' norms, the clipped share."""
    cfg = state.config
    noise_net = edp._nets(cfg, state.act_dim)[0]
    schedule = make_schedule(cfg.schedule, cfg.num_diffusion_steps)
    d = act.shape[-1]
    w = jnp.ones(act.shape[:1]) if weight is None else weight

    @jax.jit
    def one(k, key):
        k = jnp.full(act.shape[:1], k)
        eps = jax.random.normal(key, act.shape)
        a_k = losses.q_sample(schedule, act, k, eps)
        eps_pred = noise_net.apply(state.policy, obs, a_k, k.astype(jnp.float32))

        def l_diff(e):  # per sample, so the gradient is per sample
            return jnp.sum(jnp.square(eps - e)) / d

        def surrogate(e):
            a0 = losses.approximate_action(schedule, a_k, k, e)
            return -jnp.sum(w * edp._log_normal_unit(act, a0))

        g_diff = jax.grad(l_diff)(eps_pred)
        g_sur = jax.grad(surrogate)(eps_pred)
        a0 = losses.approximate_action(schedule, a_k, k, eps_pred, clip=False)
        return (
            jnp.mean(jnp.square(eps - eps_pred)),
            jnp.mean(jnp.linalg.norm(g_diff, axis=-1)),
            jnp.mean(jnp.linalg.norm(g_sur, axis=-1)),
            jnp.mean(jnp.abs(a0) >= 1.0),
        )

    out = [one(int(k), jax.random.fold_in(key, int(k))) for k in ks]
    return {
        name: np.array([float(o[i]) for o in out])
        for i, name in enumerate(("l_diff", "grad_l_diff", "grad_surrogate", "clipped"))
    }


def param_grad_norms(state: edp.EDPState, obs, act, key, weight=None, batches: int = 8) -> dict:
    """Mean global parameter-gradient norms of L_diff, the surrogate and their sum (eta = 1)."""
    cfg = state.config
    noise_net = edp._nets(cfg, state.act_dim)[0]
    schedule = make_schedule(cfg.schedule, cfg.num_diffusion_steps)

    @jax.jit
    def norms(key):
        k_rows, k_t, k_eps = jax.random.split(key, 3)
        rows = jax.random.randint(k_rows, (256,), 0, act.shape[0])
        o, a = obs[rows], act[rows]
        w = jnp.ones(256) if weight is None else weight[rows]
        k = jax.random.randint(k_t, (256,), 0, cfg.num_diffusion_steps)
        eps = jax.random.normal(k_eps, a.shape)
        a_k = losses.q_sample(schedule, a, k, eps)

        def terms(params):
            e = noise_net.apply(params, o, a_k, k.astype(jnp.float32))
            a0 = losses.approximate_action(schedule, a_k, k, e)
            return losses.diffusion_loss(eps, e), -jnp.mean(w * edp._log_normal_unit(a, a0))

        g_diff = jax.grad(lambda p: terms(p)[0])(state.policy)
        g_sur = jax.grad(lambda p: terms(p)[1])(state.policy)
        total = jax.tree.map(jnp.add, g_diff, g_sur)
        return jnp.stack(
            [optax.global_norm(g_diff), optax.global_norm(g_sur), optax.global_norm(total)]
        )

    n = np.mean([np.asarray(norms(jax.random.fold_in(key, i))) for i in range(batches)], 0)
    return {
        "l_diff": float(n[0]),
        "surrogate": float(n[1]),
        "sum": float(n[2]),
        "grad_clip": cfg.grad_clip,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run")
    p.add_argument("--step", type=int, required=True)
    p.add_argument("--compare", help="another EDP run (e.g. diffusion BC) at the same step")
    p.add_argument("--states", type=int, default=2048)
    p.add_argument("--bins", type=int, default=10)
    p.add_argument("--per-bin", type=int, default=10, help="diffusion steps sampled per range")
    p.add_argument("--seed-index", type=int, default=0)
    args = p.parse_args(argv)
    run, state, _ = probe.edp_seed(args.run, args.step, args.seed_index)
    obs, act = probe.dataset_states(run.config, args.states)
    big_k = state.config.num_diffusion_steps
    edges = np.linspace(0, big_k, args.bins + 1).astype(int)
    key = jax.random.PRNGKey(0)

    bins = [
        np.unique(np.linspace(lo, hi - 1, args.per_bin).astype(int))
        for lo, hi in zip(edges[:-1], edges[1:], strict=True)
    ]

    def binned(st, weight=None):  # one compiled step function for all the bins' steps
        r = per_step(st, obs, act, np.concatenate(bins), key, weight)
        cuts = np.cumsum([len(b) for b in bins])[:-1]
        parts = {n: np.split(v, cuts) for n, v in r.items()}
        return [{n: float(parts[n][i].mean()) for n in r} for i in range(len(bins))]

    out = {"run": args.run, "step": args.step, "states": args.states, "algo": state.config.algo}
    out["bins"] = [[int(lo), int(hi)] for lo, hi in zip(edges[:-1], edges[1:], strict=True)]
    out["w1"] = binned(state)
    out["param_grad_norm_w1"] = param_grad_norms(state, obs, act, key)
    if state.config.algo == "iql":
        w = _iql_weight(state, obs, act)
        out["iql_weight_mean"] = float(w.mean())
        out["iql_weight_at_max"] = float((w >= state.config.iql_weight_max).mean())
        out["iql_weighted"] = binned(state, w)
        out["param_grad_norm_iql_weighted"] = param_grad_norms(state, obs, act, key, w)
    if args.compare:
        _, other, _ = probe.edp_seed(args.compare, args.step, args.seed_index)
        out["compare"] = {
            "run": args.compare,
            "w1": binned(other),
            "param_grad_norm_w1": param_grad_norms(other, obs, act, key),
        }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
