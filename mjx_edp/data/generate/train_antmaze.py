"""Train the ant-maze goal-reaching controller with Brax's PPO; save it as a policy file.

    python -m mjx_edp.data.generate.train_antmaze --steps 10000000 \
        --checkpoint-dir runs/ppo-antmaze --out mjx_edp/data/generate/policies
    # killed, or to check a run still going: the same with --export (no training)

The committed controller was made this way on 2 CPU cores (MuJoCo C physics, 128 lanes, batch 64
x 8 minibatches: about 5,000 env steps/s; 7.68M steps in 25 min met the 80% target in every
maze). The lane and batch defaults follow the physics backend: those on C, Brax's GPU sizes
(2048 lanes, batch 1024 x 32) on MJX.

The controller sees the ant state without x, y and the goal relative to the torso rescaled to
norm 10 (`antmaze.controller_input`, 29 inputs) and outputs the 8 motor commands; it is trained
in `antmaze.GoalReachEnv` (the bare ant with D4RL's settings, goals 1-6 m away in a random
direction, reward = progress toward the goal per second + 1 on reaching it, a new goal on each
arrival, terminal when the torso falls). In the mazes the BFS planner feeds it waypoints one cell
ahead, so reaching nearby points in any direction is all it needs. Network: D4RL's SAC actor
shape (2 x 256 ReLU, tanh-Gaussian) so it is stored in the same format as the locomotion
policies (`policy.py`); the value net is 2 x 256 too. At the end the success rate of the noisy
collection policy in every maze is measured (`antmaze_success`) and stored in the sidecar.

Training in segments (`--checkpoint-dir DIR`, then `--resume`): a controller needs more PPO steps
than one GPU job of a fixed length gives, so each command trains one segment under `--time-budget`
and Brax saves (normalizer, policy, value) after every evaluation in `DIR/segment-KK/STEP`; the
next command restores the latest of them (`restore_checkpoint_path`) and goes on. Adam's moments
restart with each segment (Brax saves no optimizer state), which PPO, on-policy and without a
replay buffer, shrugs off. `DIR/segments.json` records each segment's steps, seed (the run's seed
+ K, so segments do not replay one another's noise), seconds and device; the provenance's `steps`
is their sum and its Brax evaluation log is on that cumulative step axis.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import sys
import time
from pathlib import Path
from typing import Any

import jax

from mjx_edp.data.generate import antmaze, budget, policy
from mjx_edp.data.generate.train_behaviour import check_conversion

SEGMENTS = "segments.json"
# Lanes and PPO batch per physics backend: C steps lanes on CPU threads (the committed controller's
# sizes), MJX wants thousands of lanes on an accelerator (Brax's ant sizes).
BATCH_DEFAULTS = {
    "c": {"num_envs": 128, "batch_size": 64, "num_minibatches": 8},
    "mjx": {"num_envs": 2048, "batch_size": 1024, "num_minibatches": 32},
}


def _segments(ckpt_dir: Path | None) -> list[dict[str, Any]]:
    if ckpt_dir is None or not (ckpt_dir / SEGMENTS).exists():
        return []
    return json.loads((ckpt_dir / SEGMENTS).read_text())


def latest_checkpoint(ckpt_dir: Path) -> Path:
    """The checkpoint that `segments.json` last recorded in a `--checkpoint-dir`."""
    segments = _segments(ckpt_dir)
    if not segments:
        raise SystemExit(
            f"error: {ckpt_dir} holds no finished segment ({SEGMENTS} missing): nothing to "
            "resume; start the run without --resume"
        )
    last = ckpt_dir / segments[-1]["dir"] / f"{segments[-1]['steps']:012d}"  # Brax's naming
    if not last.is_dir():
        raise SystemExit(f"error: {last} (the last recorded checkpoint) is missing: cannot resume")
    return last


def _check_checkpoint_dir(args: argparse.Namespace) -> None:
    """Never start over a run's checkpoints, and never resume from nothing."""
    if args.resume and args.checkpoint_dir is None:
        raise SystemExit("error: --resume needs the run's --checkpoint-dir")
    if args.checkpoint_dir and not args.resume and _segments(Path(args.checkpoint_dir)):
        raise SystemExit(
            f"error: {args.checkpoint_dir} already holds a run's segments: pass --resume to "
            "continue it, or choose another --checkpoint-dir"
        )
    if args.resume:
        latest_checkpoint(Path(args.checkpoint_dir))


def _network_factory():
    from brax.training.agents.ppo import networks as ppo_networks
    from flax import linen

    return functools.partial(
        ppo_networks.make_ppo_networks,
        policy_hidden_layer_sizes=(256, 256),
        value_hidden_layer_sizes=(256, 256),
        activation=linen.relu,
    )


def _hyperparameters(args: argparse.Namespace) -> dict[str, Any]:
    return dict(
        num_timesteps=args.steps,
        episode_length=args.episode_length,
        num_envs=args.num_envs,
        num_eval_envs=args.brax_eval_envs,
        num_evals=args.evals,
        learning_rate=args.lr,
        entropy_cost=1e-3,
        discounting=0.97,
        unroll_length=args.unroll_length,
        batch_size=args.batch_size,
        num_minibatches=args.num_minibatches,
        num_updates_per_batch=4,
        normalize_observations=True,
        reward_scaling=0.1,
        seed=args.seed,
    )


