"""`make(name, **overrides)`: the one way to build an env.

    env = make("hopper")                      # D4RL-faithful dynamics, 1000-step time limit
    env = make("ant_maze", maze="large")      # antmaze-large, evaluation goal
    env = make("hopper", preset="fast")       # Euler + fewer solver steps: NOT D4RL's dynamics

Unknown names or options raise a ValueError that lists the valid choices.
"""

from __future__ import annotations

import dataclasses

from mjx_edp.envs import ant_maze, locomotion
from mjx_edp.envs.base import config_replace
from mjx_edp.envs.wrappers import EpisodeWrapper

LOCOMOTION = ("hopper", "walker2d", "halfcheetah")
ENV_NAMES = LOCOMOTION + ("ant_maze",)
PRESETS = ("faithful", "fast")


def default_config(name: str):
    if name in LOCOMOTION:
        return locomotion.LocomotionConfig()
    if name == "ant_maze":
        return ant_maze.AntMazeConfig()
    raise ValueError(f"unknown env {name!r}; valid: {list(ENV_NAMES)}")


def make(name: str, *, preset: str = "faithful", time_limit: bool = True, **overrides):
    """Build env `name` with config `overrides` (fields of its config dataclass).

    `time_limit=True` wraps it in `EpisodeWrapper` (sets `truncation` at `episode_length`).
    """
    config = default_config(name)
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; valid: {list(PRESETS)}")
    if preset == "fast":
        if name not in LOCOMOTION:
            raise ValueError(f"preset 'fast' exists for {list(LOCOMOTION)}, not {name!r}")
        config = dataclasses.replace(config, **locomotion.FAST_OVERRIDES)
    config = config_replace(config, overrides, name)
    env = locomotion.Locomotion(name, config) if name in LOCOMOTION else ant_maze.AntMaze(config)
    return EpisodeWrapper(env) if time_limit else env
