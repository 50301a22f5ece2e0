"""Train a locomotion behaviour policy with Brax's SAC in our MJX env; save snapshots.

    python -m mjx_edp.data.generate.train_behaviour hopper --steps 3000000 \
        --out mjx_edp/data/generate/policies            # on a GPU (prints this when on CPU)

D4RL's recipe (Fu et al. 2020): SAC, 2 x 256 ReLU tanh-Gaussian actor, actions *sampled*. Brax's SAC
(`brax_adapter.sac_train`, fresh auto-resets) checkpoints `(normalizer, policy)` after every
training epoch (`--snapshots` of them, orbax, in a temporary directory). Each snapshot is
converted to our policy format (`policy.from_brax`, checked against Brax's own inference
function), then evaluated with *our* collector and the stochastic policy, the way the data will
be collected: mean return over the complete episodes of `--eval-steps` env steps.

Written to `--out`:
- `{env}-expert.npz` (+ .json): the final snapshot, or with `--expert best` the best of the last
  few (target: D4RL normalized >= 90);
- `{env}-medium.npz`: the snapshot whose return is nearest 1/3 of the expert's, preferring
  normalized scores in [30, 65] (D4RL's medium);
- `{env}-replay/step_*.npz` and `{env}-replay.json`: every snapshot up to medium, for the
  reconstructed `medium-replay` buffer (`generate/__init__.py` explains how);
- `{env}-training.json`: every snapshot's step, return and normalized score.
With `--only-expert`, just `{env}-expert.npz` and `{env}-expert-training.json`.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from mjx_edp.data import scores
from mjx_edp.data.generate import budget, collector, policy, train_behaviour_command
from mjx_edp.envs.spec import env_names

MEDIUM_RANGE = (30.0, 65.0)


def evaluate(env, params, eval_steps: int, num_envs: int, seed: int) -> dict[str, float]:
    """Mean/std return of the stochastic policy over the complete episodes of a collection run."""
    col = collector.Collector(
        env, policy.sample_action, num_envs=num_envs, chunk_steps=min(1000, eval_steps)
    )
    data = col.run(params, eval_steps, seed, progress=False)
    returns = collector.episode_returns(data)
    if returns.size == 0:
        return {"return_mean": float("nan"), "return_std": float("nan"), "episodes": 0}
    return {
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std()),
        "episodes": int(returns.size),
    }


def check_conversion(make_policy, brax_params, ours: dict, obs_dim: int) -> float:
    """Max |ours - Brax| of the deterministic action on random observations (must be ~0)."""
    obs = jax.random.normal(jax.random.PRNGKey(1), (16, obs_dim))
    brax_action, _ = make_policy(brax_params, deterministic=True)(obs, jax.random.PRNGKey(0))
    ours_action = policy.mode_action({k: jax.numpy.asarray(v) for k, v in ours.items()}, obs)
    err = float(np.max(np.abs(np.asarray(brax_action) - np.asarray(ours_action))))
    if err > 1e-4:
        raise RuntimeError(f"converted policy disagrees with Brax's by {err}")
    return err


def pick_medium(rows: list[dict[str, Any]], expert_return: float) -> int:
    """Index of the snapshot nearest 1/3 of the expert return, within MEDIUM_RANGE if any is."""
    target = expert_return / 3.0
    lo, hi = MEDIUM_RANGE
    inside = [i for i, r in enumerate(rows) if lo <= r["normalized"] <= hi]
    pool = inside or list(range(len(rows)))
    return min(pool, key=lambda i: abs(rows[i]["return_mean"] - target))


def _snapshots_to_evaluate(steps: list[int], brax_log: list[dict], args) -> set[int]:
    """Indices of the snapshots worth our (sampled-action, full-episode) evaluation: the last
    (expert) and those whose Brax evaluation (deterministic actions) is within 15 points of the
    medium range; all of them with `--eval-all`. Each evaluation needs 1000 sequential env steps,
    so evaluating every one of ~100 snapshots would cost more than the training itself."""
    if args.eval_all:
        return set(range(len(steps)))
    finalists = set(_finalist_indices(len(steps), args))
    if args.only_expert:
        return finalists
    brax = {
        r["step"]: scores.normalized_score(args.env, r["eval/episode_reward"])
        for r in brax_log
        if "eval/episode_reward" in r
    }
    if not brax:  # post-processing saved snapshots: no Brax scores to preselect with
        return set(range(len(steps)))
    lo, hi = MEDIUM_RANGE[0] - 15, MEDIUM_RANGE[1] + 15
    near = {i for i, s in enumerate(steps) if lo <= brax.get(s, float("nan")) <= hi}
    return near | finalists


def _finalists(args) -> int:
    """How many of the last snapshots compete for expert: 1 (the last) unless `--expert best`."""
    return args.expert_candidates if args.expert == "best" else 1


def _finalist_indices(n: int, args) -> range:
    """Indices of the snapshots that compete for expert, among `n`."""
    return range(max(0, n - _finalists(args)), n)


def pick_expert(rows: list[dict], args) -> int:
    """The expert snapshot: the last one, or with `--expert best` the highest sampled-action
    return among the last `--expert-candidates`. Why offer `best`: late in SAC training on
    walker2d, the return of consecutive snapshots swings by 20+ normalized points, so "the last"
    is a coin toss between a converged policy and a dip; choosing among late snapshots by the
    behaviour policy's own evaluation is how a converged policy is found, and touches none of the
    offline-RL evaluation."""
    pool = [i for i in _finalist_indices(len(rows), args) if rows[i]["evaluated"]]
    return max(pool, key=lambda i: rows[i]["return_mean"]) if pool else len(rows) - 1


def _load_checkpoints(ckpt_dir: Path):
    from brax.training import checkpoint as brax_ckpt

    for sub in sorted(p for p in ckpt_dir.iterdir() if p.is_dir() and p.name.isdigit()):
        yield int(sub.name), brax_ckpt.load(sub)


def _inference_factory(ckpt_dir: Path):
    """Brax's `make_policy` rebuilt from a saved checkpoint's network config (when training was
    stopped by the time budget, `sac_train` returned nothing)."""
    from brax.training import checkpoint as brax_ckpt
    from brax.training.agents.sac import checkpoint as sac_ckpt
    from brax.training.agents.sac import networks as sac_networks

    first = min(p for p in ckpt_dir.iterdir() if p.is_dir() and p.name.isdigit())
    config = sac_ckpt.load_config(first)
    return sac_networks.make_inference_fn(
        brax_ckpt.get_network(config, sac_networks.make_sac_networks)
    )


def _normalizer(tree):
    """Restored normalizer state: a RunningStatisticsState or its dict."""
    if isinstance(tree, dict):
        return type("Stats", (), {"mean": tree["mean"], "std": tree["std"]})
    return tree


def train(args: argparse.Namespace) -> dict[str, Any]:
    from mjx_edp import envs
    from mjx_edp.data.generate import default_backend, device_name
    from mjx_edp.envs import brax_adapter

    brax_adapter.install_jax_compat()
    backend = args.backend or default_backend()
    env = envs.make(args.env, backend=backend, time_limit=False)
    eval_env = envs.make(args.env, backend=backend)
    obs_dim = env.observation_size
    hyper = dict(
        num_timesteps=args.steps,
        episode_length=1000,
        num_envs=args.num_envs,
        num_evals=args.snapshots + 1,
        num_eval_envs=args.brax_eval_envs,
        learning_rate=args.lr,
        discounting=0.99,
        batch_size=args.batch_size,
        grad_updates_per_step=args.grad_updates_per_step,
        min_replay_size=args.min_replay,
        max_replay_size=args.max_replay or args.steps,
        normalize_observations=True,
        reward_scaling=1.0,
        tau=0.005,
        seed=args.seed,
    )
    brax_log: list[dict[str, float]] = []

    def progress(step, metrics):
        row = {"step": int(step), **{k: float(v) for k, v in metrics.items() if "eval/" in k}}
        brax_log.append(row)
        print(
            f"[sac] step {step}: eval/episode_reward {row.get('eval/episode_reward')}", flush=True
        )

    out = Path(args.out)
    t0 = time.time()
    stopped_at = None
    keep = args.from_checkpoints or args.checkpoint_dir
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
    with contextlib.nullcontext(keep) if keep else tempfile.TemporaryDirectory() as tmp:
        if args.from_checkpoints:  # no training: post-process a run's saved snapshots
            make_policy = _inference_factory(Path(tmp))
            stopped_at = max(step for step, _ in _load_checkpoints(Path(tmp)))
        else:
            try:
                make_policy, _, _ = brax_adapter.sac_train(
                    env,
                    checkpoint_logdir=tmp,
                    progress_fn=budget.with_budget(progress, args.time_budget),
                    **hyper,
                )
            except budget.BudgetSpent as stop:
                print(f"[sac] {stop}: keeping the snapshots saved so far", flush=True)
                stopped_at = stop.step
                make_policy = _inference_factory(Path(tmp))
        train_seconds = None if args.from_checkpoints else time.time() - t0
        rows, snaps = [], []
        ckpts = list(_load_checkpoints(Path(tmp)))
        wanted = _snapshots_to_evaluate([step for step, _ in ckpts], brax_log, args)
        for i, (step, (norm, pol)) in enumerate(ckpts):
            ours = policy.from_brax(_normalizer(norm), pol, normalize_observations=True)
            snaps.append(ours)
            if i not in wanted:
                rows.append({"step": step, "evaluated": False})
                continue
            err = check_conversion(make_policy, (norm, pol), ours, obs_dim)
            params = {k: jax.numpy.asarray(v) for k, v in ours.items()}
            ev = evaluate(eval_env, params, args.eval_steps, args.eval_envs, args.seed + 1)
            ev["normalized"] = float(scores.normalized_score(args.env, ev["return_mean"]))
            rows.append({"step": step, "evaluated": True, **ev, "conversion_error": err})
            print(
                f"[eval] step {step}: return {ev['return_mean']:.1f} "
                f"(normalized {ev['normalized']:.1f}, {ev['episodes']} episodes)",
                flush=True,
            )
    if not rows:
        raise RuntimeError("Brax saved no checkpoint: use more --steps or --snapshots")
    expert_i = pick_expert(rows, args)
    base = {
        "script": "mjx_edp.data.generate.train_behaviour",
        "algorithm": "brax SAC (mjx_edp.envs.brax_adapter.sac_train)",
        "env": args.env,
        "env_config": json.dumps(dataclasses.asdict(env.unwrapped.config)),
        "seed": args.seed,
        "total_steps": args.steps if stopped_at is None else stopped_at,
        "requested_steps": args.steps,
        "stopped_by_time_budget": stopped_at is not None and not args.from_checkpoints,
        "postprocessed_from_checkpoints": bool(args.from_checkpoints),
        "device": device_name(),
        "hyperparameters": hyper,
        "train_seconds": None if train_seconds is None else round(train_seconds, 1),
        "eval": {"steps": args.eval_steps, "envs": args.eval_envs, "actions": "sampled"},
        "expert_selection": (
            "last snapshot"
            if _finalists(args) == 1
            else f"best sampled return of the last {_finalists(args)} snapshots"
        ),
    }
    if args.only_expert:  # medium and its replay buffer stay those of another run
        prov = dict(base, role="expert", **rows[expert_i])
        policy.save_policy(out / f"{args.env}-expert.npz", snaps[expert_i], prov)
        summary = dict(base, snapshots=rows, brax_eval=brax_log, expert_index=expert_i)
        path = out / f"{args.env}-expert-training.json"
        path.write_text(json.dumps(summary, indent=2) + "\n")
        return summary
    evaluated = [i for i, r in enumerate(rows) if r["evaluated"]]
    pool = [i for i in evaluated if i < expert_i] or [expert_i]
    medium_i = pool[pick_medium([rows[i] for i in pool], rows[expert_i]["return_mean"])]
    for role, i in (("expert", expert_i), ("medium", medium_i)):
        prov = dict(base, role=role, **rows[i])
        policy.save_policy(out / f"{args.env}-{role}.npz", snaps[i], prov)
    replay = []
    for i in range(medium_i + 1):
        f = f"{args.env}-replay/step_{rows[i]['step']:09d}.npz"
        policy.save_policy(out / f, snaps[i], dict(base, role="replay", **rows[i]))
        replay.append({"file": f, "step": rows[i]["step"]})
    manifest = {
        "snapshots": replay,
        "medium_step": rows[medium_i]["step"],
        "note": "snapshot k acted from the previous snapshot's step to its own",
    }
    (out / f"{args.env}-replay.json").write_text(json.dumps(manifest, indent=2) + "\n")
    summary = dict(
        base, snapshots=rows, brax_eval=brax_log, expert_index=expert_i, medium_index=medium_i
    )
    (out / f"{args.env}-training.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def parse(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m mjx_edp.data.generate.train_behaviour")
    p.add_argument("env", choices=list(env_names("locomotion")))
    p.add_argument("--steps", type=int, default=None, help="environment steps of SAC")
    p.add_argument("--out", default="mjx_edp/data/generate/policies")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--snapshots",
        type=int,
        default=100,
        help="checkpoints (evals) during training; the replay buffer is rebuilt from those "
        "before medium, so keep them dense",
    )
    p.add_argument("--num-envs", type=int, default=128)
    p.add_argument("--batch-size", type=int, default=512)
    p.add_argument("--grad-updates-per-step", type=int, default=64)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--min-replay", type=int, default=10_000)
    p.add_argument(
        "--max-replay",
        type=int,
        default=None,
        help="replay buffer size (default: --steps, so it never fills). Why: once full, Brax's "
        "queue rolls the whole buffer on every insert; halfcheetah's CPU run fell from ~215 to "
        "~110 env-steps/s past 1M steps with a 1M buffer",
    )
    p.add_argument("--brax-eval-envs", type=int, default=16)
    p.add_argument("--eval-steps", type=int, default=50_000, help="env steps per snapshot eval")
    p.add_argument("--eval-envs", type=int, default=50)
    p.add_argument("--backend", choices=["mjx", "c"], default=None)
    p.add_argument(
        "--checkpoint-dir",
        default=None,
        help="keep Brax's snapshots here (default: a temporary directory, deleted at the end)",
    )
    p.add_argument(
        "--from-checkpoints",
        default=None,
        metavar="DIR",
        help="train nothing: evaluate and convert the snapshots a run saved in DIR "
        "(--checkpoint-dir), e.g. after it was killed; pass the run's own training options "
        "so that the provenance records them",
    )
    p.add_argument(
        "--eval-all",
        action="store_true",
        help="evaluate every snapshot (default: the last and those near medium level)",
    )
    p.add_argument(
        "--expert",
        choices=["last", "best"],
        default="last",
        help="expert snapshot: the last, or the best (sampled-action return) of the last "
        "--expert-candidates",
    )
    p.add_argument("--expert-candidates", type=int, default=5)
    p.add_argument(
        "--only-expert",
        action="store_true",
        help="evaluate only the expert's candidates and write {env}-expert.npz and "
        "{env}-expert-training.json: the medium policy and its replay buffer stay those of "
        "another run (e.g. a longer run for the expert, as D4RL's came from separate runs)",
    )
    p.add_argument(
        "--time-budget",
        type=float,
        default=None,
        help="stop training after this many seconds (at the next snapshot) and keep the "
        "snapshots so far; the provenance records the steps actually trained",
    )
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse(argv)
    if args.steps is None and not args.from_checkpoints:
        print("error: --steps is required (or --from-checkpoints DIR)", file=sys.stderr)
        return 2
    if args.from_checkpoints and not any(
        p.name.isdigit() for p in Path(args.from_checkpoints).glob("*")
    ):
        print(
            f"error: {args.from_checkpoints} holds no Brax snapshot (numbered directories); "
            "pass the --checkpoint-dir of a run",
            file=sys.stderr,
        )
        return 2
    if jax.default_backend() == "cpu":
        print(
            "note: training on CPU; real behaviour policies are GPU work. On a GPU run:\n  "
            + train_behaviour_command(args.env, args.steps, args.out),
            file=sys.stderr,
        )
    summary = train(args)
    for r in summary["snapshots"]:
        if r["evaluated"]:
            keys = ("step", "return_mean", "normalized", "episodes")
            print(json.dumps({k: r[k] for k in keys}))
    expert = summary["snapshots"][summary["expert_index"]]["normalized"]
    if args.only_expert:
        print(f"wrote {args.out}/{args.env}-expert.npz")
        print(f"{'target met' if expert >= 90 else 'TARGET MISSED'}: expert {expert:.1f} (>= 90)")
        return 0
    print(f"wrote {args.out}/{args.env}-{{expert,medium}}.npz, {args.env}-replay/, manifests")
    medium = summary["snapshots"][summary["medium_index"]]["normalized"]
    replay = summary["medium_index"] + 1
    ok = expert >= 90 and MEDIUM_RANGE[0] <= medium <= MEDIUM_RANGE[1]
    print(
        f"{'targets met' if ok else 'TARGETS MISSED'}: expert {expert:.1f} (>= 90), "
        f"medium {medium:.1f} ({MEDIUM_RANGE[0]:.0f}-{MEDIUM_RANGE[1]:.0f}), "
        f"{replay} snapshot(s) for medium-replay"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
