"""D4RL normalized scores (Fu et al. 2020) and per-episode returns of a flat dataset.

`normalized_score = 100 * (return - ref_min) / (ref_max - ref_min)` with D4RL's reference returns
(random and expert policies, v2 tasks). Ant-maze uses (0, 1): an evaluation episode ends at the
goal with return 1, else times out with 0, so the score is 100 x success rate.

Episodes in D4RL's flat layout end where `terminals` or `timeouts` is set. Ant-maze is the
exception: its `terminals` mark goal hits (rewards relabelled against the evaluation goal) in the
middle of episodes that go on, so only `timeouts` end its episodes (as IQL's loader also found).
"""

from __future__ import annotations

import numpy as np

from mjx_edp.envs.spec import SPECS, env_spec

# (ref_min, ref_max) per env, D4RL's REF_MIN_SCORE / REF_MAX_SCORE for the v2 datasets: a view
# of the envs' registrations (`EnvSpec.ref_scores`).
REF_SCORES: dict[str, tuple[float, float]] = {n: s.ref_scores for n, s in SPECS.items()}


def ref_scores(env: str) -> tuple[float, float]:
    """(ref_min, ref_max) of an env, by name or alias ("antmaze", "half_cheetah")."""
    try:
        return env_spec(env, aliases=True).ref_scores
    except ValueError:
        raise KeyError(
            f"no D4RL reference scores for env {env!r}; known: {sorted(REF_SCORES)}"
        ) from None


def normalized_score(env: str, returns):
    """D4RL normalized score (x100) of an episode return or an array of them."""
    lo, hi = ref_scores(env)
    return 100.0 * (np.asarray(returns, dtype=np.float64) - lo) / (hi - lo)


def episode_ends(
    terminals: np.ndarray, timeouts: np.ndarray, terminals_end_episodes: bool = True
) -> np.ndarray:
    """Bool mask of the rows that close an episode (see module doc for ant-maze)."""
    ends = np.asarray(timeouts, dtype=bool).copy()
    if terminals_end_episodes:
        ends |= np.asarray(terminals, dtype=bool)
    return ends


def split_episodes(ends: np.ndarray) -> tuple[list[tuple[int, int]], int]:
    """[start, stop) row ranges of the complete episodes, and the length of an unfinished tail
    (rows after the last end: a dataset cut mid-episode; they are not an episode)."""
    stops = np.flatnonzero(ends) + 1
    starts = np.concatenate([[0], stops[:-1]])
    tail = len(ends) - (int(stops[-1]) if stops.size else 0)
    return list(zip(starts.tolist(), stops.tolist(), strict=True)), tail


def episode_returns(rewards: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Undiscounted return and length of every complete episode (float64 sums), and the tail."""
    ranges, tail = split_episodes(ends)
    stops = np.array([b for _, b in ranges], dtype=np.int64)
    lengths = np.diff(np.concatenate([[0], stops]))
    sums = np.concatenate([[0.0], np.cumsum(np.asarray(rewards, dtype=np.float64))])
    returns = sums[stops] - sums[stops - lengths]
    return returns, lengths, tail


def success(returns: np.ndarray) -> np.ndarray:
    """Ant-maze: an episode succeeds if it ever reaches the goal (any reward > 0). This is the
    dataset-side analogue of the evaluation return, where the episode stops at the first hit."""
    return (np.asarray(returns) > 0).astype(np.float64)
