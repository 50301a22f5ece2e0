"""`python -m mjx_edp.data info PATH_OR_NAME` and `python -m mjx_edp.data generate NAME`.

`info` prints one JSON object, indented (`--jsonl`: on one line, for scripts). Counts of
`reward_sum`, `terminals`, `timeouts` are over the rows as stored (comparable with D4RL's
published numbers); `transitions` is what training gets after D4RL's q-learning convention
(`d4rl` module doc), and `notes` says what that dropped or changed.
Bad input exits with status 1 and one line on stderr naming the file, the key and the problem.
`info` does not import JAX, so it is quick.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from mjx_edp.data import catalog, registry, scores
from mjx_edp.data.d4rl import TIMEOUT_MODES, qlearning_rows
from mjx_edp.data.errors import DatasetError

TRAINING_CLIP = 0.999  # applied by dataset.prepare_for_training, only counted here


def info(path_or_name: str, timeouts: str = "auto") -> dict[str, Any]:
    """The summary `info` prints, as a dict."""
    loaded = registry.load_flat(path_or_name, generate=False)
    data = loaded.data
    rows, mode = qlearning_rows(data, timeouts)
    env = loaded.env
    if data.episode_ends is not None:
        ends = data.episode_ends
    else:
        ends_by_terminal = catalog.ENVS[env].terminals_end_episodes if env else True
        ends = scores.episode_ends(data.terminals, data.timeouts, ends_by_terminal)
    returns, lengths, tail = scores.episode_returns(data.rewards, ends)
    out: dict[str, Any] = {
        "path": str(loaded.located.path),
        "format": loaded.located.format,
        "source": loaded.located.source,
        "name": loaded.spec.name if loaded.spec else None,
        "env": env,
        "maze": loaded.maze,
        "rows": data.size,
        "transitions": int(rows.size),
        "timeout_mode": mode,
        "episodes": int(returns.size),
        "unfinished_tail_steps": tail,
        "obs_dim": data.obs_dim,
        "act_dim": data.act_dim,
        "reward_sum": float(np.sum(data.rewards, dtype=np.float64)),
        "terminals": int(data.terminals.sum()),
        "timeouts": int(data.timeouts.sum()),
        "has_next_observations": data.next_observations is not None,
        "actions_beyond_training_clip": int((np.abs(data.actions) > TRAINING_CLIP).sum()),
    }
    if returns.size:
        out["mean_episode_length"] = float(lengths.mean())
        out["mean_episode_return"] = float(returns.mean())
        out["std_episode_return"] = float(returns.std())
    else:
        data.notes.append("no complete episode (no row ends an episode): no returns or score")
    if env and returns.size:
        if catalog.ENVS[env].goal_conditioned:  # returns are 0/1: the score is the success rate
            rate = float(scores.success(returns).mean())
            out["success_rate"] = rate
            out["normalized_score"] = float(scores.normalized_score(env, rate))
        else:
            out["normalized_score"] = float(scores.normalized_score(env, returns.mean()))
    out["metadata"] = {
        k: v
        for k, v in data.metadata.items()
        if isinstance(v, (str, int, float, bool)) and len(str(v)) <= 200
    }
    out["notes"] = data.notes
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m mjx_edp.data", description=__doc__.split("\n")[0]
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p_info = sub.add_parser("info", help="print one JSON summary of a dataset file, dir or name")
    p_info.add_argument("dataset", help="an .hdf5 file, a Minari dataset dir, or a D4RL-style name")
    p_info.add_argument(
        "--timeouts", choices=TIMEOUT_MODES, default="auto", help="see mjx_edp.data.d4rl"
    )
    p_info.add_argument(
        "--jsonl", action="store_true", help="print the summary on one line (for scripts)"
    )
    p_gen = sub.add_parser("generate", help="generate a D4RL-style dataset in MJX into the cache")
    p_gen.add_argument("name", choices=list(catalog.datasets()), metavar="NAME")
    p_gen.add_argument("--transitions", type=int, default=None, help="fewer than D4RL's size")
    p_gen.add_argument("--seed", type=int, default=None)
    p_gen.add_argument("--num-envs", type=int, default=None, help="parallel envs (lanes)")
    p_gen.add_argument("--backend", choices=("mjx", "c"), default=None, help="default: c on CPU")
    args = parser.parse_args(argv)
    try:
        if args.command == "info":
            print(json.dumps(info(args.dataset, args.timeouts), indent=None if args.jsonl else 2))
        else:
            options = {
                k: v
                for k, v in (
                    ("transitions", args.transitions),
                    ("seed", args.seed),
                    ("num_envs", args.num_envs),
                    ("backend", args.backend),
                )
                if v is not None
            }
            print(registry.generate_dataset(args.name, **options))
    except DatasetError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
