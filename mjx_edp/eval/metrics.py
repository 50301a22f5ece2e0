"""Scores from evaluation returns (the metrics of Table 5): D4RL normalized score, OMS ("best":
the maximum over a run's evaluations) and RAT ("average": the mean of its last 10 evaluations),
per seed and then mean ± std over seeds."""

from __future__ import annotations

import numpy as np

from mjx_edp.data.scores import normalized_score

RAT_WINDOW = 10  # the last 10 evaluations (the last 100k steps at the paper's cadence)


def episode_scores(env: str, returns) -> np.ndarray:
    """Normalized score (x100) of every episode; any leading axes (seeds, episodes) kept."""
    return normalized_score(env, np.asarray(returns, np.float64))


def oms(history: np.ndarray) -> np.ndarray:
    """history: (evaluations, seeds) per-seed mean scores -> per-seed best."""
    return np.asarray(history, np.float64).max(0)


def rat(history: np.ndarray, window: int = RAT_WINDOW) -> np.ndarray:
    """Per-seed mean of the last `window` evaluations."""
    return np.asarray(history, np.float64)[-window:].mean(0)


def summarize(env: str, result: dict) -> dict[str, float | np.ndarray]:
    """One evaluation of `seeds` policies: result arrays of shape (seeds, episodes)."""
    scores = episode_scores(env, result["returns"])  # (seeds, episodes)
    per_seed = scores.mean(-1)
    out = {
        "normalized_score": float(scores.mean()),
        "normalized_score_std": float(scores.std()),  # over all episodes (of all seeds)
        "normalized_score_seed_std": float(per_seed.std()),  # over seed means
        "return": float(np.mean(result["returns"])),
        "episode_length": float(np.mean(result["lengths"])),
        "blown_up": int(np.sum(result["blown_up"])),
        "episodes": int(scores.size),
        "per_seed": per_seed,
    }
    if "success" in result:
        out["success_rate"] = float(np.mean(result["success"]))
    if "flipped" in result:
        out["flipped_rate"] = float(np.mean(result["flipped"]))
        out["flipped_per_seed"] = np.asarray(result["flipped"], np.float64).mean(-1)
    return out