def train(args: argparse.Namespace) -> dict[str, Any]:
    from mjx_edp.data.generate import device_name
    from mjx_edp.envs import brax_adapter

    brax_adapter.install_jax_compat()
    backend = args.backend  # parse() resolved it
    config = antmaze.GoalReachConfig(episode_length=args.episode_length, backend=backend)
    env = antmaze.GoalReachEnv(config)
    hyper = _hyperparameters(args)
    ckpt_dir = Path(args.checkpoint_dir) if args.checkpoint_dir else None
    segments = _segments(ckpt_dir)
    steps_before = sum(seg["steps"] for seg in segments)
    extra = {}
    if ckpt_dir is not None:
        seg_name = f"segment-{len(segments):02d}"
        hyper["seed"] = args.seed + len(segments)
        extra["save_checkpoint_path"] = str((ckpt_dir / seg_name).resolve())
        if args.resume:
            restored = latest_checkpoint(ckpt_dir)
            extra["restore_checkpoint_path"] = str(restored.resolve())
            print(f"[ppo] resuming from {restored} ({steps_before} steps so far)", flush=True)
    snapshots: list[tuple[int, Any]] = []
    log: list[dict[str, float]] = []

    def keep(step, make_policy, params):
        snapshots.append((int(step), make_policy, params))

    t0 = time.time()
    stopped = False

    def record(seg_steps: int) -> None:
        """This segment's entry in segments.json, rewritten after every Brax checkpoint, so a
        command killed mid-segment still resumes from its last checkpoint."""
        entry = {
            "dir": seg_name,
            "steps": seg_steps,
            "seed": hyper["seed"],
            "seconds": round(time.time() - t0, 1),
            "device": device_name(),
            "stopped_by_time_budget": stopped,
            "hyperparameters": hyper,
            "brax_eval": log,
        }
        (ckpt_dir / SEGMENTS).write_text(json.dumps(segments + [entry], indent=1))

    def progress(step, metrics):
        row = {"step": steps_before + int(step)}
        row.update({k: float(v) for k, v in metrics.items() if "eval/" in k})
        log.append(row)
        if ckpt_dir is not None and int(step) > 0:  # Brax saved this step's checkpoint first
            record(int(step))
        print(
            f"[ppo] step {row['step']}: eval/episode_reward {row.get('eval/episode_reward')}",
            flush=True,
        )

    try:
        brax_adapter.ppo_train(
            env,
            network_factory=_network_factory(),
            policy_params_fn=keep,
            progress_fn=budget.with_budget(progress, args.time_budget),
            **hyper,
            **extra,
        )
    except budget.BudgetSpent as stop:
        print(f"[ppo] {stop}: keeping the last snapshot", flush=True)
        stopped = True
    seconds = time.time() - t0
    seg_steps, make_policy, (norm, pol, _value) = snapshots[-1]
    if ckpt_dir is not None:
        record(seg_steps)
        segments = _segments(ckpt_dir)
    run = {
        "steps": steps_before + seg_steps,
        "requested_steps": args.steps,
        "stopped_by_time_budget": stopped,
        "device": device_name(),
        "hyperparameters": hyper,
        # this command's seconds plus the earlier segments' (none without --checkpoint-dir)
        "train_seconds": round(seconds + sum(seg["seconds"] for seg in segments[:-1]), 1),
        "segments": segments,
        "brax_eval": [row for seg in segments for row in seg["brax_eval"]] if segments else log,
    }
    return write_controller(args, make_policy, norm, pol, config, run)


def export(args: argparse.Namespace) -> dict[str, Any]:
    """The controller of a `--checkpoint-dir` run's last recorded checkpoint, without training:
    to check a run that is still going, or to finish one whose command was killed."""
    from brax.training.acme import running_statistics
    from brax.training.agents.ppo import checkpoint as ppo_checkpoint
    from brax.training.agents.ppo import networks as ppo_networks

    ckpt_dir = Path(args.checkpoint_dir)
    last = latest_checkpoint(ckpt_dir)
    segments = _segments(ckpt_dir)
    norm, pol, _value = ppo_checkpoint.load(str(last.resolve()))[:3]
    # The action size from the config Brax saved beside the weights, read as JSON: brax
    # 0.14.2's own `load_config` fails on it (KeyError on the unset kernel_init).
    saved = json.loads((last / "ppo_network_config.json").read_text())
    network = _network_factory()(
        antmaze.CONTROLLER_INPUT_DIM,
        saved["action_size"],
        preprocess_observations_fn=running_statistics.normalize,
    )
    make_policy = ppo_networks.make_inference_fn(network)
    backend = args.backend  # parse() resolved it
    config = antmaze.GoalReachConfig(episode_length=args.episode_length, backend=backend)
    # the run's own (recorded since segments carry them), else this command's training options
    hyper = segments[-1].get("hyperparameters") or dict(
        _hyperparameters(args), seed=segments[-1]["seed"], num_timesteps=None
    )
    run = {
        "steps": sum(seg["steps"] for seg in segments),
        "requested_steps": None,
        "stopped_by_time_budget": segments[-1]["stopped_by_time_budget"],
        "device": segments[-1]["device"],
        "hyperparameters": hyper,
        "train_seconds": round(sum(seg["seconds"] for seg in segments), 1),
        "segments": segments,
        "exported_from": str(last),
        "brax_eval": [row for seg in segments for row in seg["brax_eval"]],
    }
    print(f"[export] {last}: {run['steps']} steps", flush=True)
    return write_controller(args, make_policy, norm, pol, config, run)


