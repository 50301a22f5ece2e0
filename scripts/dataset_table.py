"""Write `docs/datasets.md`: every D4RL-style dataset name, measured where it exists locally.

    python scripts/dataset_table.py                 # -> docs/datasets.md
    python scripts/dataset_table.py --out -         # print instead

For each name the dataset is located as `python -m mjx_edp.data info NAME` does (D4RL's dir,
Minari's, then our cache) without generating anything; found ones are measured (transitions,
episodes, mean/std episode return, D4RL normalized score), missing ones are listed with what
generating them needs (the policy file, and the command that trains it). The reference column
holds D4RL's dataset *sizes* (Fu et al., 2020; transitions): we do not hold D4RL's per-dataset
episode counts from a reliable source, so none are quoted. A second table lists the committed
behaviour policies with the scores measured when they were trained.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path

from mjx_edp.data import catalog
from mjx_edp.data.__main__ import info
from mjx_edp.data.errors import DatasetError

ROOT = Path(__file__).resolve().parents[1]

# D4RL's sizes in transitions (Fu et al., 2020; medium-replay: the replay buffers until medium).
D4RL_SIZES = {
    "random": "1M",
    "medium": "1M",
    "expert": "1M",
    "medium-expert": "2M",
    "hopper-medium-replay": "≈400k",
    "walker2d-medium-replay": "≈300k",
    "halfcheetah-medium-replay": "202k",
    "antmaze": "1M",
}


def reference_size(name: str) -> str:
    if name.startswith("antmaze"):
        return D4RL_SIZES["antmaze"]
    if name in D4RL_SIZES:
        return D4RL_SIZES[name]
    return D4RL_SIZES[name.split("-", 1)[1]]


def _fmt(x, digits=1):
    return "–" if x is None else f"{x:.{digits}f}"


def dataset_rows() -> list[str]:
    from mjx_edp.data import generate

    lines = [
        "| dataset | transitions | episodes | return mean ± std | normalized | source "
        "| D4RL size |",
        "|---|---:|---:|---:|---:|---|---:|",
    ]
    for name in catalog.datasets():
        ref = reference_size(name)
        try:
            s = info(name)
        except DatasetError:
            missing = [p.name for p, _ in generate.required_policies(name) if not p.exists()]
            if missing:
                status = f"not generated (needs policy {', '.join(missing)})"
            else:
                status = f"not generated (run `python -m mjx_edp.data generate {name}`)"
            lines.append(f"| {name} | {status} | | | | | {ref} |")
            continue
        ret = s.get("mean_episode_return")
        std = s.get("std_episode_return")
        ret_txt = "–" if ret is None else f"{ret:.1f} ± {std:.1f}"
        if s.get("env") == "ant_maze" and "success_rate" in s:
            ret_txt += f" (success {100 * s['success_rate']:.0f}%)"
        lines.append(
            f"| {name} | {s['transitions']} | {s['episodes']} | {ret_txt} | "
            f"{_fmt(s.get('normalized_score'))} | {s['source']} | {ref} |"
        )
    return lines


def _missing_row(env: str, role: str, target: str) -> str:
    """A policy that is not committed: not trained, or its run's expert snapshot missed the
    target (the run's `{env}-training.json`, or `{env}-expert-training.json` of a later
    `--only-expert` run, is committed with what it did reach)."""
    from mjx_edp.data.generate import policy

    logs = [
        policy.policy_path(f"{env}-{s}").with_suffix(".json")
        for s in ("expert-training", "training")
    ]
    logs = [p for p in logs if p.exists()]
    if role != "expert" or not logs:
        return f"| {env}-{role}.npz | {role} | not trained | | | {target} | |"
    run = json.loads(logs[0].read_text())
    last = run["snapshots"][run.get("expert_index", -1)]
    which = (
        "final" if run.get("expert_index", -1) in (-1, len(run["snapshots"]) - 1) else "best late"
    )
    return (
        f"| {env}-{role}.npz | {role} | not committed: the run's {which} snapshot "
        f"(step {last['step']}) | {_fmt(last.get('return_mean'))} | "
        f"{_fmt(last.get('normalized'))} (missed) | {target} | {run.get('device')} |"
    )


def policy_rows() -> list[str]:
    from mjx_edp.data.generate import CONTROLLER_STEM, policy

    lines = [
        "| policy file | role | steps | return (sampled actions) | normalized | target | device |",
        "|---|---|---:|---:|---:|---|---|",
    ]
    targets = {"expert": ">= 90", "medium": "30–65"}
    for env in ("hopper", "walker2d", "halfcheetah"):
        for role in ("medium", "expert"):
            side = policy.policy_path(f"{env}-{role}").with_suffix(".json")
            if not side.exists():
                lines.append(_missing_row(env, role, targets[role]))
                continue
            p = json.loads(side.read_text())
            lines.append(
                f"| {env}-{role}.npz | {role} | {p.get('step')} | {_fmt(p.get('return_mean'))} | "
                f"{_fmt(p.get('normalized'))} | {targets[role]} | {p.get('device')} |"
            )
    side = policy.policy_path(CONTROLLER_STEM).with_suffix(".json")
    if side.exists():
        p = json.loads(side.read_text())
        rates = ", ".join(f"{m} {100 * r:.0f}%" for m, r in p.get("success_rate", {}).items())
        lines.append(
            f"| {CONTROLLER_STEM}.npz | ant-maze controller | {p.get('steps')} | "
            f"success: {rates} | | >= 80% per maze | {p.get('device')} |"
        )
    else:
        lines.append(
            f"| {CONTROLLER_STEM}.npz | ant-maze controller | not trained | | | >= 80% per maze | |"
        )
    return lines


def render() -> str:
    from mjx_edp.data.generate import train_behaviour_command, train_controller_command

    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    parts = [
        "# Datasets",
        "",
        f"Generated by `python scripts/dataset_table.py` on {now}; only datasets present on the "
        "machine that ran it are measured (D4RL's dir, Minari's, or our cache "
        f"`{catalog.cache_dir()}` — the path there is machine-specific).",
        "",
        "Generate one with `python -m mjx_edp.data generate NAME [--transitions N]` (or just ask "
        "for it: `registry.load_transitions(NAME)` generates it on first use). How each is made: "
        "`mjx_edp/data/generate/__init__.py` (recipes) and `collector.py` (episode rules).",
        "",
        "Episodes end at a terminal or a 1000-step timeout; ant-maze episodes end only at "
        "timeouts (terminals mark goal hits after relabelling). A generated file is cut at "
        "exactly its size, so its last episode can be unfinished and is then not counted. "
        "The D4RL column gives D4RL's dataset sizes (Fu et al., 2020); D4RL's episode "
        "counts are not quoted (we have no reliable source for them here).",
        "",
        *dataset_rows(),
        "",
        "## Samples and CPUs",
        "",
        "Generation is deterministic for one recipe, seed and CPU instruction set, not across "
        "instruction sets. The behaviour policy runs on the CPU (`generate.policy_device`); XLA "
        "compiles it for the widest vector instruction set it finds, and the last-bit "
        "differences of its actions (fused multiply-add, vector width) grow in the chaotic "
        "episodes into another sample of the same recipe. Every generated file records its "
        "policy's instruction set (`generator/policy_isa`, `generate.cpu_isa`); "
        "`python scripts/samples_by_isa.py NAME` generates NAME once per instruction-set cap "
        "(`XLA_FLAGS=--xla_cpu_max_isa=...`) and says which one is this table's sample. A "
        "results cell records the sample it trained on (`report.sample_id`: size, episodes, "
        "behaviour score; ant-maze episodes all last 1000 steps, so there only the score "
        "differs), and docs/RESULTS.md marks cells on another sample than this table's. "
        "Measured: [findings.md](findings.md), section 8.",
        "",
        "## Behaviour policies",
        "",
        "Trained by `python -m mjx_edp.data.generate.train_behaviour ENV` (Brax SAC) and "
        "`python -m mjx_edp.data.generate.train_antmaze` (Brax PPO), committed in "
        "`mjx_edp/data/generate/policies/` with JSON provenance; scores as measured then, with "
        "the stochastic (sampled) actions used for collection.",
        "",
        *policy_rows(),
        "",
        "## Training the policies",
        "",
        "Run from the repository root (every committed policy was trained on 2 CPU cores; a GPU "
        "machine, `pip install -e .[cuda]`, runs the same commands), then commit "
        "`mjx_edp/data/generate/policies/` and rerun this script:",
        "",
        "```",
        *[train_behaviour_command(env) for env in ("hopper", "walker2d", "halfcheetah")],
        train_controller_command(),
        *[
            f"python -m mjx_edp.data.generate.antmaze_success {m}"
            for m in ("umaze", "medium", "large")
        ],
        "```",
        "",
        "On a GPU, each run was given a wall-clock time budget and stopped right after a "
        "snapshot (its provenance then records the steps trained and `stopped_by_time_budget`): "
        "`OUT=/tmp/pol bash scripts/gpu/train_behaviour_policies.sh 330 270`. "
        "`--expert best` makes the expert the best (sampled-action return) of the last 5 "
        "snapshots rather than the last one: late in training walker2d's snapshots swing by 20+ "
        "normalized points from one to the next. The ant-maze controller command above runs "
        "as well on CPU (the committed one: 2 cores, MuJoCo C physics, 7.68M steps in 25 min; "
        "`--export` with the same `--checkpoint-dir` writes the controller of the last "
        "checkpoint of a run that is still going or was killed); on a GPU it trains in "
        "resumable segments, each under a wall-clock time budget (`OUT=/tmp/amz "
        "STATE=training_state/antmaze-ppo.tar.gz bash scripts/gpu/train_antmaze_controller.sh "
        "420` continues from that state and writes the next one, `$OUT/antmaze-ppo.tar.gz`, to "
        "commit there).",
        "",
        "On CPU (slow, but it works: a policy whose `device` above says `cpu` was made this way; "
        "about 1.5 hours for hopper on 2 cores). Brax SAC with one update per environment step:",
        "",
        "```",
        "python -m mjx_edp.data.generate.train_behaviour hopper --steps 1000000 --snapshots 50 "
        "--num-envs 8 --grad-updates-per-step 8 --batch-size 256 --eval-steps 20000 --eval-envs 20 "
        "--checkpoint-dir runs/sac-hopper",
        "# killed? keep what it saved: the same options plus --from-checkpoints runs/sac-hopper",
        "```",
        "",
    ]
    return "\n".join(parts)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=str(ROOT / "docs" / "datasets.md"), help="'-' for stdout")
    args = p.parse_args(argv)
    text = render()
    if args.out == "-":
        sys.stdout.write(text)
    else:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
