"""Run Brax's training agents (`brax.training.agents.ppo` / `sac`) on our envs.

    from mjx_edp.envs import make, brax_adapter
    env = brax_adapter.BraxEnv(make("hopper", time_limit=False))
    make_policy, params, _ = brax_adapter.ppo_train(env, num_timesteps=..., episode_length=1000)

`BraxEnv` maps our `State` to `brax.envs.State` (our `mjx.Data` becomes `pipeline_state`).
`wrap_for_training` replaces Brax's `envs.training.wrap`: Brax's auto-reset copies one cached
first state into every new episode, ours draws a fresh random initial state each time, and it
keeps `info["truncation"]` (time limit) apart from termination as Brax's learners expect.

Brax 0.14.2's PPO/SAC call `jax.device_put_replicated`, which jax 0.10 removed;
`install_jax_compat()` restores it as a stacked `jax.device_put` before training.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs import base as brax_base
from brax.envs.wrappers import training as brax_training

from mjx_edp.envs.base import State


def install_jax_compat() -> None:
    """Provide `jax.device_put_replicated` (removed in jax 0.10) for Brax's agents."""
    if hasattr(jax, "device_put_replicated"):
        return

    def device_put_replicated(x, devices):
        # One stacked copy per device along a new leading axis, sharded across `devices`. The
        # mesh axis is named like Brax's pmap axis ("i"): under another name SAC's evaluator
        # fails with "mesh should be the same across the entire program".
        devices = list(devices)
        mesh = jax.sharding.Mesh(devices, ("i",))
        spec = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("i"))
        return jax.tree.map(
            lambda leaf: jax.device_put(jnp.stack([jnp.asarray(leaf)] * len(devices)), spec), x
        )

    jax.device_put_replicated = device_put_replicated


class BraxEnv(brax_base.Env):
    """A `brax.envs.Env` view of one of our envs (pass the env *without* a time limit: Brax's
    `EpisodeWrapper` adds its own)."""

    def __init__(self, env):
        self._env = env

    @property
    def env(self):
        return self._env

    def _to_brax(self, s: State) -> brax_base.State:
        return brax_base.State(
            pipeline_state=s.data,
            obs=s.obs,
            reward=s.reward,
            done=s.done,
            metrics=dict(s.metrics),
            info=dict(s.info),
        )

    def reset(self, rng: jax.Array) -> brax_base.State:
        return self._to_brax(self._env.reset(rng))

    def step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
        ours = State(
            data=state.pipeline_state,
            obs=state.obs,
            reward=state.reward,
            done=state.done,
            truncation=jnp.zeros_like(state.done),
            metrics=state.metrics,
            info=state.info,
        )
        out = self._env.step(ours, action)
        # Brax's wrappers add keys (steps, truncation, episode metrics) to info: keep them.
        return state.replace(
            pipeline_state=out.data,
            obs=out.obs,
            reward=out.reward,
            done=out.done,
            metrics={**state.metrics, **out.metrics},
            info={**state.info, **out.info},
        )

    @property
    def observation_size(self) -> int:
        return self._env.observation_size

    @property
    def action_size(self) -> int:
        return self._env.action_size

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def dt(self) -> float:
        return self._env.dt


class FreshAutoResetWrapper(brax_base.Wrapper):
    """Brax-API auto-reset that draws a fresh initial state (not a cached one) per new episode."""

    def reset(self, rng: jax.Array) -> brax_base.State:
        state = self.env.reset(rng)
        keys = jax.vmap(lambda k: jax.random.fold_in(k, 1))(rng) if rng.ndim > 1 else rng
        state.info["reset_rng"] = keys
        return state

    def step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
        if "steps" in state.info:
            steps = jnp.where(state.done, jnp.zeros_like(state.info["steps"]), state.info["steps"])
            state.info.update(steps=steps)
        state = state.replace(done=jnp.zeros_like(state.done))
        state = self.env.step(state, action)
        split = jax.vmap(jax.random.split) if state.info["reset_rng"].ndim > 1 else jax.random.split
        keys = split(state.info["reset_rng"])
        next_rng, reset_key = keys[..., 0, :], keys[..., 1, :]
        fresh = self.env.reset(reset_key)

        def where_done(new, old):
            done = state.done
            if done.shape:
                done = jnp.reshape(done, done.shape + (1,) * (old.ndim - done.ndim))
            return jnp.where(done, new, old)

        pipeline_state = jax.tree.map(where_done, fresh.pipeline_state, state.pipeline_state)
        obs = jax.tree.map(where_done, fresh.obs, state.obs)
        info = dict(state.info)
        for key in fresh.info:  # task info such as the ant-maze goal is redrawn too
            if key in ("steps", "truncation", "episode_done", "episode_metrics", "reset_rng"):
                continue
            info[key] = jax.tree.map(where_done, fresh.info[key], state.info[key])
        info["reset_rng"] = next_rng
        return state.replace(pipeline_state=pipeline_state, obs=obs, info=info)


def wrap_for_training(
    env, episode_length: int = 1000, action_repeat: int = 1, randomization_fn=None
):
    """Drop-in for `brax.envs.training.wrap` (pass as `wrap_env_fn=`)."""
    if randomization_fn is not None:
        raise ValueError("domain randomization is not supported by mjx_edp envs")
    env = brax_training.VmapWrapper(env)
    env = brax_training.EpisodeWrapper(env, episode_length, action_repeat)
    return FreshAutoResetWrapper(env)


def _train(module_train, env, **kwargs):
    install_jax_compat()
    kwargs.setdefault("wrap_env_fn", wrap_for_training)
    if not isinstance(env, BraxEnv):
        env = BraxEnv(env.unwrapped if hasattr(env, "unwrapped") else env)
    return module_train(environment=env, **kwargs)


def ppo_train(env, **kwargs):
    """`brax.training.agents.ppo.train.train` on our env, with fresh auto-resets."""
    from brax.training.agents.ppo import train as ppo

    return _train(ppo.train, env, **kwargs)


def sac_train(env, **kwargs):
    """`brax.training.agents.sac.train.train` on our env, with fresh auto-resets."""
    from brax.training.agents.sac import train as sac

    return _train(sac.train, env, **kwargs)


__all__ = [
    "BraxEnv",
    "FreshAutoResetWrapper",
    "install_jax_compat",
    "ppo_train",
    "sac_train",
    "wrap_for_training",
]
