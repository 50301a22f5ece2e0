"""Evaluation cells: a trained cell's saved checkpoints evaluated again with other sampler
settings, in one compiled program over checkpoints x seeds x episodes, without retraining.

Which checkpoints: the last `RAT_WINDOW` (10) of the run, i.e. the evaluations RAT averages over
(the training cells keep exactly those: `train.keep_checkpoints` = 10), with the training run's
own evaluation keys, so a variant equal to the training sampler scores as training did.

- C.4 ablations go through the batched checkpoint evaluator (`mjx_edp.eval.batch.evaluate_runs`)
  with the run's `sampling.*` section overridden.
- TD3+BC with EAS (Table 6) needs a sampler the run's config cannot name: TD3+BC's evaluation
  sampler is None (a deterministic actor, `setup.eval_sampling`). `evaluate_with_sampling` is
  `evaluate_runs` for one run with the sampler given explicitly; `td3bc.act` reads only its
  `num_candidates` and `eas_temperature` (its docstring says how the candidates are drawn).
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from mjx_edp.diffusion.samplers import SamplingConfig
from mjx_edp.eval import batch
from mjx_edp.eval import metrics as em
from mjx_edp.run import checkpoint as ck
from mjx_edp.run.config import RunConfig
from mjx_edp.run.setup import RunSpec, build_env


def last_checkpoints(run_dir, window: int | None = em.RAT_WINDOW) -> list[int]:
    """The steps of the run's last `window` checkpoints (None: all of them)."""
    if not ck.checkpoint_dir(run_dir).is_dir():
        return []
    mngr = ck.Checkpointer(run_dir, read_only=True)
    try:
        steps = mngr.steps()
        return steps if window is None else steps[-window:]
    finally:
        mngr.close()


def eas_sampling(cfg: RunConfig) -> SamplingConfig:
    """TD3+BC's EAS settings: the run's N and temperature (50 and 1 by default, as for EDP)."""
    return SamplingConfig(
        num_candidates=cfg.sampling.num_candidates, eas_temperature=cfg.sampling.eas_temperature
    )


def eas_record(cfg: RunConfig) -> dict:
    """What a TD3+BC + EAS summary records as its sampler (only these fields are used)."""
    agent = RunSpec(cfg).agent.config
    return {
        "method": "eas_over_gaussian_perturbations",
        "num_candidates": cfg.sampling.num_candidates,
        "eas_temperature": cfg.sampling.eas_temperature,
        "candidates": f"pi(s) and pi(s) + clip({agent.policy_noise:g} N(0, I), "
        f"+-{agent.noise_clip:g}), clipped to [-1, 1]",
    }


def default_backend() -> str:
    return "c" if jax.default_backend() == "cpu" else "mjx"


def evaluate_overridden(
    run: batch.RunCheckpoints, overrides: dict, episodes: int, backend: str | None = None
) -> tuple[np.ndarray, dict, dict | None]:
    """(scores (ckpts, seeds, episodes), timing, sampler used) with `sampling.*` overridden."""
    (scores, sampling), timing = evaluate_overridden_many(run, [overrides], episodes, backend)
    return scores[0], timing, sampling[0]


def evaluate_overridden_many(
    run: batch.RunCheckpoints, overrides: list[dict], episodes: int, backend: str | None = None
) -> tuple[tuple[list[np.ndarray], list[dict | None]], dict]:
    """`evaluate_overridden` for several overrides of one run's checkpoints at once: variants
    that differ only in the C.4 scales (`batch.RUNTIME_SAMPLING`, all of the ablation table)
    share one compiled program; the timing is the whole call's."""
    cfgs = [run.config.with_sampling(**o) for o in overrides]
    results, timing = batch.evaluate_runs(
        [dataclasses.replace(run, config=c) for c in cfgs],
        episodes,
        None,
        backend or default_backend(),
    )
    samplings = [_plain(RunSpec(c).sampling) for c in cfgs]
    return ([r["scores"] for r in results], samplings), timing


def evaluate_with_sampling(
    run: batch.RunCheckpoints,
    sampling: SamplingConfig | None,
    episodes: int,
    backend: str | None = None,
) -> tuple[np.ndarray, dict]:
    """As `evaluate_overridden`, with the sampler given instead of taken from the config."""
    cfg, agent = run.config, run.spec.agent
    env = build_env(cfg, backend=backend or default_backend())
    states = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), run.states)
    keys = batch.policy_keys(run, None)
    out, timing = batch.run_program(env, agent.act, sampling, episodes, states, keys, cfg)
    shape = (len(run.steps), int(keys.shape[0]) // len(run.steps))
    returns = np.asarray(out["returns"]).reshape(shape + (episodes,))
    return em.episode_scores(cfg.env.name, returns), timing


def _plain(sampling: SamplingConfig | None) -> dict | None:
    return None if sampling is None else dataclasses.asdict(sampling)
