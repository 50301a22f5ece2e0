"""`AgentSpec`: all that training and evaluation need to know about one agent, registered once by
its own module (`register(...)` next to the module's functions) and read by name
(`registry.agent_spec`, `registry.make_agent`).

Code outside `mjx_edp.agents` asks the spec, never the agent's type: whether to store the
dataset's observation statistics, which sampler evaluates it, whether its loss weight eta is
traced (runs differing only in eta then share one compiled program, `experiments.group`). Reward
scaling is no spec field: every config class answers `reward_normalization` (a field of
`EDPConfig`, a constant "none" of `TD3BCConfig`), applied to the dataset at load time.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping
from typing import Any

from mjx_edp.agents.config import FAMILIES
from mjx_edp.diffusion.samplers import SamplingConfig


@dataclasses.dataclass(frozen=True)
class AgentSpec:
    name: str
    init: Callable  # (key, obs_dim, act_dim, config) -> state
    update: Callable  # (state, batch, key[, eta]) -> (state, metrics); a module-level function
    act: Callable  # (state, obs, key, sampling_config) -> action
    config_class: type
    presets: Mapping[str, Callable[..., Any]]  # task family -> (**overrides) -> config
    # The authors' evaluation sampler; None: a deterministic actor (no diffusion chain to sample).
    eval_sampling: SamplingConfig | None
    # (state, obs_mean, obs_std) -> state: stores the dataset's observation normaliser; None: the
    # agent reads raw observations.
    with_obs_stats: Callable | None = None
    # `update(..., eta=...)` takes the config's loss weight eta as a traced value, so that runs
    # whose configs differ only in eta are one program's runs (EDP-TD3 with diffusion BC).
    traced_eta: bool = False
    # Metrics the update logs only where eta != 0 (its program with eta = 0 skips the term).
    eta_metrics: tuple[str, ...] = ()

    def config(self, family: str = "locomotion", **overrides):
        """The family's preset with `overrides` (fields of `config_class`) applied."""
        if family not in self.presets:
            raise ValueError(f"family must be one of {tuple(self.presets)}, got {family!r}")
        return self.presets[family](**overrides)


SPECS: dict[str, AgentSpec] = {}  # by name, in registration order


def register(name: str, **fields) -> AgentSpec:
    """Add the agent `name` (the other `AgentSpec` fields by keyword); names are unique."""
    if name in SPECS:
        raise ValueError(f"agent {name!r} is registered twice")
    SPECS[name] = spec = AgentSpec(name, **fields)
    return spec


def agent_names() -> tuple[str, ...]:
    """Registered agent names in registration order (read at each call: an agent a user's module
    registers later is a valid `algo.name` everywhere)."""
    return tuple(SPECS)


def per_family(preset: Callable, *args) -> dict[str, Callable]:
    """`{family: preset(*args, family, **overrides)}` for every task family."""
    return {f: functools.partial(preset, *args, f) for f in FAMILIES}
