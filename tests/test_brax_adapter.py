"""Brax's training agents run on our envs through `envs.brax_adapter`."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_edp import envs
from mjx_edp.envs import brax_adapter


class _Toy:
    """Physics-free stand-in with our env API (the adapter does not look inside `data`)."""

    action_size = 2
    observation_size = 3
    dt = 0.1

    def reset(self, rng):
        rng, k = jax.random.split(rng)
        x = jax.random.normal(k, (3,))
        z = jnp.zeros(())
        return envs.State(
            data=x, obs=x, reward=z, done=z, truncation=z, metrics={"m": z}, info={"rng": rng}
        )

    def step(self, state, action):
        x = state.data + 0.1
        return state.replace(data=x, obs=x, reward=x.sum(), done=(x[0] > 10.0).astype(jnp.float32))


def test_training_wrap_fresh_resets_and_truncation():
    env = brax_adapter.wrap_for_training(brax_adapter.BraxEnv(_Toy()), episode_length=2)
    s = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(0), 4))
    step = jax.jit(env.step)
    first = np.asarray(s.obs)
    s = step(s, jnp.zeros((4, 2)))
    s = step(s, jnp.zeros((4, 2)))
    # Brax convention: done=1 at the time limit with info["truncation"]=1 (bootstrapped).
    assert np.all(np.asarray(s.done) == 1.0) and np.all(np.asarray(s.info["truncation"]) == 1.0)
    second = np.asarray(s.obs)  # auto-reset happened: fresh initial states, not the cached ones
    assert not np.allclose(first, second)
    s2 = step(step(s, jnp.zeros((4, 2))), jnp.zeros((4, 2)))
    assert not np.allclose(second, np.asarray(s2.obs))


def test_jax_compat_shim():
    brax_adapter.install_jax_compat()
    out = jax.device_put_replicated({"a": jnp.ones(3)}, jax.local_devices()[:1])
    assert out["a"].shape == (1, 3)


@pytest.mark.slow
def test_brax_ppo_trains_on_hopper():
    env = envs.make("hopper", time_limit=False)
    _, _, metrics = brax_adapter.ppo_train(
        env,
        num_timesteps=4096,
        episode_length=50,
        num_envs=16,
        batch_size=16,
        num_minibatches=2,
        unroll_length=8,
        num_updates_per_batch=1,
        num_evals=2,
        seed=0,
    )
    assert np.isfinite(metrics["eval/episode_reward"])
