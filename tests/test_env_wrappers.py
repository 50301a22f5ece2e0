"""Wrappers on a physics-free toy env (fast), plus registry errors."""

import jax
import jax.numpy as jnp
import pytest

from mjx_edp import envs
from mjx_edp.envs.base import State
from mjx_edp.envs.wrappers import AutoResetWrapper, EpisodeWrapper, VmapWrapper


class ToyEnv:
    """x' = x + a; terminates when x > 3; random initial x in [0, 1)."""

    episode_length = 1000
    action_size = 1

    def reset(self, rng):
        rng, k = jax.random.split(rng)
        x = jax.random.uniform(k, (1,))
        z = jnp.zeros(())
        return State(
            data=x,
            obs=x,
            reward=z,
            done=z,
            truncation=z,
            info={"rng": rng, "steps": jnp.zeros((), jnp.int32)},
        )

    def step(self, state, action):
        x = state.data + action
        return state.replace(data=x, obs=x, reward=x[0], done=(x[0] > 3).astype(jnp.float32))

    @property
    def unwrapped(self):
        return self


def test_truncation_is_not_termination():
    env = EpisodeWrapper(ToyEnv(), episode_length=4)
    s = env.reset(jax.random.PRNGKey(0))
    flags = []
    for _ in range(4):
        s = env.step(s, jnp.zeros(1))
        flags.append((float(s.done), float(s.truncation)))
    assert flags == [(0.0, 0.0)] * 3 + [(0.0, 1.0)]


def test_termination_on_last_step_is_not_truncation():
    env = EpisodeWrapper(ToyEnv(), episode_length=2)
    s = env.reset(jax.random.PRNGKey(0))
    s = env.step(s, jnp.ones(1))
    s = env.step(s, jnp.full((1,), 5.0))
    assert float(s.done) == 1.0 and float(s.truncation) == 0.0


def test_auto_reset_draws_fresh_states_and_keeps_final_obs():
    env = AutoResetWrapper(EpisodeWrapper(ToyEnv(), episode_length=1))
    step = jax.jit(env.step)
    s = env.reset(jax.random.PRNGKey(0))
    starts, finals = [], []
    for _ in range(5):
        before = s.obs
        s = step(s, jnp.full((1,), 0.5))
        assert float(s.truncation) == 1.0
        # the observation that ended the episode is kept, the state is a new episode's first
        assert jnp.allclose(s.info["final_obs"], before + 0.5)
        assert int(s.info["steps"]) == 0
        starts.append(float(s.obs[0]))
        finals.append(float(s.info["final_obs"][0]))
    assert len(set(starts)) == 5, "auto-reset returned a cached initial state"
    assert all(0.0 <= x < 1.0 for x in starts)


def test_auto_reset_under_vmap():
    env = VmapWrapper(AutoResetWrapper(EpisodeWrapper(ToyEnv(), episode_length=3)))
    s = env.reset(jax.random.split(jax.random.PRNGKey(1), 8))
    for _ in range(3):
        s = jax.jit(env.step)(s, jnp.ones((8, 1)) * 0.1)
    assert s.truncation.shape == (8,) and bool(jnp.all(s.truncation == 1.0))
    assert len(set(s.obs[:, 0].tolist())) == 8


def test_unknown_env_and_options_list_valid_choices():
    with pytest.raises(ValueError, match="valid: .*hopper.*ant_maze"):
        envs.make("hoper")
    with pytest.raises(ValueError, match="valid options: .*solver_iterations"):
        envs.make("hopper", solver_iteration=3)
    with pytest.raises(ValueError, match="valid: .*umaze.*large"):
        envs.make("ant_maze", maze="huge")
    with pytest.raises(ValueError, match="valid: .*eval.*play.*diverse"):
        envs.make("ant_maze", goal_mode="random")
    with pytest.raises(ValueError, match="valid: .*faithful.*fast"):
        envs.make("hopper", preset="turbo")


def test_terminate_when_unhealthy_off_runs_to_the_limit():
    """Gymnasium's option: a falling hopper is not done, and earns no healthy reward once down."""
    on = envs.make("hopper", backend="c", episode_length=200)
    off = envs.make("hopper", backend="c", episode_length=200, terminate_when_unhealthy=False)
    falls = jnp.ones(3)  # full torque: the hopper is down well within 100 steps

    def run(env):
        step = jax.jit(env.step)
        s, dones, rewards = jax.jit(env.reset)(jax.random.PRNGKey(0)), [], []
        for _ in range(100):
            s = step(s, falls)
            dones.append(float(s.done))
            rewards.append(float(s.reward - s.metrics["reward_forward"] - s.metrics["reward_ctrl"]))
        return dones, rewards

    d_on, _ = run(on)
    d_off, healthy = run(off)
    first = d_on.index(1.0)  # the default env terminates at the fall
    assert not any(d_off)  # the other never does
    assert healthy[:first] == pytest.approx([1.0] * first)  # healthy bonus while up
    assert healthy[first] == pytest.approx(0.0, abs=1e-6)  # and none once unhealthy
