"""One seed's diffusion policy at one checkpoint, and dataset states to look at it on: what the
diagnostic scripts share (`scripts/eas_candidates.py`, `scripts/sampler_distance.py`,
`scripts/diffusion_loss_by_step.py`)."""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from mjx_edp.agents import edp
from mjx_edp.data import registry
from mjx_edp.eval import __main__ as eval_cli
from mjx_edp.eval import batch
from mjx_edp.run.checkpoint import CheckpointError
from mjx_edp.run.config import ConfigError, RunConfig


def edp_seed(
    run_dir: str, step: int, seed_index: int = 0, sampling: Sequence[str] = ()
) -> tuple[batch.RunCheckpoints, edp.EDPState, dict]:
    """The run at `step`, read and checked as `python -m mjx_edp.eval run=DIR checkpoints=STEP
    sampling.FIELD=VALUE ...` reads it (`sampling`: "FIELD=VALUE" strings), and its seed
    `seed_index`'s state, and the sampling fields as read (typed values). A bad run, step or
    field, or a run without a diffusion policy, exits with one error line."""
    try:
        given = eval_cli.parse(
            [f"run={run_dir}", f"checkpoints={step}", *(f"sampling.{f}" for f in sampling)]
        )
        run = batch.load_run(given.runs[0], given.checkpoints)
        if given.sampling:
            run = batch.with_sampling(run, dict(given.sampling))
    except (ConfigError, CheckpointError) as e:
        raise SystemExit(f"error: {e}") from None
    state = jax.tree.map(lambda x: x[0, seed_index], run.states)
    if not isinstance(state, edp.EDPState):
        algo = run.config.algo.name
        raise SystemExit(f"error: {run_dir} is a {algo} run; it has no diffusion policy")
    return run, state, dict(given.sampling)


def dataset_states(cfg: RunConfig, n: int) -> tuple[jax.Array, jax.Array]:
    """`n` (observation, action) pairs of the run's dataset, spread evenly over it."""
    data = registry.load_transitions(cfg.dataset_path or cfg.dataset)
    rows = np.linspace(0, len(data.obs) - 1, n).astype(int)
    return jnp.asarray(np.asarray(data.obs)[rows]), jnp.asarray(np.asarray(data.action)[rows])
