"""Batched policy evaluation as one compiled program (SPEC §1.5-1.6; the Brax evaluator's shape).

`make_evaluator(env, act_fn, sampling, episodes)` returns a pure `evaluate(agent_state, key)`:
all `episodes` start from fresh random resets and roll out together, up to the env's full
episode length, in one `lax.while_loop` that stops once every episode has ended; an episode that
terminated, timed out or blew up is masked (its reward no longer counts, its state is frozen, the
policy sees zeros). The caller
`vmap`s it over seeds or over stacked checkpoints. Actions come from `act_fn(state, obs, key,
sampling)`: for EDP that is the DPM-Solver (15 NFE) with energy-based selection among
`sampling.num_candidates` samples (Alg. 2).

`policy_block`: the policy is applied to blocks of that many episodes in turn (`lax.map`) instead
of all at once. On CPU this keeps EAS's candidates x episodes rows in cache (25 episodes x 50
candidates: ~27% faster per step than 500 at once, measured); on accelerators leave it None.

NaN guard: a step whose observation or reward is not finite (a simulator blow-up) ends that
episode; its reward is dropped and it is counted in `blown_up`.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from mjx_edp.diffusion.samplers import SamplingConfig


def _select(mask: jax.Array, new, old):
    """Per-episode select over a batched pytree: `new` where `mask`, else `old`."""

    def pick(n, o):
        m = mask.reshape(mask.shape + (1,) * (n.ndim - mask.ndim))
        return jnp.where(m, n, o)

    return jax.tree.map(pick, new, old)


def _blocked(act_fn: Callable, sampling, episodes: int, block: int | None) -> Callable:
    if block is None or block >= episodes:
        return lambda state, obs, key: act_fn(state, obs, key, sampling)
    n_blocks = -(-episodes // block)
    pad = n_blocks * block - episodes

    def policy(state, obs, key):
        padded = jnp.concatenate([obs, jnp.zeros((pad,) + obs.shape[1:], obs.dtype)])
        blocks = padded.reshape((n_blocks, block) + obs.shape[1:])
        keys = jax.random.split(key, n_blocks)
        a = jax.lax.map(lambda x: act_fn(state, x[0], x[1], sampling), (blocks, keys))
        return a.reshape((n_blocks * block,) + a.shape[2:])[:episodes]

    return policy


def make_evaluator(
    env,
    act_fn: Callable,
    sampling: SamplingConfig | None,
    episodes: int,
    record_xy: bool = False,
    policy_block: int | None = None,
) -> Callable:
    """`evaluate(agent_state, key) -> dict` of per-episode arrays (see module doc)."""
    horizon = int(env.episode_length)
    reset = jax.vmap(env.reset)
    step = jax.vmap(env.step)
    policy = _blocked(act_fn, sampling, episodes, policy_block)

    def evaluate(agent_state, key: jax.Array) -> dict[str, jax.Array]:
        k_reset, k_act = jax.random.split(key)
        state = reset(jax.random.split(k_reset, episodes))
        zeros = jnp.zeros((episodes,), jnp.float32)
        xy0 = jnp.zeros((horizon, episodes, 2), jnp.float32) if record_xy else None
        alive0 = jnp.ones((episodes,), bool)
        carry0 = (jnp.zeros((), jnp.int32), state, zeros, alive0, zeros, ~alive0, xy0)

        def cond(carry):
            t, alive = carry[0], carry[3]
            return (t < horizon) & jnp.any(alive)

        def body(carry):
            t, s, ret, alive, length, blown, xy = carry
            obs = jnp.where(alive[:, None], s.obs, 0.0)
            a = policy(agent_state, obs, jax.random.fold_in(k_act, t))
            a = jnp.where(alive[:, None], jnp.clip(a, -1.0, 1.0), 0.0)
            ns = step(s, a)
            finite = jnp.isfinite(ns.obs).all(-1) & jnp.isfinite(ns.reward)
            ret = ret + jnp.where(alive & finite, ns.reward, 0.0)
            length = length + alive
            blown = blown | (alive & ~finite)
            ended = (ns.done > 0) | (ns.truncation > 0) | ~finite
            s = _select(alive & finite, ns, s)
            if record_xy:
                xy = xy.at[t].set(s.data.qpos[:, :2].astype(jnp.float32))
            return (t + 1, s, ret, alive & ~ended, length, blown, xy)

        # A while loop, not a fixed-length scan: it stops once every episode has ended, so
        # falling hoppers and ant-maze goal hits do not pay for the rest of the horizon.
        t, s, ret, alive, length, blown, xy = jax.lax.while_loop(cond, body, carry0)
        result = {"returns": ret, "lengths": length, "blown_up": blown}
        if "goal" in state.info:
            result["goal"] = state.info["goal"]
            result["success"] = ret > 0
        if record_xy:
            # Steps after the loop stopped repeat the final position (episodes are frozen).
            last = s.data.qpos[:, :2].astype(jnp.float32)
            xy = jnp.where((jnp.arange(horizon) < t)[:, None, None], xy, last[None])
            result["xy"] = jnp.swapaxes(xy, 0, 1)  # (episodes, T, 2)
        return result

    return evaluate
