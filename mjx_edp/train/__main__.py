"""`python -m mjx_edp.train env=hopper [algo=edp_td3] [train.steps=...] [key=value ...]`

Hydra composes `mjx_edp/conf/config.yaml` (config groups `env/` and `algo/`); `-m` sweeps over
comma-separated values. The composed tree becomes a typed `RunConfig`; bad values, unknown
datasets, misfit dataset shapes and unreadable checkpoints end with one line on stderr and exit
status 2 (a non-finite loss: 3), with no traceback and nothing overwritten.
"""

from __future__ import annotations

import logging
import sys

import hydra
from omegaconf import DictConfig, OmegaConf

from mjx_edp.conf import register_base
from mjx_edp.data.errors import DatasetError
from mjx_edp.train.checkpoint import CheckpointError
from mjx_edp.train.config import ConfigError, RunConfig

register_base()


@hydra.main(version_base=None, config_path="../conf", config_name="config")
def main(cfg: DictConfig) -> None:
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