def write_controller(args, make_policy, norm, pol, config, run: dict[str, Any]) -> dict[str, Any]:
    """Convert Brax's policy to ours, check it, measure its success in the mazes, save it."""
    from mjx_edp.data.generate import CONTROLLER_STEM, antmaze_success

    ours = policy.from_brax(norm, pol, normalize_observations=True)
    err = check_conversion(make_policy, (norm, pol), ours, antmaze.CONTROLLER_INPUT_DIM)
    params = {k: jax.numpy.asarray(v) for k, v in ours.items()}
    success = {}
    for maze in args.success_mazes:
        success[maze] = antmaze_success.measure(
            maze, params, episodes=args.success_episodes, backend=config.backend, seed=args.seed
        )
        print(f"[success] {maze}: {success[maze]:.3f}", flush=True)
    brax_eval = run.pop("brax_eval")
    prov = {
        "script": "mjx_edp.data.generate.train_antmaze",
        "algorithm": "brax PPO (mjx_edp.envs.brax_adapter.ppo_train)",
        "env": "antmaze.GoalReachEnv",
        "env_config": json.dumps(dataclasses.asdict(config)),
        "seed": args.seed,
        **run,
        "conversion_error": err,
        "success_rate": success,
        "success_episodes": args.success_episodes,
        "brax_eval": brax_eval,
    }
    out = Path(args.out) / f"{CONTROLLER_STEM}.npz"
    policy.save_policy(out, ours, prov)
    return prov


def parse(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m mjx_edp.data.generate.train_antmaze")
    p.add_argument("--steps", type=int, default=None, help="PPO steps (required unless --export)")
    p.add_argument("--out", default="mjx_edp/data/generate/policies")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episode-length", type=int, default=500)
    p.add_argument("--num-envs", type=int, default=None, help="default: 128 on C, 2048 on MJX")
    p.add_argument("--batch-size", type=int, default=None, help="default: 64 on C, 1024 on MJX")
    p.add_argument("--num-minibatches", type=int, default=None, help="default: 8 on C, 32 on MJX")
    p.add_argument("--unroll-length", type=int, default=20)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--evals", type=int, default=20)
    p.add_argument("--brax-eval-envs", type=int, default=128)
    p.add_argument("--success-mazes", nargs="*", default=["umaze", "medium", "large"])
    p.add_argument("--success-episodes", type=int, default=200)
    p.add_argument("--backend", choices=["mjx", "c"], default=None)
    p.add_argument(
        "--checkpoint-dir",
        default=None,
        help="keep Brax's PPO checkpoints here, one segment-KK/ per command, for --resume",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --checkpoint-dir from its latest checkpoint (--steps more)",
    )
    p.add_argument(
        "--time-budget",
        type=float,
        default=None,
        help="stop PPO after this many seconds (at the next eval) and keep the last snapshot",
    )
    p.add_argument(
        "--export",
        action="store_true",
        help="no training: write the controller of --checkpoint-dir's last recorded checkpoint "
        "(and measure --success-mazes); exit 1 if a measured maze misses 80%%",
    )
    args = p.parse_args(argv)
    from mjx_edp.data.generate import default_backend

    args.backend = args.backend or default_backend()
    for name, value in BATCH_DEFAULTS[args.backend].items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    if args.export and args.checkpoint_dir is None:
        p.error("--export needs the run's --checkpoint-dir")
    if not args.export and args.steps is None:
        p.error("--steps is required (unless --export)")
    return args


def main(argv=None) -> int:
    args = parse(argv)
    if args.export:
        prov = export(args)
        print(json.dumps({"steps": prov["steps"], "success_rate": prov["success_rate"]}))
        return _verdict(prov)
    _check_checkpoint_dir(args)
    prov = train(args)
    print(json.dumps({"steps": prov["steps"], "success_rate": prov["success_rate"]}))
    _verdict(prov)
    return 0


def _verdict(prov: dict[str, Any]) -> int:
    """Print whether the >= 80% per-maze target is met; 1 when measured and missed."""
    low = {m: r for m, r in prov["success_rate"].items() if r < 0.8}
    if not prov["success_rate"]:
        print(
            "success rate not measured: python -m mjx_edp.data.generate.antmaze_success MAZE --record"
        )
    else:
        print("TARGET MISSED (< 80%): " + json.dumps(low) if low else "target met: >= 80% per maze")
    return 1 if low else 0


if __name__ == "__main__":
    sys.exit(main())
