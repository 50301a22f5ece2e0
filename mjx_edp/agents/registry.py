"""`make_agent(name, family, **overrides)`: the agents by name, with their presets bound.

agent = make_agent("edp_iql", family="antmaze")
state = agent.init(key, obs_dim, act_dim)
state, metrics = jax.jit(agent.update)(state, batch, key)
action = agent.act(state, obs, key, agent.eval_sampling)

Each agent module registers its agents (`spec.register`); importing the modules here fills the
registry, so `agent_names()` lists them in registration order. `agent_spec(name)` is the rest of what
the training code needs to know of an agent (`spec.AgentSpec`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

from mjx_edp.agents import diffusion_ql, edp, td3bc  # noqa: F401  (they register their agents)
from mjx_edp.agents.spec import SPECS, AgentSpec, agent_names
from mjx_edp.diffusion.samplers import SamplingConfig

# `algo.name=auto`: the paper's choice per task family.
DEFAULT_AGENT = {"locomotion": "edp_td3", "antmaze": "edp_iql"}


class Agent(NamedTuple):
    name: str
    config: Any
    init: Callable  # (key, obs_dim, act_dim) -> state
    update: Callable  # (state, batch, key) -> (state, metrics); a module-level function
    act: Callable  # (state, obs, key, sampling_config) -> action
    eval_sampling: SamplingConfig | None  # the authors' evaluation sampler for this agent


def agent_spec(name: str) -> AgentSpec:
    if name not in SPECS:
        raise KeyError(f"unknown agent {name!r}; choose from {agent_names()}")
    return SPECS[name]


def make_agent(name: str, family: str = "locomotion", **overrides) -> Agent:
    spec = agent_spec(name)
    config = spec.config(family, **overrides)
    return Agent(
        name=name,
        config=config,
        init=functools.partial(spec.init, config=config),
        update=spec.update,
        act=spec.act,
        eval_sampling=spec.eval_sampling,
    )
