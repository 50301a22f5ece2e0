"""What energy-based action selection picks, on dataset states: a diagnostic for an EDP checkpoint.

    python scripts/eas_candidates.py runs/cpu_check_td3 --step 30000 [--states 200] [--seed-index 0]
        [--sampling FIELD=VALUE ...]

For `--states` observations spread evenly over the run's dataset it draws the run's evaluation
number of candidates (`sampling.num_candidates`, the run's sampler as in evaluation, or with the
`--sampling` fields changed as `python -m mjx_edp.eval sampling.FIELD=VALUE` does), scores them with
min(Q1, Q2) as EAS does (Alg. 2), and prints one JSON object: the Q of the dataset action, of
the candidates and of the best candidate; each one's mean distance to the dataset action; the
candidates' spread (std over the candidates, mean over states and action entries); and the
fraction of action entries at the +-1 bound. A best candidate far from the data with a Q lead
inside the critics' noise is EAS amplifying critic error (docs/findings.md, section 2).
"""

from __future__ import annotations

import argparse
import json

import jax
import jax.numpy as jnp

from mjx_edp.agents import edp
from mjx_edp.eval import probe


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run")
    p.add_argument("--step", type=int, required=True)
    p.add_argument("--states", type=int, default=200)
    p.add_argument("--seed-index", type=int, default=0)
    p.add_argument("--sampling", nargs="*", default=[], metavar="FIELD=VALUE")
    args = p.parse_args(argv)
    run, state, overrides = probe.edp_seed(args.run, args.step, args.seed_index, args.sampling)
    sampling = run.spec.sampling
    obs, act = probe.dataset_states(run.config, args.states)
    n = sampling.num_candidates
    flat = jnp.broadcast_to(obs, (n,) + obs.shape)
    cands = edp.sample_actions(state, state.policy, flat, jax.random.PRNGKey(0), sampling)
    critic = edp._nets(state.config, state.act_dim)[1]
    q = critic(state.critic, flat, cands).min(0)  # (n, states)
    best = jnp.take_along_axis(cands, jnp.argmax(q, 0)[None, :, None], 0)[0]

    def dist(a):
        return float(jnp.linalg.norm(a - act, axis=-1).mean())

    def at_bound(a):
        return float((jnp.abs(a) >= 0.999).mean())

    out = {
        "run": args.run,
        "step": args.step,
        "sampling": overrides,
        "states": args.states,
        "candidates": n,
        "q_data_action": float(critic(state.critic, obs, act).min(0).mean()),
        "q_candidates": float(q.mean()),
        "q_best": float(q.max(0).mean()),
        "q_spread_std": float(q.std(0).mean()),
        "distance_to_data_candidates": dist(cands),
        "distance_to_data_best": dist(best),
        "candidate_spread": float(cands.std(0).mean()),
        "at_bound_data": at_bound(act),
        "at_bound_candidates": at_bound(cands),
        "at_bound_best": at_bound(best),
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
