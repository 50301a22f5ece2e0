"""`make(name, **overrides)`: the one way to build an env, and the one registration of each env.

    env = make("hopper")                      # D4RL-faithful dynamics, 1000-step time limit
    env = make("ant_maze", maze="large")      # antmaze-large, evaluation goal
    env = make("hopper", preset="fast")       # Euler + fewer solver steps: NOT D4RL's dynamics

Unknown names or options raise a ValueError that lists the valid choices. Adding an env is one
`register(EnvSpec(...))` call below (`spec.py` says what each field is for).
"""

from __future__ import annotations

import dataclasses
import functools

from mjx_edp.envs import ant_maze, locomotion
from mjx_edp.envs.base import config_replace
from mjx_edp.envs.spec import SPECS, EnvSpec, env_spec, register
from mjx_edp.envs.wrappers import EpisodeWrapper

PRESETS = ("faithful", "fast")
# D4RL's dataset names (Fu et al. 2020): "{env}-{quality}" and "antmaze-{variant}".
LOCOMOTION_QUALITIES = ("random", "medium", "medium-replay", "medium-expert", "expert")
ANTMAZE_VARIANTS = (
    "umaze",
    "umaze-diverse",
    "medium-play",
    "medium-diverse",
    "large-play",
    "large-diverse",
)


def _locomotion(name, obs_dim, act_dim, ref_scores, gym_id, aliases=()):
    return EnvSpec(
        name=name,
        family="locomotion",
        obs_dim=obs_dim,
        act_dim=act_dim,
        ref_scores=ref_scores,
        dataset_prefix=name,
        datasets=tuple(f"{name}-{q}" for q in LOCOMOTION_QUALITIES),
        default_dataset=f"{name}-medium",
        terminals_end_episodes=True,
        goal_conditioned=False,
        tracks_flips=False,
        has_maze=False,
        presets=PRESETS,
        config=locomotion.LocomotionConfig,
        build=functools.partial(locomotion.Locomotion, name),
        gym_id=gym_id,
        aliases=aliases,
    )


register(_locomotion("hopper", 11, 3, (-20.272305, 3234.3), "Hopper-v4"))
register(_locomotion("walker2d", 17, 6, (1.629008, 4592.3), "Walker2d-v4"))
register(
    _locomotion(
        "halfcheetah", 17, 6, (-280.178953, 12135.0), "HalfCheetah-v4", aliases=("half_cheetah",)
    )
)
register(
    EnvSpec(
        name="ant_maze",
        family="antmaze",
        obs_dim=29,
        act_dim=8,
        # An evaluation episode ends at the goal with return 1, else times out with 0.
        ref_scores=(0.0, 1.0),
        dataset_prefix="antmaze",
        datasets=tuple(f"antmaze-{v}" for v in ANTMAZE_VARIANTS),
        default_dataset="antmaze-umaze",
        terminals_end_episodes=False,
        goal_conditioned=True,
        tracks_flips=True,
        has_maze=True,
        presets=("faithful",),
        config=ant_maze.AntMazeConfig,
        build=ant_maze.AntMaze,
        aliases=("antmaze",),
    )
)


def default_config(name: str):
    return env_spec(name).config()


def make(name: str, *, preset: str = "faithful", time_limit: bool = True, **overrides):
    """Build env `name` with config `overrides` (fields of its config dataclass).

    `time_limit=True` wraps it in `EpisodeWrapper` (sets `truncation` at `episode_length`).
    """
    spec = env_spec(name)
    config = spec.config()
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; valid: {list(PRESETS)}")
    if preset not in spec.presets:
        having = [n for n, s in SPECS.items() if preset in s.presets]
        raise ValueError(f"preset {preset!r} exists for {having}, not {name!r}")
    if preset == "fast":
        config = dataclasses.replace(config, **locomotion.FAST_OVERRIDES)
    config = config_replace(config, overrides, name)
    env = spec.build(config)
    return EpisodeWrapper(env) if time_limit else env
