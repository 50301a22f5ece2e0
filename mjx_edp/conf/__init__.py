"""Hydra configuration. The typed defaults live in `mjx_edp.run.config.RunConfig`; they are
registered here as the `base` node of Hydra's ConfigStore, with the `env` and `algo` config
groups built from the env and agent registries: `env=NAME` and `algo=NAME` select any registered
env or agent (one a user's module registers before `register_base` runs too), and `config.yaml`
only selects.

An `algo=NAME` node lists every field of the agent's config class as "???" (not set: the
preset's value), so that `algo.eta=0.5` sets a field without Hydra's `+`, and the fields of a
config field (`algo.sampling.method=...`: the critic's target sampler) the same way;
`RunConfig.from_dict` drops the fields left unset and checks the others against the agent's
config class. `algo=auto` (the paper's agent for the env's family) lists the fields of every
family's default agent."""

from __future__ import annotations

import dataclasses

UNSET = "???"  # OmegaConf's MISSING: a field the command did not set


def algo_node(name: str) -> dict:
    """The `algo` group's node for agent `name` (or `auto`)."""
    from mjx_edp.agents.registry import DEFAULT_AGENT, agent_spec

    agents = sorted(set(DEFAULT_AGENT.values())) if name == "auto" else [name]
    fields = {f.name: f for a in agents for f in dataclasses.fields(agent_spec(a).config_class)}
    return {"name": name, **{k: _unset(fields[k]) for k in sorted(fields)}}


def _unset(field: dataclasses.Field):
    """UNSET, or for a config of its own (EDPConfig.sampling) a node of its fields, each UNSET
    (`algo.sampling.method=dpm_solver_pp_3s`)."""
    if dataclasses.is_dataclass(field.default):
        return {f.name: UNSET for f in dataclasses.fields(field.default)}
    return UNSET


def register_base() -> None:
    from hydra.core.config_store import ConfigStore

    from mjx_edp.agents.spec import agent_names
    from mjx_edp.envs.spec import env_names
    from mjx_edp.run.config import RunConfig

    store = ConfigStore.instance()
    store.store(name="base", node=RunConfig().to_dict())
    for name in env_names():
        store.store(group="env", name=name, node={"name": name})
    for name in ("auto", *agent_names()):
        store.store(group="algo", name=name, node=algo_node(name))
