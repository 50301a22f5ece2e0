"""Batched policy evaluation as one compiled program (the Brax evaluator's shape).

`make_evaluator(env, act_fn, sampling, episodes)` returns a pure `evaluate(agent_state, key)`:
all `episodes` start from fresh random resets and roll out together, up to the env's full
episode length, in `lax.while_loop`s that stop once every episode has ended; an episode that
terminated, timed out or blew up is masked (its reward no longer counts, its state is frozen, the
policy sees zeros). The caller
`vmap`s it over seeds or over stacked checkpoints. Actions come from `act_fn(state, obs, key,
sampling)`: for EDP that is the DPM-Solver (15 NFE) with energy-based selection among
`sampling.num_candidates` samples (Alg. 2).

`policy_block`: the policy is applied to blocks of that many episodes in turn (`lax.map`) instead
of all at once. On CPU this keeps EAS's candidates x episodes rows in cache (25 episodes x 50
candidates: ~27% faster per step than 500 at once, measured); on accelerators leave it None.

Compaction (with policy blocks, on one device): the rollout runs in stages of shrinking batches
(e.g. 100 -> 50 -> 25 episodes in whole blocks, then 13 -> 7 within one); once no more episodes
are alive than the next stage holds, the live ones are gathered into it and the ended ones are
set aside. On CPU the policy's cost is linear in the batch, and a batch of mostly ended episodes
was paying for the longest one (a hopper at 100k steps: mean length 204 of a 1000-step loop).
Every episode draws its own random stream (`fold_in(episode key, t)`, vmapped per episode), so
which batch it runs in does not change its actions: with or without compaction, and on 1 or N
devices, the same episodes. `sampling.episode_noise` passes the episode key itself at every
step instead: the policy's noise is drawn once per episode.

NaN guard: a step whose observation or reward is not finite (a simulator blow-up) ends that
episode; its reward is dropped and it is counted in `blown_up`.

Ant-maze: `flipped` marks the episodes in which the ant ever lay upside down (the env's
`upside_down` metric; it cannot right itself), the failure docs/findings.md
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


def _per_episode(act_fn: Callable, sampling) -> Callable:
    """`policy(state, obs, keys)`: `act_fn` on each observation with its own key, batched by
    vmap, so that an episode's actions do not depend on the batch it is in."""

    def policy(state, obs, keys):
        one = lambda o, k: act_fn(state, o[None], k, sampling)[0]  # noqa: E731
        return jax.vmap(one)(obs, keys)

    return policy


