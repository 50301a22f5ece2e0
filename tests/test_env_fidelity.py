"""MJX vs MuJoCo C (Gymnasium's v4 envs, same MJCF files) from the same states and actions.

Tolerances measured on CPU (mujoco 4.0.1 / mujoco-mjx 3.17, float32 MJX vs float64 C), with our
default solver cap (Newton, 4 iterations, 8 line-search steps): hopper qpos within 1.8e-6 and
walker2d within 2.1e-5 over 50 random-action steps; we assert 1e-4. `backend="c"` (MuJoCo C
through a host callback, state rounded to float32 between steps): 6.4e-7 / 2.8e-6. halfcheetah is chaotic
(contacts) after ~25 steps, so it is judged on one step and on mean episode return.
"""

import warnings

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_edp import envs

warnings.filterwarnings("ignore")

QPOS_TOL = 1e-4
STEPS = 50


def _gym(name):
    return gym.make(name).unwrapped


CASES = [
    ("hopper", "Hopper-v4", "mjx"),
    ("hopper", "Hopper-v4", "c"),
    ("walker2d", "Walker2d-v4", "c"),
    # walker2d on MJX: 50 s of compile on 2 cores, so `pytest -m slow`
    pytest.param("walker2d", "Walker2d-v4", "mjx", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("name,gym_name,backend", CASES)
def test_locomotion_matches_mujoco_c(name, gym_name, backend):
    env = envs.make(name, backend=backend)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    genv = _gym(gym_name)
    rng = np.random.default_rng(0)
    worst = 0.0
    for episode in range(3):
        s = reset(jax.random.PRNGKey(episode))
        genv.reset(seed=episode)
        genv.set_state(np.asarray(s.data.qpos, np.float64), np.asarray(s.data.qvel, np.float64))
        np.testing.assert_allclose(s.obs, genv._get_obs(), atol=1e-6)
        for t in range(STEPS):
            a = rng.uniform(-1, 1, env.action_size).astype(np.float32)
            s = step(s, jnp.asarray(a))
            obs, reward, terminated, _, _ = genv.step(a.astype(np.float64))
            err = float(np.abs(np.asarray(s.data.qpos) - genv.data.qpos).max())
            worst = max(worst, err)
            assert err < QPOS_TOL, f"{name} ep {episode} step {t}: qpos error {err:.2e}"
            np.testing.assert_allclose(s.obs, obs, atol=10 * QPOS_TOL / env.dt)
            assert abs(float(s.reward) - reward) < 1e-2 * max(1.0, abs(reward)), (
                t,
                float(s.reward),
                reward,
            )
            assert bool(s.done) == terminated, f"{name} ep {episode} step {t}: termination differs"
    print(f"{name} [{backend}]: worst qpos error over {STEPS} steps x 3 episodes = {worst:.2e}")


def test_halfcheetah_one_step_and_mean_return():
    env = envs.make("halfcheetah")
    genv = _gym("HalfCheetah-v4")
    n_episodes, horizon = 16, 200
    t = np.arange(horizon)[:, None] * env.dt
    # A fixed open-loop gait: phase-shifted sinusoids on the six joints.
    actions = np.sin(2 * np.pi * 1.5 * t + np.linspace(0, np.pi, 6)[None]).astype(np.float32)

    def rollout(key):
        s = env.reset(key)

        def body(s, a):
            s = env.step(s, a)
            return s, (s.reward, s.data.qpos)

        s0 = s
        _, (rewards, qpos) = jax.lax.scan(body, s, jnp.asarray(actions))
        return s0.data.qpos, s0.data.qvel, rewards, qpos

    keys = jax.random.split(jax.random.PRNGKey(0), n_episodes)
    q0, v0, rewards, qpos = jax.jit(jax.vmap(rollout))(keys)
    ours, ref = [], []
    for i in range(n_episodes):
        genv.reset(seed=i)
        genv.set_state(np.asarray(q0[i], np.float64), np.asarray(v0[i], np.float64))
        total = 0.0
        for k in range(horizon):
            _, r, _, _, _ = genv.step(actions[k].astype(np.float64))
            if k == 0:  # one step: tight agreement before contacts make the system chaotic
                np.testing.assert_allclose(qpos[i, 0], genv.data.qpos, atol=1e-5)
                np.testing.assert_allclose(rewards[i, 0], r, atol=1e-3)
            total += r
        ours.append(float(rewards[i].sum()))
        ref.append(total)
    ours, ref = np.mean(ours), np.mean(ref)
    print(
        f"halfcheetah mean return over {n_episodes} x {horizon} steps: MJX {ours:.2f}, C {ref:.2f}"
    )
    assert abs(ours - ref) < 0.05 * abs(ref) + 5.0


def test_total_mass_applied_after_compile_gives_the_same_model():
    from mjx_edp.envs import assets

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reference = assets.load_spec("half_cheetah.xml").compile()  # the deprecated path
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # compile_spec must not use the deprecated attribute
        model = assets.compile_spec(assets.load_spec("half_cheetah.xml"))
    assert np.isclose(model.body_mass.sum(), 14.0)
    fields = [f for f in dir(reference) if isinstance(getattr(reference, f, None), np.ndarray)]
    assert "body_inertia" in fields and "dof_invweight0" in fields
    differ = [f for f in fields if not np.array_equal(getattr(reference, f), getattr(model, f))]
    assert not differ, f"compiled models differ in {differ}"
