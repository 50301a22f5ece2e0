"""Wrappers over the `MjxEnv` API: the episode time limit and a *fresh* auto-reset.

`EpisodeWrapper` counts steps and sets `truncation` when the time limit is hit (and the MDP did
not also terminate on that step): a timeout is never a terminal. `AutoResetWrapper` starts a new
episode with a freshly drawn random initial state (Brax's returns a cached first state, which
would make every "new" episode identical); the observation that ended the episode is kept in
`info["final_obs"]` so collectors can record the true next observation of the last transition.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_edp.envs.base import State


class Wrapper:
    def __init__(self, env):
        self.env = env

    def reset(self, rng: jax.Array) -> State:
        return self.env.reset(rng)

    def reset_to(self, *args, **kwargs) -> State:
        return self.env.reset_to(*args, **kwargs)

    def step(self, state: State, action: jax.Array) -> State:
        return self.env.step(state, action)

    @property
    def unwrapped(self):
        return self.env.unwrapped

    def __getattr__(self, name):
        if name == "env":  # not yet set: avoid infinite recursion during unpickling
            raise AttributeError(name)
        return getattr(self.env, name)


class EpisodeWrapper(Wrapper):
    """Time limit -> `truncation`. `info["steps"]` counts steps in the current episode."""

    def __init__(self, env, episode_length: int | None = None):
        super().__init__(env)
        self._limit = int(episode_length if episode_length is not None else env.episode_length)

    @property
    def episode_length(self) -> int:
        return self._limit

    def _start(self, state: State) -> State:
        info = dict(state.info, steps=jnp.zeros((), jnp.int32))
        return state.replace(info=info, truncation=jnp.zeros_like(state.reward))

    def reset(self, rng):
        return self._start(self.env.reset(rng))

    def reset_to(self, *args, **kwargs):
        return self._start(self.env.reset_to(*args, **kwargs))

    def step(self, state, action):
        state = self.env.step(state, action)
        steps = state.info["steps"] + 1
        truncation = jnp.where((steps >= self._limit) & (state.done == 0), 1.0, 0.0)
        return state.replace(
            truncation=truncation.astype(jnp.float32), info=dict(state.info, steps=steps)
        )


class AutoResetWrapper(Wrapper):
    """After a step that ends the episode (done or truncation), continue from a fresh reset.

    The returned state's reward/done/truncation describe the step just taken; its obs/data are
    the new episode's first. `info["final_obs"]` holds the observation that ended the episode
    (equal to `obs` on steps that did not end one).
    """

    def reset(self, rng):
        state = self.env.reset(rng)
        return state.replace(info=dict(state.info, final_obs=state.obs))

    def step(self, state, action):
        state = self.env.step(state, action)
        ended = (state.done > 0) | (state.truncation > 0)
        rng, key = jax.random.split(state.info["rng"])
        fresh = self.env.reset(key)

        def pick(new, old):
            return jnp.where(ended, new, old)

        data = jax.tree.map(pick, fresh.data, state.data)
        obs = pick(fresh.obs, state.obs)
        info = dict(state.info)
        for k, v in fresh.info.items():
            if k != "rng":
                info[k] = jax.tree.map(pick, v, state.info[k])
        info["rng"] = rng
        info["final_obs"] = state.obs
        return state.replace(data=data, obs=obs, info=info)


class VmapWrapper(Wrapper):
    """Batched env: `reset(keys)` with keys of shape (B, 2), `step` over a batch of states."""

    def reset(self, rng):
        return jax.vmap(self.env.reset)(rng)

    def reset_to(self, qpos, qvel, rng=None, **kwargs):
        return jax.vmap(lambda q, v, k: self.env.reset_to(q, v, k, **kwargs))(qpos, qvel, rng)

    def step(self, state, action):
        return jax.vmap(self.env.step)(state, action)
