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

Ant-maze: `flipped` marks the episodes in which the ant ever lay upside down (the env's
`upside_down` metric; it cannot right itself), the failure docs/notes/antmaze_umaze_diagnosis.md
found most often; `success` those that reached the goal.

Several devices: given a `mesh` (`parallel.make_mesh(policies, episodes)`), `over_policies`
vmaps and jits the evaluator with the policy axis split over the mesh's `seeds` axis, and the
episodes are split over its `episodes` axis: env resets and steps run per device under
`shard_map` (so MuJoCo C's `pure_callback`, `backend="c"`, is called by every device on its own
episodes; without it XLA would gather the batch to the first device for every step), policy
blocks are spread by sharding constraints. The rest is one global program (GSPMD) and random
draws do not depend on the split, so every episode's result is the same on 1 or N devices (to
float rounding). On one CPU host the devices' C physics calls take turns, each using all cores.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from mjx_edp import parallel
from mjx_edp.diffusion.samplers import SamplingConfig


def _select(mask: jax.Array, new, old):
    """Per-episode select over a batched pytree: `new` where `mask`, else `old`."""

    def pick(n, o):
        m = mask.reshape(mask.shape + (1,) * (n.ndim - mask.ndim))
        return jnp.where(m, n, o)

    return jax.tree.map(pick, new, old)


def _blocked(
    act_fn: Callable, sampling, episodes: int, block: int | None, shards: int = 1, constrain=None
) -> Callable:
    if block is None or block >= episodes:
        return lambda state, obs, key: act_fn(state, obs, key, sampling)
    n_blocks = -(-episodes // block)
    pad = n_blocks * block - episodes
    if n_blocks % shards:
        shards = 1  # blocks not divisible over the devices: one sequence (XLA may regather)

    def policy(state, obs, key):
        padded = jnp.concatenate([obs, jnp.zeros((pad,) + obs.shape[1:], obs.dtype)])
        blocks = padded.reshape((n_blocks, block) + obs.shape[1:])
        keys = jax.random.split(key, n_blocks)
        one = lambda x: act_fn(state, x[0], x[1], sampling)  # noqa: E731
        if shards == 1:
            a = jax.lax.map(one, (blocks, keys))
        else:
            # Split over the devices: each runs its own run of consecutive blocks in turn, with
            # the same keys per block as above, so the actions are the same.
            local = n_blocks // shards
            blocks = constrain(blocks.reshape((shards, local) + blocks.shape[1:]))
            keys = keys.reshape((shards, local) + keys.shape[1:])
            a = jax.vmap(lambda b, k: jax.lax.map(one, (b, k)))(blocks, keys)
        return a.reshape((n_blocks * block,) + a.shape[-1:])[:episodes]

    return policy


def make_evaluator(
    env,
    act_fn: Callable,
    sampling: SamplingConfig | None,
    episodes: int,
    record_xy: bool = False,
    policy_block: int | None = None,
    mesh: jax.sharding.Mesh | None = None,
) -> Callable:
    """`evaluate(agent_state, key) -> dict` of per-episode arrays (see module doc)."""
    horizon = int(env.episode_length)
    reset = jax.vmap(env.reset)
    step = jax.vmap(env.step)
    shards = 1 if mesh is None else mesh.shape.get(parallel.EPISODES, 1)
    if mesh is not None and mesh.devices.size > 1:
        split = parallel.sharded(mesh, parallel.EPISODES)
        constrain = lambda tree: jax.lax.with_sharding_constraint(tree, split)  # noqa: E731
        spec = split.spec  # under `over_policies`' vmap the policy axis gets `seeds`
        per_device = lambda f: jax.shard_map(  # noqa: E731
            f, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False
        )
        reset, step = per_device(reset), per_device(step)
    else:
        constrain = lambda tree: tree  # noqa: E731
    policy = _blocked(act_fn, sampling, episodes, policy_block, shards, constrain)

    def evaluate(agent_state, key: jax.Array) -> dict[str, jax.Array]:
        k_reset, k_act = jax.random.split(key)
        state = reset(jax.random.split(k_reset, episodes))
        zeros = jnp.zeros((episodes,), jnp.float32)
        xy0 = jnp.zeros((horizon, episodes, 2), jnp.float32) if record_xy else None
        alive0 = jnp.ones((episodes,), bool)
        flips = "upside_down" in state.metrics
        flip0 = state.metrics["upside_down"] > 0 if flips else None
        carry0 = (jnp.zeros((), jnp.int32), state, zeros, alive0, zeros, ~alive0, xy0, flip0)

        def cond(carry):
            t, alive = carry[0], carry[3]
            return (t < horizon) & jnp.any(alive)

        def body(carry):
            t, s, ret, alive, length, blown, xy, flip = carry
            obs = jnp.where(alive[:, None], s.obs, 0.0)
            a = policy(agent_state, obs, jax.random.fold_in(k_act, t))
            a = jnp.where(alive[:, None], jnp.clip(a, -1.0, 1.0), 0.0)
            ns = step(s, a)
            finite = jnp.isfinite(ns.obs).all(-1) & jnp.isfinite(ns.reward)
            ret = ret + jnp.where(alive & finite, ns.reward, 0.0)
            length = length + alive
            blown = blown | (alive & ~finite)
            ended = (ns.done > 0) | (ns.truncation > 0) | ~finite
            if flips:
                flip = flip | (alive & finite & (ns.metrics["upside_down"] > 0))
            s = _select(alive & finite, ns, s)
            if record_xy:
                xy = xy.at[t].set(s.data.qpos[:, :2].astype(jnp.float32))
            return (t + 1, s, ret, alive & ~ended, length, blown, xy, flip)

        # A while loop, not a fixed-length scan: it stops once every episode has ended, so
        # falling hoppers and ant-maze goal hits do not pay for the rest of the horizon.
        t, s, ret, alive, length, blown, xy, flip = jax.lax.while_loop(cond, body, carry0)
        result = {"returns": ret, "lengths": length, "blown_up": blown}
        if "goal" in state.info:
            result["goal"] = state.info["goal"]
            result["success"] = ret > 0
        if flips:
            result["flipped"] = flip
        if record_xy:
            # Steps after the loop stopped repeat the final position (episodes are frozen).
            last = s.data.qpos[:, :2].astype(jnp.float32)
            xy = jnp.where((jnp.arange(horizon) < t)[:, None, None], xy, last[None])
            result["xy"] = jnp.swapaxes(xy, 0, 1)  # (episodes, T, 2)
        return result

    return evaluate


def over_policies(evaluate: Callable, mesh: jax.sharding.Mesh | None = None) -> Callable:
    """`jit(vmap(evaluate))` over a leading policy axis of (agent states, keys). With a mesh the
    policy axis is split over its `seeds` axis (the arguments must lie so: `parallel.shard(x,
    mesh, parallel.SEEDS)`) and the results come back whole on every device."""
    if mesh is None:
        return jax.jit(jax.vmap(evaluate))
    by_policy = parallel.sharded(mesh, parallel.SEEDS)
    return jax.jit(
        jax.vmap(evaluate, spmd_axis_name=parallel.SEEDS),
        in_shardings=(by_policy, by_policy),
        out_shardings=parallel.replicated(mesh),
    )
