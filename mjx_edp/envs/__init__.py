"""MJX environments: D4RL gym-locomotion (hopper, walker2d, halfcheetah) and antmaze-v2."""

from mjx_edp.envs.base import MjxEnv, State
from mjx_edp.envs.registry import default_config, make
from mjx_edp.envs.spec import EnvSpec, env_names, env_spec
from mjx_edp.envs.wrappers import AutoResetWrapper, EpisodeWrapper, VmapWrapper

__all__ = [
    "AutoResetWrapper",
    "EnvSpec",
    "EpisodeWrapper",
    "MjxEnv",
    "State",
    "VmapWrapper",
    "default_config",
    "env_names",
    "env_spec",
    "make",
]
