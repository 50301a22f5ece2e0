"""`FlatDataset`: a dataset in D4RL's flat layout held in numpy, what every reader (D4RL HDF5,
Minari) returns and what the checks (`validate`) and the transition convention (`d4rl`) take."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np


@dataclasses.dataclass
class FlatDataset:
    """A dataset in D4RL's flat layout, as stored (numpy; flags are bool).

    `episode_ends` is set by readers that know the episode boundaries exactly (Minari's groups);
    for D4RL files it is None and boundaries come from the flags (`scores.split_episodes`).
    `notes` records every conversion a reader or `qlearning_transitions` made.
    """

    path: str
    format: str  # "d4rl" or "minari"
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminals: np.ndarray
    timeouts: np.ndarray
    next_observations: np.ndarray | None = None
    infos: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    metadata: dict[str, Any] = dataclasses.field(default_factory=dict)
    episode_ends: np.ndarray | None = None
    notes: list[str] = dataclasses.field(default_factory=list)

    @property
    def size(self) -> int:
        return int(self.observations.shape[0])

    @property
    def obs_dim(self) -> int:
        return int(self.observations.shape[1])

    @property
    def act_dim(self) -> int:
        return int(self.actions.shape[1])
