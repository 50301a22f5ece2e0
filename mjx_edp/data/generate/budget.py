"""A wall-clock budget for Brax's training loops, which cannot be stopped from outside.

Brax saves its snapshot (SAC: orbax checkpoint; PPO: `policy_params_fn`) *before* it calls
`progress_fn`, so raising from `progress_fn` once the budget is spent ends training right after a
snapshot and loses nothing: the scripts then post-process the snapshots they have. That is what
lets a run fit a fixed-length GPU job (and say so in its provenance) instead of being killed with
nothing written.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any


class BudgetSpent(Exception):
    """Raised from a progress callback when the training time budget is used up."""

    def __init__(self, step: int, seconds: float):
        super().__init__(f"time budget spent at step {step} after {seconds:.0f} s")
        self.step = step
        self.seconds = seconds


def with_budget(
    progress: Callable[[int, Any], None], seconds: float | None
) -> Callable[[int, Any], None]:
    """`progress` that raises `BudgetSpent` after it has run, once `seconds` have passed since
    this call (None: no budget). Step 0 (Brax's evaluation before training) never stops."""
    t0 = time.time()

    def wrapped(step, metrics):
        progress(step, metrics)
        spent = time.time() - t0
        if seconds is not None and int(step) > 0 and spent > seconds:
            raise BudgetSpent(int(step), spent)

    return wrapped
