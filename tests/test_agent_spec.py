"""The agent registry: one `AgentSpec` per agent, and the facts the training code reads from it."""

from __future__ import annotations

import dataclasses

import pytest

from mjx_edp.agents import agent_names, config, edp, make_agent, td3bc
from mjx_edp.agents.registry import DEFAULT_AGENT, agent_spec
from mjx_edp.agents.spec import register
from mjx_edp.conf import algo_node
from mjx_edp.diffusion.samplers import SamplingConfig


def test_every_agent_is_registered_once_with_its_cli_choice():
    assert agent_names() == (
        "edp_td3", "edp_crr", "edp_iql", "diffusion_bc", "diffusion_ql", "td3bc",
    )  # fmt: skip
    for name in agent_names():  # Hydra's `algo=NAME` choice (the group is the registry)
        assert algo_node(name)["name"] == name
    with pytest.raises(ValueError, match="twice"):
        register("td3bc")
    assert set(DEFAULT_AGENT.values()) <= set(agent_names())


@pytest.mark.parametrize("family", config.FAMILIES)
@pytest.mark.parametrize("name", agent_names())
def test_make_agent_is_the_spec_with_its_preset(name, family):
    spec, agent = agent_spec(name), make_agent(name, family=family)
    assert agent.config == spec.presets[family]() and type(agent.config) is spec.config_class
    assert (agent.update, agent.act, agent.init.func) == (spec.update, spec.act, spec.init)
    assert agent.eval_sampling == spec.eval_sampling


def test_evaluation_samplers_and_grouping_per_agent():
    edp_like = ("edp_td3", "edp_crr", "edp_iql", "diffusion_bc")
    for name in edp_like:
        assert agent_spec(name).eval_sampling == SamplingConfig(num_candidates=50)
    assert agent_spec("diffusion_ql").eval_sampling == SamplingConfig(
        method="ddpm", num_candidates=50
    )
    assert agent_spec("td3bc").eval_sampling is None
    # eta traced wherever the update is EDP's (Diffusion-QL's is too)
    for name in agent_names():
        spec = agent_spec(name)
        assert spec.traced_eta == (spec.update is edp.update)
        assert spec.eta_metrics == (edp.IMPROVEMENT_METRICS if spec.traced_eta else ())
        assert (spec.with_obs_stats is not None) == (name == "td3bc")
    assert agent_spec("td3bc").with_obs_stats is td3bc.with_obs_stats


def test_every_config_answers_its_reward_normalization():
    assert make_agent("td3bc").config.reward_normalization == "none"
    assert make_agent("edp_iql").config.reward_normalization == "return_range"
    assert make_agent("edp_iql", "antmaze").config.reward_normalization == "none"
    fields = {f.name for f in dataclasses.fields(td3bc.TD3BCConfig)}
    assert "reward_normalization" not in fields  # a constant: not in a run's agent record
