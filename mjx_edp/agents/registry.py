"""`make_agent(name, family, **overrides)`: the six agents by name, with their presets bound.

agent = make_agent("edp_iql", family="antmaze")
state = agent.init(key, obs_dim, act_dim)
state, metrics = jax.jit(agent.update)(state, batch, key)
action = agent.act(state, obs, key, agent.eval_sampling)
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

from mjx_edp.agents import config as cfgs
from mjx_edp.agents import diffusion_ql, edp, td3bc
from mjx_edp.diffusion.samplers import SamplingConfig


class Agent(NamedTuple):
    name: str
    config: Any
    init: Callable  # (key, obs_dim, act_dim) -> state
    update: Callable  # (state, batch, key) -> (state, metrics); a module-level function
    act: Callable  # (state, obs, key, sampling_config) -> action
    eval_sampling: SamplingConfig | None  # the authors' evaluation sampler for this agent


def _edp(algo):
    return lambda family, **kw: cfgs.edp_preset(algo, family, **kw)


_AGENTS = {
    "edp_td3": (edp, _edp("td3")),
    "edp_crr": (edp, _edp("crr")),
    "edp_iql": (edp, _edp("iql")),
    "diffusion_bc": (edp, cfgs.diffusion_bc_preset),
    "diffusion_ql": (diffusion_ql, cfgs.diffusion_ql_preset),
    "td3bc": (td3bc, cfgs.td3bc_preset),
}
AGENT_NAMES = tuple(_AGENTS)


def make_agent(name: str, family: str = "locomotion", **overrides) -> Agent:
    if name not in _AGENTS:
        raise KeyError(f"unknown agent {name!r}; choose from {AGENT_NAMES}")
    module, preset = _AGENTS[name]
    config = preset(family, **overrides)
    if module is td3bc:
        eval_sampling = None
    elif module is diffusion_ql:
        eval_sampling = SamplingConfig(method="ddpm", num_candidates=50)
    else:
        eval_sampling = cfgs.EVAL_SAMPLING
    return Agent(
        name=name,
        config=config,
        init=functools.partial(module.init, config=config),
        update=module.update,
        act=module.act,
        eval_sampling=eval_sampling,
    )
