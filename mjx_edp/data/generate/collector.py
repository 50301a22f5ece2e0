"""A jitted, vmapped data collector: B envs rolled in one `lax.scan` per chunk.

    data = collect(env, policy_fn, params, n_transitions=10_000, num_envs=64, seed=0)

`env` is what `mjx_edp.envs.make` returns (its `EpisodeWrapper` sets the time limit); the
collector adds a fresh auto-reset. `policy_fn(params, inputs, key) -> action` acts on one lane;
`inputs` is `observe(state)` (default: `state.obs`; ant-maze passes the goal too).

Recorded per step, D4RL's keys: `observations`, `actions`, `rewards`, `terminals`, `timeouts`,
`next_observations`, `infos/qpos`, `infos/qvel` (the state *before* the step), and `infos/goal`
when the state carries a goal. (As in D4RL, (qpos, qvel) is not all of the simulator state: the
contact solver's warm start is not stored, so re-simulating a step from them is exact for hopper
but can differ slightly after contacts in walker2d / halfcheetah.) Episode rules:
- `timeouts[t]` is set at the `episode_length`-th step of an episode and wins over `terminals`
  (D4RL's collectors set terminal = done and not timeout);
- `terminals[t]` only where the MDP truly terminated;
- `next_observations[t]` is the true next observation, also at episode ends (the auto-reset
  keeps the episode-ending one in `info["final_obs"]`).

Layout: each lane's steps form whole episodes in order; lanes are concatenated (lane 0's
complete episodes, then lane 1's, ...), so row i+1 continues row i's episode unless row i ends
one. A lane's unfinished last episode is left out, except that the output is cut at exactly
`n_transitions` rows, which can leave the final episode unfinished: the same "unfinished tail"
as D4RL's own files, which the reader (`scores.split_episodes`) does not count as an episode and
`qlearning_transitions` keeps as ordinary rows (their next observations are stored). Chunks are
scanned until the complete episodes cover `n_transitions` rows. The output is a deterministic
function of (env, policy, params, n_transitions, num_envs, seed); `chunk_steps` only sets how
often the progress bar moves (one compiled chunk program is reused).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjx_edp.envs.wrappers import AutoResetWrapper

PolicyFn = Callable[[Any, Any, jax.Array], jax.Array]


def default_observe(state) -> jax.Array:
    return state.obs


def episode_limit(env) -> int:
    return int(env.episode_length)


class Collector:
    """Compiled reset + chunk programs for one (env, policy_fn, observe, num_envs, chunk_steps).

    Build once and reuse (tests share one): `run(params, n_transitions, seed)`.
    """

    def __init__(
        self,
        env,
        policy_fn: PolicyFn,
        *,
        num_envs: int = 64,
        chunk_steps: int = 1000,
        observe: Callable[[Any], Any] = default_observe,
    ):
        self.env = AutoResetWrapper(env)
        self.limit = episode_limit(env)
        self.num_envs = int(num_envs)
        self.chunk_steps = int(chunk_steps)
        self.has_goal = "goal" in jax.eval_shape(env.reset, jax.random.PRNGKey(0)).info
        wrapped = self.env
        has_goal, limit = self.has_goal, self.limit

        def lane_step(params, carry, _):
            state, t, key = carry
            key, k_act = jax.random.split(key)
            action = policy_fn(params, observe(state), k_act)
            action = jnp.clip(action, -1.0, 1.0)
            record = {
                "observations": state.obs,
                "actions": action,
                "infos/qpos": state.data.qpos,
                "infos/qvel": state.data.qvel,
            }
            if has_goal:
                record["infos/goal"] = state.info["goal"]
            nxt = wrapped.step(state, action)
            t = t + 1
            timeout = t >= limit
            terminal = (nxt.done > 0) & ~timeout
            ended = (nxt.done > 0) | (nxt.truncation > 0) | timeout
            record.update(
                rewards=nxt.reward,
                terminals=terminal,
                timeouts=timeout,
                next_observations=nxt.info["final_obs"],
            )
            # An episode ended by our own count but not by the env would not have been reset.
            record["_consistent"] = ended == ((nxt.done > 0) | (nxt.truncation > 0))
            t = jnp.where(ended, 0, t)
            return (nxt, t, key), record

        def chunk(params, carry):
            def body(c, x):
                return jax.vmap(lambda cc: lane_step(params, cc, x))(c)

            return jax.lax.scan(lambda c, x: body(c, x), carry, None, length=self.chunk_steps)

        def reset(seed_key):
            k_env, k_pol = jax.random.split(seed_key)
            state = jax.vmap(wrapped.reset)(jax.random.split(k_env, self.num_envs))
            t = jnp.zeros(self.num_envs, jnp.int32)
            return state, t, jax.random.split(k_pol, self.num_envs)

        self._reset = jax.jit(reset)
        self._chunk = jax.jit(chunk)

    def run(
        self,
        params,
        n_transitions: int,
        seed: int = 0,
        *,
        progress: bool = True,
        desc: str = "collect",
    ) -> dict[str, np.ndarray]:
        """Roll until the complete episodes hold `n_transitions` rows; return exactly that many."""
        from tqdm.auto import tqdm

        n = int(n_transitions)
        carry = self._reset(jax.random.PRNGKey(seed))
        chunks: list[dict[str, np.ndarray]] = []
        complete = np.zeros(self.num_envs, np.int64)  # rows of finished episodes per lane
        steps = 0
        bar = tqdm(total=n, desc=desc, unit="step", disable=not progress, leave=False)
        t0 = time.perf_counter()
        while complete.sum() < n:
            carry, rec = self._chunk(params, carry)
            rec = jax.device_get(rec)
            if not np.all(rec.pop("_consistent")):
                raise RuntimeError(
                    "the env ended an episode at a step the collector did not expect (or did "
                    "not end one at its time limit): episode_length disagrees with the env's"
                )
            chunks.append(rec)
            ends = rec["terminals"] | rec["timeouts"]  # (T, B)
            for lane in np.flatnonzero(ends.any(axis=0)):
                complete[lane] = steps + int(np.flatnonzero(ends[:, lane])[-1]) + 1
            steps += self.chunk_steps
            bar.update(min(int(complete.sum()), n) - bar.n)
        bar.close()
        self.last_seconds = time.perf_counter() - t0
        self.last_env_steps = steps * self.num_envs
        return _flatten(chunks, complete, n)


def _flatten(chunks, complete: np.ndarray, n: int) -> dict[str, np.ndarray]:
    """(T, B, ...) chunks -> lane-major, episode-contiguous rows, cut at `n`."""
    out = {}
    for key in chunks[0]:
        arr = np.concatenate([c[key] for c in chunks], axis=0)  # (T, B, ...)
        lanes = [arr[: complete[b], b] for b in range(arr.shape[1])]
        out[key] = np.concatenate(lanes, axis=0)[:n]
    for key in ("terminals", "timeouts"):
        out[key] = out[key].astype(bool)
    out["rewards"] = out["rewards"].astype(np.float32)
    return out


def collect(
    env,
    policy_fn: PolicyFn,
    params,
    n_transitions: int,
    *,
    num_envs: int = 64,
    seed: int = 0,
    chunk_steps: int = 1000,
    observe: Callable[[Any], Any] = default_observe,
    progress: bool = True,
) -> dict[str, np.ndarray]:
    """One-shot `Collector(...).run(...)` (module doc)."""
    collector = Collector(
        env, policy_fn, num_envs=num_envs, chunk_steps=chunk_steps, observe=observe
    )
    return collector.run(params, n_transitions, seed, progress=progress)


def uniform_policy(act_dim: int) -> PolicyFn:
    """D4RL's `random` datasets: actions ~ U[-1, 1]^act_dim, independent of the state."""

    def policy(params, inputs, key):
        del params, inputs
        return jax.random.uniform(key, (act_dim,), minval=-1.0, maxval=1.0)

    return policy


def episode_returns(data: dict[str, np.ndarray]) -> np.ndarray:
    """Returns of the complete episodes (episodes end at terminals or timeouts)."""
    from mjx_edp.data import scores

    ends = data["terminals"] | data["timeouts"]
    returns, _, _ = scores.episode_returns(data["rewards"], ends)
    return returns
