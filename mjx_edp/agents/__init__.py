"""Offline-RL agents: EDP (TD3 / CRR / IQL improvement), diffusion BC, Diffusion-QL, TD3+BC."""

from mjx_edp.agents.config import EDPConfig, TD3BCConfig
from mjx_edp.agents.registry import Agent, make_agent
from mjx_edp.agents.spec import agent_names
from mjx_edp.agents.updates import fused_updates, run_updates

__all__ = [
    "agent_names",
    "Agent",
    "EDPConfig",
    "TD3BCConfig",
    "fused_updates",
    "make_agent",
    "run_updates",
]
