"""D4RL gym-locomotion tasks in MJX: hopper, walker2d, halfcheetah (gym v2 semantics).

Models are Gymnasium's packaged `hopper.xml`, `walker2d.xml`, `half_cheetah.xml` (converted from
gym's v2 files), loaded at run time. Rewards, terminations, observations and reset noise follow
gym's `Hopper-v2`/`Walker2d-v2`/`HalfCheetah-v2`, which is what D4RL recorded:

| task        | frame skip | reward                          | terminates                      |
|-------------|------------|---------------------------------|---------------------------------|
| hopper      | 4          | dx/dt + 1 - 1e-3 |a|^2          | unhealthy (height, angle, |s|)  |
| walker2d    | 4          | dx/dt + 1 - 1e-3 |a|^2          | height/angle out of range       |
| halfcheetah | 5          | dx/dt - 0.1 |a|^2               | never                           |

The 1000-step limit is a truncation, applied by `wrappers.EpisodeWrapper`, never a terminal.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from mjx_edp.envs import assets
from mjx_edp.envs.base import MjxEnv, State


@dataclasses.dataclass(frozen=True)
class LocomotionConfig:
    """Physics and task options. `None` keeps the XML's own value.

    Defaults are the D4RL-faithful dynamics: the XML's integrator and timestep, with the Newton
    solver capped at 4 iterations / 8 line-search steps, which keeps qpos within ~1e-6 of MuJoCo C
    over 50 steps (tests/test_env_fidelity.py measures it) while bounding the `while_loop` that a
    vmapped batch otherwise runs to its slowest member's iteration count.
    """

    backend: str = "mjx"  # "mjx" (JAX physics, any device) or "c" (MuJoCo C callback, CPU)
    integrator: str | None = None
    timestep: float | None = None
    solver_iterations: int | None = 4
    ls_iterations: int | None = 8
    # Drop the hopper/walker self-collision pairs (torso-leg etc.): they only touch in
    # crumpled poses that end the episode anyway. Off by default (not gym's dynamics).
    self_collisions: bool = True
    episode_length: int = 1000
    reset_noise_scale: float | None = None  # None -> the task's gym value
    # Gymnasium's option of the same name: False lets every episode run to its time limit (the
    # healthy reward is then paid only while healthy, as in Gymnasium). Not D4RL's setting; used
    # by benchmarks that need full-length episodes from an untrained policy.
    terminate_when_unhealthy: bool = True


@dataclasses.dataclass(frozen=True)
class _Task:
    xml: str
    n_frames: int
    ctrl_cost: float
    healthy_reward: float
    clip_qvel: bool
    reset_noise: float
    gaussian_qvel_noise: bool  # halfcheetah: qvel0 + scale * N(0, 1)


_TASKS = {
    "hopper": _Task("hopper.xml", 4, 1e-3, 1.0, True, 5e-3, False),
    "walker2d": _Task("walker2d.xml", 4, 1e-3, 1.0, True, 5e-3, False),
    "halfcheetah": _Task("half_cheetah.xml", 5, 0.1, 0.0, False, 0.1, True),
}

# The fast, *not* D4RL-faithful variant of Brax's hopper: Euler integration, fewer solver steps.
FAST_OVERRIDES = dict(
    integrator="euler", solver_iterations=1, ls_iterations=4, self_collisions=False
)


def _build_model(task: _Task, config: LocomotionConfig):
    spec = assets.load_spec(task.xml)
    assets.apply_solver_options(
        spec,
        integrator=config.integrator,
        iterations=config.solver_iterations,
        ls_iterations=config.ls_iterations,
        timestep=config.timestep,
    )
    if not config.self_collisions:
        # Keep only contacts against the floor: bodies collide with floor (conaffinity 1) only.
        for geom in spec.geoms:
            if geom.name != "floor":
                geom.conaffinity = 0
                geom.contype = 1
            else:
                geom.conaffinity = 1
                geom.contype = 0
    return assets.compile_spec(spec)


class Locomotion(MjxEnv):
    """One env class for the three planar runners; the differences live in `_TASKS`."""

    def __init__(self, name: str, config: LocomotionConfig | None = None):
        if name not in _TASKS:
            raise ValueError(f"unknown locomotion task {name!r}; valid: {sorted(_TASKS)}")
        config = config or LocomotionConfig()
        self.name = name
        self._task = _TASKS[name]
        super().__init__(
            _build_model(self._task, config), self._task.n_frames, config.episode_length, config
        )
        self._noise = (
            self._task.reset_noise if config.reset_noise_scale is None else config.reset_noise_scale
        )

    def _get_obs(self, data) -> jax.Array:
        qvel = data.qvel
        if self._task.clip_qvel:
            qvel = jnp.clip(qvel, -10.0, 10.0)
        return jnp.concatenate([data.qpos[1:], qvel]).astype(jnp.float32)

    def _terminated(self, data) -> jax.Array:
        qpos, qvel = data.qpos, data.qvel
        height, angle = qpos[1], qpos[2]
        if self.name == "hopper":
            state = jnp.concatenate([qpos[2:], qvel])
            healthy = (
                jnp.all(jnp.isfinite(jnp.concatenate([qpos, qvel])))
                & jnp.all(jnp.abs(state) < 100.0)
                & (height > 0.7)
                & (jnp.abs(angle) < 0.2)
            )
        elif self.name == "walker2d":
            healthy = (height > 0.8) & (height < 2.0) & (angle > -1.0) & (angle < 1.0)
        else:
            healthy = jnp.array(True)
        return (~healthy).astype(jnp.float32)

    def _state(self, data, rng) -> State:
        zero = jnp.zeros((), jnp.float32)
        metrics = {"x_position": data.qpos[0], "reward_forward": zero, "reward_ctrl": zero}
        return self.first_state(data, self._get_obs(data), metrics, {"rng": rng})

    def reset(self, rng: jax.Array) -> State:
        rng, k1, k2 = jax.random.split(rng, 3)
        nq, nv, s = self._mj_model.nq, self._mj_model.nv, self._noise
        qpos = self._init_qpos + jax.random.uniform(k1, (nq,), minval=-s, maxval=s)
        if self._task.gaussian_qvel_noise:
            qvel = self._init_qvel + s * jax.random.normal(k2, (nv,))
        else:
            qvel = self._init_qvel + jax.random.uniform(k2, (nv,), minval=-s, maxval=s)
        return self._state(self.pipeline_init(qpos, qvel), rng)

    def reset_to(self, qpos, qvel, rng=None) -> State:
        rng = jax.random.PRNGKey(0) if rng is None else rng
        data = self.pipeline_init(jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32))
        return self._state(data, rng)

    def step(self, state: State, action: jax.Array) -> State:
        x_before = state.data.qpos[0]
        data = self.pipeline_step(state.data, action)
        forward = (data.qpos[0] - x_before) / self.dt
        ctrl = self._task.ctrl_cost * jnp.sum(jnp.square(action))
        unhealthy = self._terminated(data)
        if self.config.terminate_when_unhealthy:
            reward = forward + self._task.healthy_reward - ctrl
            done = unhealthy
        else:
            reward = forward + self._task.healthy_reward * (1.0 - unhealthy) - ctrl
            done = jnp.zeros_like(unhealthy)
        metrics = {"x_position": data.qpos[0], "reward_forward": forward, "reward_ctrl": -ctrl}
        return state.replace(
            data=data,
            obs=self._get_obs(data),
            reward=reward.astype(jnp.float32),
            done=done,
            metrics=metrics,
        )


def default_config() -> LocomotionConfig:
    return LocomotionConfig()
