"""`python -m mjx_edp.train env=hopper [algo=edp_td3] [train.steps=...] [key=value ...]`

Hydra composes `mjx_edp/conf/config.yaml` (config groups `env/` and `algo/`); `-m` sweeps over
comma-separated values. The composed tree becomes a typed `RunConfig`; bad values, unknown
datasets, misfit dataset shapes and unreadable checkpoints end with one line on stderr and exit
status 2 (a non-finite loss: 3), with no traceback and nothing overwritten.

Where a run goes is ours, not Hydra's: `run_dir=DIR` (resumed when DIR holds the same run), or
`name=NAME` under `runs_root=DIR` (default `runs/`). Hydra's own `hydra.run.dir`,
`hydra.sweep.dir` and `hydra.sweep.subdir` would be silently ignored, so they are refused before
anything runs (one line naming the key to use instead, exit status 2).
"""

from __future__ import annotations

import logging
import sys

import hydra
from omegaconf import DictConfig, OmegaConf

from mjx_edp.conf import register_base
from mjx_edp.data.errors import DatasetError
from mjx_edp.run.checkpoint import CheckpointError
from mjx_edp.run.config import ConfigError, RunConfig

register_base()

# Hydra's output-directory keys, and what to set instead: the run directory is RunConfig's.
HYDRA_DIR_KEYS = {
    "hydra.run.dir": "set run_dir=DIR instead",
    "hydra.sweep.dir": "set runs_root=DIR instead (a sweep's jobs each get a directory under it)",
    "hydra.sweep.subdir": "name the jobs with name=... instead (each a directory under runs_root)",
}


def hydra_dir_error(argv: list[str]) -> str | None:
    """The message refusing a Hydra output-directory override in `argv`, or None."""
    for arg in argv:
        key = arg.split("=", 1)[0].lstrip("+~")
        if key in HYDRA_DIR_KEYS:
            return f"{key} is not used by mjx_edp.train; {HYDRA_DIR_KEYS[key]}"
    return None


def algo_key_error(argv: list[str]) -> str | None:
    """The message refusing an `algo.FIELD=` that is no field of the chosen agent's config, or
    None: said here with the valid fields (Hydra would only say the key is not in its node)."""
    from mjx_edp.agents.spec import agent_names
    from mjx_edp.conf import algo_node

    keys = [a.split("=", 1)[0].lstrip("+~") for a in argv if "=" in a]
    choices = [a.split("=", 1)[1] for a in argv if a.split("=", 1)[0] == "algo"]
    name = choices[-1] if choices else "auto"
    if name not in ("auto", *agent_names()):  # a sweep or an unknown name: Hydra's to say
        return None
    node = algo_node(name)
    valid = [f"algo.{k}" for k, v in node.items() if not isinstance(v, dict)]
    valid += [f"algo.{k}.{f}" for k, v in node.items() if isinstance(v, dict) for f in v]
    unknown = [k for k in keys if k.startswith("algo.") and k not in valid]
    if not unknown:
        return None
    return f"{', '.join(unknown)}: no field of algo={name}'s config; valid: {', '.join(valid)}"


def main() -> None:
    """The CLI: refuses Hydra's directory keys before Hydra creates them, and `algo.*` keys the
    agent has not, then runs Hydra."""
    error = hydra_dir_error(sys.argv[1:]) or algo_key_error(sys.argv[1:])
    if error is not None:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    _train_main()


@hydra.main(version_base=None, config_path="../conf", config_name="config")
def _train_main(cfg: DictConfig) -> None:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    for noisy in ("absl", "jax", "orbax"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
    try:
        config = RunConfig.from_dict(OmegaConf.to_container(cfg, resolve=True))
        from mjx_edp.train.loop import TrainingDiverged, train

        try:
            run_dir = train(config)
        except TrainingDiverged as e:
            print(f"error: {e}", file=sys.stderr)
            sys.exit(3)
    except (ConfigError, DatasetError, CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    print(f"run directory: {run_dir}")
    if config.eval.deferred:  # the loop only kept the checkpoints
        print(f"evaluations deferred: `python -m mjx_edp.eval run={run_dir}` evaluates them all")


if __name__ == "__main__":
    main()
