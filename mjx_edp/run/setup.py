"""From a resolved `RunConfig` to the objects a run needs: the agent, the evaluation env, the
evaluation sampler, and the on-device dataset (checked against the env). `RunSpec` holds what a
config derives, each built once: a loaded run (`eval.batch.RunCheckpoints`), a policy and the
training loop keep one instead of deriving the agent again where they use it."""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import logging
from pathlib import Path

import numpy as np

from mjx_edp.agents.registry import Agent, agent_spec, make_agent
from mjx_edp.data import dataset as ds
from mjx_edp.data import registry as data_registry
from mjx_edp.data.d4rl import qlearning_transitions
from mjx_edp.data.errors import DatasetError
from mjx_edp.diffusion.samplers import SamplingConfig
from mjx_edp.envs.registry import make as make_env
from mjx_edp.envs.spec import EnvSpec
from mjx_edp.run.config import ConfigError, RunConfig

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """A resolved config and what it derives, each built on first use and kept: the agent (its
    preset with the `algo.*` fields), the env's spec (shapes, scores, flags) and the evaluation
    sampler (None: a deterministic actor)."""

    cfg: RunConfig

    @functools.cached_property
    def agent(self) -> Agent:
        return build_agent(self.cfg)

    @property
    def env(self) -> EnvSpec:
        return self.cfg.env_spec

    @functools.cached_property
    def sampling(self) -> SamplingConfig | None:
        return eval_sampling(self.cfg, self.agent)


def build_agent(cfg: RunConfig) -> Agent:
    """The agent of `algo.name` (`auto`: the family's), its preset with the `algo.*` fields set."""
    params = cfg.agent_params()  # unknown or mistyped fields, named
    try:
        return make_agent(cfg.agent_name, family=cfg.family, **params)
    except ValueError as e:  # a value the preset refuses (reward_normalization=zscore)
        raise ConfigError(f"algo {cfg.agent_name}: {e}") from None


def agent_identity(cfg: RunConfig) -> dict:
    """What the agents of cells must share to be one program's: the update function and its
    config, less eta where the update takes it traced (EDP-TD3 = diffusion BC but for eta)."""
    if cfg.algo.name == "auto":  # unresolved: its section is what it has
        return cfg.to_dict()["algo"]
    agent = build_agent(cfg)
    conf = dataclasses.asdict(agent.config)
    if agent_spec(agent.name).traced_eta:
        conf.pop("eta")
    return {"update": f"{agent.update.__module__}.{agent.update.__name__}", "config": conf}


def agent_record(cfg: RunConfig) -> dict:
    """The agent's resolved hyper-parameters (its preset plus the `algo.*` fields) as JSON values:
    kept in a run's config.json, so that a resume notices a preset that changed meanwhile."""
    return json.loads(json.dumps(dataclasses.asdict(build_agent(cfg).config)))


def eval_sampling(cfg: RunConfig, agent: Agent) -> SamplingConfig | None:
    """The run's evaluation sampler (`sampling.*`), its `method: auto` read as the agent's own;
    None for an agent without one (TD3+BC: a deterministic actor)."""
    if agent.eval_sampling is None:
        return None
    if cfg.sampling.method != "auto":
        return cfg.sampling
    return dataclasses.replace(cfg.sampling, method=agent.eval_sampling.method)


def build_env(cfg: RunConfig, backend: str | None = None):
    kw = {"backend": backend or cfg.eval.backend}
    if cfg.env.episode_length is not None:
        kw["episode_length"] = cfg.env.episode_length
    if cfg.env_spec.has_maze:  # the maze of the dataset (`RunConfig.maze`)
        kw["maze"] = cfg.maze
    try:
        return make_env(cfg.env.name, **kw)
    except ValueError as e:
        raise ConfigError(f"env {cfg.env.name}: {e}") from None


def load_dataset(cfg: RunConfig, obs_dim: int, act_dim: int):
    """Numpy transitions of `dataset_path` (or the named dataset), checked against the env, and
    the dataset's name (from the request, the file's metadata, or its file name)."""
    source = cfg.dataset_path or cfg.dataset
    loaded = data_registry.load_flat(source, generate=cfg.dataset_path is None)
    transitions = qlearning_transitions(loaded.data)
    label = loaded.spec.name if loaded.spec else Path(str(source)).stem
    got = (int(transitions.obs.shape[-1]), int(transitions.action.shape[-1]))
    if got != (obs_dim, act_dim):
        raise DatasetError(
            source,
            None,
            f"has observations/actions of width {got[0]}/{got[1]}, but env '{cfg.env.name}' "
            f"has {obs_dim}/{act_dim}",
            "use a dataset recorded in this env",
        )
    if transitions.obs.shape[0] == 0:
        raise DatasetError(source, None, "has no transitions")
    transitions = ds.prepare_for_training(transitions)
    log.info("dataset %s: %d transitions", source, transitions.obs.shape[0])
    return transitions, label


def data_digest(transitions) -> str:
    """A short content hash of the training transitions (before reward scaling): a run records it
    per session, so that resuming on another sample of the same recipe (regenerated on a CPU of
    another instruction set, docs/datasets.md's *Samples and CPUs*) is refused, not mixed in."""
    h = hashlib.blake2b(digest_size=8)
    for x in (transitions.obs, transitions.action, transitions.reward, transitions.next_obs):
        a = np.ascontiguousarray(x)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.data)
    return h.hexdigest()


def scale_rewards(transitions, agent_config, cfg: RunConfig):
    """The dataset with the agent's `reward_normalization` applied (logged; 1 leaves it as is)."""
    kind = agent_config.reward_normalization
    source = cfg.dataset_path or cfg.dataset
    scale = ds.reward_scale(transitions, kind, source)
    if scale == 1.0:
        return transitions
    log.info("dataset %s: rewards x %.4g (%s)", source, scale, kind)
    return transitions.replace(
        reward=np.asarray(transitions.reward, np.float32) * np.float32(scale)
    )


def obs_stats(transitions) -> tuple[np.ndarray, np.ndarray]:
    return ds.observation_stats(transitions)
