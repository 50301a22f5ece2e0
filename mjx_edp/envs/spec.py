"""`EnvSpec`: everything the rest of the package needs to know about an env, registered once.

Each env has one `register(EnvSpec(...))` call (`envs/registry.py`); the dataset registry, the
D4RL scores, the run config, the evaluator and the experiment tables read these fields instead
of comparing env names. This module imports nothing heavy: the constructors are given as
callables by the registering module.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

FAMILIES = ("locomotion", "antmaze")  # agent presets and paper tables (Kang et al. 2023)


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    name: str  # what `envs.make` takes
    family: str  # one of FAMILIES
    obs_dim: int  # checked against the model by tests/test_env_spec.py
    act_dim: int
    # D4RL's REF_MIN_SCORE / REF_MAX_SCORE (Fu et al. 2020) for `scores.normalized_score`.
    ref_scores: tuple[float, float]
    dataset_prefix: str  # dataset names are "{prefix}-{variant}"; Minari/gym ids start with it
    datasets: tuple[str, ...]  # every dataset name of the env, D4RL's
    default_dataset: str  # what a run trains on when none is given
    # False for ant-maze: its `terminals` mark goal hits inside episodes (`data/scores.py`).
    terminals_end_episodes: bool
    goal_conditioned: bool  # episodes have a goal; returns are 0/1 and success is counted
    tracks_flips: bool  # the env reports the `upside_down` metric the evaluator counts
    has_maze: bool  # takes a `maze` option, chosen by the dataset; trajectories are plotted
    presets: tuple[str, ...]  # `make(preset=...)` choices
    config: Callable[[], Any] = dataclasses.field(repr=False)  # the default config dataclass
    build: Callable[[Any], Any] = dataclasses.field(repr=False)  # config -> unwrapped env
    gym_id: str | None = None  # Gymnasium's C env of the task, for `eval.gym_check`
    aliases: tuple[str, ...] = ()  # other spellings, for `env_spec(..., aliases=True)`

    def __post_init__(self):
        if self.family not in FAMILIES:
            raise ValueError(f"env {self.name!r}: family {self.family!r} not in {FAMILIES}")
        if self.default_dataset not in self.datasets:
            raise ValueError(f"env {self.name!r}: default dataset not among its datasets")


SPECS: dict[str, EnvSpec] = {}  # in registration order
_ALIASES: dict[str, str] = {}


def register(spec: EnvSpec) -> EnvSpec:
    if spec.name in SPECS:
        raise ValueError(f"env {spec.name!r} registered twice")
    SPECS[spec.name] = spec
    for alias in spec.aliases:
        _ALIASES[alias] = spec.name
    return spec


def env_spec(name: str, *, aliases: bool = False) -> EnvSpec:
    """The spec of env `name` (or, with `aliases`, one of its other spellings); ValueError
    listing the valid names."""
    spec = SPECS.get(_ALIASES.get(name, name) if aliases else name)
    if spec is None:
        raise ValueError(f"unknown env {name!r}; valid: {list(SPECS)}")
    return spec


def env_names(family: str | None = None) -> tuple[str, ...]:
    """Registered env names, all or those of one family, in registration order (read at each
    call: an env a user's module registers later is a valid choice everywhere)."""
    return tuple(n for n, s in SPECS.items() if family is None or s.family == family)
