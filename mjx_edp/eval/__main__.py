"""`python -m mjx_edp.eval run=DIR [run=DIR2 ...] [key=value ...]`

Evaluates the checkpoints of one or more training runs in one compiled program per kind of run
(vmap over stacked parameters, seeds and episodes), then writes, under `out` (default
`evaluations/<UTC time>`; an existing non-empty directory is refused):
`table.md` (normalized score mean ± std per checkpoint; OMS and RAT per run, mean ± std over
seeds), `results.json` (the same, with each seed's mean per checkpoint), `curves.png`, and for
ant-maze `trajectories_<run>.png` (last checkpoint, seed 0). Keys:

  run=DIR | DIR/checkpoints/STEP   (repeatable)       checkpoints=all | last | 20000,40000
  eval.episodes=N (default: each run's eval.episodes) eval.seed=N (default: the training run's
                                                      evaluation episodes; N draws others)
  eval.backend=auto | mjx | c | gymnasium             gym_episodes=10
  out=DIR                                             sampling.FIELD=VALUE (repeatable)

`eval.*` and `sampling.*` keys mean what they mean to `python -m mjx_edp.train`: the episodes of
an evaluation, its physics (and here also `gymnasium`), the sampler; values are read with the same
(Hydra's) grammar and checked by the same code.
`sampling.FIELD=VALUE` evaluates with the runs' sampler changed (any field of the `sampling`
section: `sampling.num_candidates=1` switches EAS off, `sampling.init_noise_scale=0`,
`sampling.policy_scale=1.5`, `sampling.nfe=30`, `sampling.episode_noise=true` (the policy's noise
drawn once per episode, not every step), ...); the table and results.json record it.
A run without a sampler (TD3+BC's deterministic actor) is refused with it.

`eval.backend=gymnasium` (locomotion) also evaluates the last checkpoint of each run in Gymnasium's
MuJoCo C env, one episode at a time with a jitted policy call per step, and reports its score
next to the batched one with their agreement (z-score of the difference).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

from mjx_edp.diffusion.samplers import SamplingConfig
from mjx_edp.run.checkpoint import CheckpointError
from mjx_edp.run.config import ConfigError, check_type, parse_override

USAGE = __doc__.split("\n\n")[0]
KEYS = ("run", "checkpoints", "eval.episodes", "eval.seed", "eval.backend", "gym_episodes", "out")
# Keys of this CLI's earlier grammar, and what they are now (the training CLI's `eval.*` names).
RENAMED = {"episodes": "eval.episodes", "seed": "eval.seed", "backend": "eval.backend"}
SAMPLING_FIELDS = {f.name: f.type for f in dataclasses.fields(SamplingConfig)}


@dataclasses.dataclass(frozen=True)
class EvalArgs:
    runs: tuple[str, ...]
    checkpoints: str | tuple[int, ...] = "all"
    episodes: int | None = None
    seed: int | None = None
    backend: str = "auto"
    gym_episodes: int = 10
    out: str | None = None
    sampling: tuple[tuple[str, Any], ...] = ()  # sampling.* overrides, in the order given


def _arguments(argv: list[str]):
    """(key, value as written, value) per argument, read as `python -m mjx_edp.train` reads its
    own (`run.config.parse_override`)."""
    for arg in argv:
        if "=" not in arg:
            raise ConfigError(f"argument {arg!r}: expected key=value; keys: {list(KEYS)}")
        key, value = parse_override(arg)
        yield key, arg.split("=", 1)[1], value


def _integer(key: str, value, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{key}={value!r}: expected an integer")
    if value < low:
        raise ConfigError(f"{key}={value}: must be positive")
    return value


def parse(argv: list[str]) -> EvalArgs:
    runs, kw = [], {}
    for key, text, value in _arguments(argv):
        if key.startswith("sampling."):
            field = key.split(".", 1)[1]
            if field not in SAMPLING_FIELDS:
                raise ConfigError(f"unknown key {key!r}; sampling fields: {list(SAMPLING_FIELDS)}")
            check_type(key, value, SAMPLING_FIELDS[field])  # as the training CLI checks it
            kw["sampling"] = kw.get("sampling", ()) + ((field, value),)
            continue
        if key in RENAMED:
            raise ConfigError(
                f"{key}={text}: the key is {RENAMED[key]} (as in python -m mjx_edp.train): "
                f"write {RENAMED[key]}={text}"
            )
        if key not in KEYS:
            raise ConfigError(
                f"unknown key {key!r}; keys: {list(KEYS)} and sampling.FIELD ({list(SAMPLING_FIELDS)})"
            )
        field = key.removeprefix("eval.")
        if key == "run":
            runs.append(text)  # a path as written
        elif field in ("episodes", "seed", "gym_episodes"):
            kw[field] = _integer(key, value, 0 if field == "seed" else 1)
        elif key == "checkpoints":
            if value in ("all", "last"):
                kw[key] = value
            else:
                steps = value if isinstance(value, list) else [value]
                if not all(isinstance(v, int) and not isinstance(v, bool) for v in steps):
                    raise ConfigError(f"checkpoints={text!r}: all, last, or comma-separated steps")
                kw[key] = tuple(steps)
        elif field == "backend":
            if value not in ("auto", "mjx", "c", "gymnasium"):
                raise ConfigError(f"{key}={text!r}: choose auto, mjx, c or gymnasium")
            kw[field] = value
        else:
            kw[key] = text
    if not runs:
        raise ConfigError("give at least one run=DIR")
    return EvalArgs(tuple(runs), **kw)


def _out_dir(args: EvalArgs) -> Path:
    if args.out:
        out = Path(args.out)
        if out.exists() and any(out.iterdir()):
            raise ConfigError(f"out={args.out} exists and is not empty; choose another out")
        return out
    base = Path("evaluations") / time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    out, k = base, 0
    while out.exists():
        k += 1
        out = base.with_name(f"{base.name}-{k}")
    return out


def _label(run) -> str:
    return run.run_dir.name


def table(runs, summaries) -> str:
    lines = [
        "| run | step | normalized score (mean ± std over episodes) | std over seeds | episodes | "
        "blown up | flipped % |",
        "|---|---|---|---|---|---|---|",
    ]
    for run, s in zip(runs, summaries, strict=True):
        for row in s["checkpoints"]:
            flipped = f"{100 * row['flipped']:.1f}" if "flipped" in row else "—"
            lines.append(
                f"| {_label(run)} | {row['step']} | {row['mean']:.1f} ± {row['std']:.1f} | "
                f"{row['seed_std']:.1f} | {row['episodes']} | {row['blown_up']} | {flipped} |"
            )
    lines += ["", "| run | dataset | algo | seeds | OMS | RAT |", "|---|---|---|---|---|---|"]
    for run, s in zip(runs, summaries, strict=True):
        c = run.config
        lines.append(
            f"| {_label(run)} | {c.dataset} | {c.algo.name} | {s['seeds']} | "
            f"{s['oms']:.1f} ± {s['oms_std']:.1f} | {s['rat']:.1f} ± {s['rat_std']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def plot_curves(path: Path, runs, results) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    for run, res in zip(runs, results, strict=True):
        per_seed = res["scores"].mean(-1)
        mean, std = per_seed.mean(1), per_seed.std(1)
        ax.plot(res["steps"], mean, "o-", ms=3, label=_label(run))
        ax.fill_between(res["steps"], mean - std, mean + std, alpha=0.2)
    ax.set_xlabel("gradient steps")
    ax.set_ylabel("normalized score")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str]) -> int:
    from mjx_edp.data.errors import DatasetError

    if any(a in ("-h", "--help") for a in argv):
        print(__doc__.strip())
        return 0
    try:
        return _main(parse(argv))
    except (ConfigError, CheckpointError, DatasetError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


def _main(args: EvalArgs) -> int:
    import absl.logging
    import jax

    absl.logging.set_verbosity(absl.logging.ERROR)
    from mjx_edp.envs import mazes
    from mjx_edp.envs.plotting import plot_trajectories
    from mjx_edp.eval import batch
    from mjx_edp.eval import metrics as em
    from mjx_edp.eval.gym_check import GYM_IDS, agreement, gym_rollouts

    runs = [batch.load_run(r, args.checkpoints) for r in args.runs]
    if args.sampling:
        runs = [batch.with_sampling(r, dict(args.sampling)) for r in runs]
    if args.backend == "gymnasium":
        for r in runs:
            if r.config.env.name not in GYM_IDS:
                raise ConfigError(
                    f"backend=gymnasium covers {sorted(GYM_IDS)}, not {r.config.env.name}"
                )
    out = _out_dir(args)
    episodes = args.episodes or max(r.config.eval.episodes for r in runs)
    backend = None if args.backend in ("auto", "gymnasium") else args.backend
    if backend is None:
        backend = "c" if jax.default_backend() == "cpu" else "mjx"
    record_xy = any(r.config.env_spec.has_maze for r in runs)  # for the trajectory plots
    results, timing = batch.evaluate_runs(runs, episodes, args.seed, backend, record_xy)
    summaries = [batch.summarize_run(res) for res in results]
    out.mkdir(parents=True, exist_ok=True)
    text = table(runs, summaries)
    if args.sampling:
        given = ", ".join(f"sampling.{k}={v}" for k, v in args.sampling)
        text = f"Evaluated with the runs' sampler changed: {given}\n\n" + text
    report = {
        "episodes": episodes,
        "backend": backend,
        "device": str(jax.devices()[0]),
        "device_count": jax.device_count(),
        "timing": timing,
        "sampling_overrides": dict(args.sampling),
        "runs": [
            {"run_dir": str(r.run_dir), "config": r.config.to_dict(), **s}
            for r, s in zip(runs, summaries, strict=True)
        ],
    }
    if args.backend == "gymnasium":
        text += f"\n| run | step | batched (ours, {backend} physics) | Gymnasium | difference | z | agree |\n|---|---|---|---|---|---|---|\n"
        checks = []
        for r, res in zip(runs, results, strict=True):
            agent = r.spec.agent
            state = jax.tree.map(lambda x: x[-1, 0], r.states)  # last checkpoint, seed 0
            length = r.config.env.episode_length or 1000
            g = gym_rollouts(
                r.config.env.name,
                length,
                agent.act,
                state,
                r.spec.sampling,
                args.gym_episodes,
                args.seed or 0,
            )
            a = agreement(res["scores"][-1, 0], em.episode_scores(r.config.env.name, g["returns"]))
            checks.append(
                {
                    "run_dir": str(r.run_dir),
                    "step": r.steps[-1],
                    **a,
                    "gym_env_steps_per_s": g["env_steps"] / g["seconds"],
                }
            )
            text += (
                f"| {_label(r)} | {r.steps[-1]} | {a['mjx_mean']:.1f} ± {a['mjx_std']:.1f} | "
                f"{a['gym_mean']:.1f} ± {a['gym_std']:.1f} | {a['difference']:+.1f} | "
                f"{a['z']:.2f} | {'yes' if a['agree'] else 'NO'} |\n"
            )
        report["gymnasium"] = checks
    for r, res in zip(runs, results, strict=True):
        if r.config.env_spec.has_maze:
            plot_trajectories(
                mazes.get_maze(r.config.maze),
                res["xy"][-1, 0],
                res["goal"][-1, 0] if "goal" in res else None,
                str(out / f"trajectories_{_label(r)}.png"),
                title=f"{_label(r)} step {r.steps[-1]}",
                success=res["success"][-1, 0] if "success" in res else None,
                flipped=res["flipped"][-1, 0] if "flipped" in res else None,
            )
    plot_curves(out / "curves.png", runs, results)
    (out / "table.md").write_text(text)
    (out / "results.json").write_text(json.dumps(report, indent=2, default=float))
    print(text)
    print(
        f"{timing['env_steps']:.0f} env steps in {timing['run_s']:.2f} s "
        f"({timing['env_steps'] / max(timing['run_s'], 1e-9):.0f}/s, compile {timing['compile_s']:.1f} s); "
        f"written to {out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