def _blocked(policy: Callable, n: int, block: int | None, shards: int = 1, constrain=None):
    """`policy` over `n` episodes applied `block` episodes at a time (`lax.map`)."""
    if block is None or block >= n:
        return policy
    n_blocks = -(-n // block)
    pad = n_blocks * block - n
    if n_blocks % shards:
        shards = 1  # blocks not divisible over the devices: one sequence (XLA may regather)

    def blocked(state, obs, keys):
        def split(x):
            x = jnp.concatenate([x, jnp.repeat(x[:1], pad, 0)])  # padding rows: discarded
            return x.reshape((n_blocks, block) + x.shape[1:])

        blocks = (split(obs), split(keys))
        one = lambda b: policy(state, *b)  # noqa: E731
        if shards == 1:
            a = jax.lax.map(one, blocks)
        else:
            # Split over the devices: each runs its own run of consecutive blocks in turn.
            local = n_blocks // shards
            blocks = jax.tree.map(lambda x: x.reshape((shards, local) + x.shape[1:]), blocks)
            blocks = (constrain(blocks[0]), blocks[1])
            a = jax.vmap(lambda b: jax.lax.map(one, b))(blocks)
        return a.reshape((n_blocks * block,) + a.shape[-1:])[:n]

    return blocked


def stage_sizes(episodes: int, block: int | None, smallest: int | None = None) -> list[int]:
    """Batch sizes of the compacted rollout: halving, in whole blocks, down to one block; then
    halving within a block while a stage keeps at least `smallest` episodes (default a quarter
    block, at least 2: the last few long episodes run in a batch their size, not in a block of
    25)."""
    sizes = [episodes]
    if block is None or block >= episodes:
        return sizes
    while sizes[-1] > block:
        nxt = max(block, -(-sizes[-1] // (2 * block)) * block)
        if nxt >= sizes[-1]:
            break
        sizes.append(nxt)
    smallest = max(2, block // 4) if smallest is None else smallest
    while sizes[-1] > 1 and -(-sizes[-1] // 2) >= smallest:
        sizes.append(-(-sizes[-1] // 2))
    return sizes


def make_evaluator(
    env,
    act_fn: Callable,
    sampling: SamplingConfig | None,
    episodes: int,
    record_xy: bool = False,
    policy_block: int | None = None,
    mesh: jax.sharding.Mesh | None = None,
    compact: bool = True,
    stages: list[int] | None = None,
) -> Callable:
    """`evaluate(agent_state, key) -> dict` of per-episode arrays (see module doc). `stages`
    overrides the compacted batch sizes (`stage_sizes`'; the first must be `episodes`)."""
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
    compact = compact and shards == 1  # gathering episodes across devices: not done
    sizes = (stages or stage_sizes(episodes, policy_block)) if compact else [episodes]
    if sizes[0] != episodes or any(b >= a for a, b in zip(sizes[:-1], sizes[1:], strict=True)):
        raise ValueError(f"stages {sizes}: must start at {episodes} episodes and shrink")
    per_episode = _per_episode(act_fn, sampling)
    frozen = bool(sampling is not None and sampling.episode_noise)  # one key per episode
    policies = {n: _blocked(per_episode, n, policy_block, shards, constrain) for n in sizes}

    def evaluate(agent_state, key: jax.Array) -> dict[str, jax.Array]:
        k_reset, k_act = jax.random.split(key)
        state = reset(jax.random.split(k_reset, episodes))
        flips = "upside_down" in state.metrics
        zeros = jnp.zeros((episodes,), jnp.float32)
        alive0 = jnp.ones((episodes,), bool)
        # One batch of episodes: (env state, return, alive, length, blown up, flipped, episode id,
        # episode key); ended episodes are frozen in it (their reward no longer counts).
        batch = (
            state,
            zeros,
            alive0,
            zeros,
            ~alive0,
            state.metrics["upside_down"] > 0 if flips else ~alive0,
            jnp.arange(episodes),
            jax.random.split(k_act, episodes),
        )
        xy = jnp.zeros((horizon, episodes, 2), jnp.float32) if record_xy else None
        out = {"returns": zeros, "lengths": zeros, "blown_up": ~alive0, "flipped": ~alive0}
        last = jnp.zeros((episodes, 2), jnp.float32)
        t = jnp.zeros((), jnp.int32)

        def body_for(policy):
            def body(carry):
                t, (s, ret, alive, length, blown, flip, idx, keys), xy = carry
                obs = jnp.where(alive[:, None], s.obs, 0.0)
                step_keys = keys if frozen else jax.vmap(jax.random.fold_in, (0, None))(keys, t)
                a = policy(agent_state, obs, step_keys)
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
                    xy = xy.at[t, idx].set(s.data.qpos[:, :2].astype(jnp.float32))
                batch = (s, ret, alive & ~ended, length, blown, flip, idx, keys)
                return t + 1, batch, xy

            return body

        for i, n in enumerate(sizes):
            # Run this stage while more episodes are alive than the next, smaller one holds (the
            # last: while any is). A while loop, not a fixed-length scan: falling hoppers and
            # ant-maze goal hits do not pay for the rest of the horizon.
            room = sizes[i + 1] if i + 1 < len(sizes) else 0
            cond = lambda c, room=room: (c[0] < horizon) & (c[1][2].sum() > room)  # noqa: E731
            t, batch, xy = jax.lax.while_loop(cond, body_for(policies[n]), (t, batch, xy))
            s, ret, alive, length, blown, flip, idx, keys = batch
            done = {"returns": ret, "lengths": length, "blown_up": blown, "flipped": flip}
            out = jax.tree.map(lambda o, v, idx=idx: o.at[idx].set(v), out, done)
            if record_xy:
                last = last.at[idx].set(s.data.qpos[:, :2].astype(jnp.float32))
            if room:
                keep = jnp.argsort(~alive, stable=True)[:room]  # the live ones first
                batch = jax.tree.map(lambda x, keep=keep: x[keep], batch)

        result = {k: out[k] for k in ("returns", "lengths", "blown_up")}
        if "goal" in state.info:
            result["goal"] = state.info["goal"]
            result["success"] = result["returns"] > 0
        if flips:
            result["flipped"] = out["flipped"]
        if record_xy:
            # Steps after an episode ended repeat its final position (ended episodes are frozen).
            ended_by = jnp.minimum(out["lengths"].astype(jnp.int32), t)
            after = jnp.arange(horizon)[:, None] >= ended_by[None, :]
            xy = jnp.where(after[:, :, None], last[None], xy)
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
