"""The environment API: a `State` pytree and a small `MjxEnv` base class.

Shaped after MuJoCo Playground's `mjx_env`: an env is an object built once on the host (it holds
the compiled `mujoco.MjModel` and its `mjx.Model`), whose `reset(key) -> State` and
`step(state, action) -> State` are pure functions of their arguments, so they can be `jit`-ed and
`vmap`-ed by the caller. `done` is termination only; `truncation` is the time limit (set by the
`EpisodeWrapper` in `wrappers.py`) — the two are never merged.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
from flax import struct
from mujoco import mjx

# "mjx": MJX's JAX physics (any device). "c": MuJoCo C through a host callback (CPU only; see
# physics_c.py) — the same dynamics, ~5x faster on CPU.
BACKENDS = ("mjx", "c")


@struct.dataclass
class State:
    data: mjx.Data
    obs: jax.Array
    reward: jax.Array
    done: jax.Array  # 1.0 when the MDP terminated (no bootstrapping through it)
    truncation: jax.Array  # 1.0 when the episode was cut by the time limit
    metrics: dict[str, jax.Array] = struct.field(default_factory=dict)
    info: dict[str, Any] = struct.field(default_factory=dict)


class MjxEnv:
    """Base class: subclasses set `_mj_model`, `_n_frames`, and implement `reset`, `_get_obs`,
    and `step`. Everything here is host-side construction; the methods that take a State are
    pure."""

    def __init__(self, mj_model: mujoco.MjModel, n_frames: int, episode_length: int, config: Any):
        self._mj_model = mj_model
        # This process's first device: MJX's default, jax.devices()[0], belongs to process 0
        # when several hosts run one program (jax.distributed), and cannot be closed over here.
        device = jax.local_devices()[0]
        self._mjx_model = mjx.put_model(mj_model, device=device)
        self._n_frames = int(n_frames)
        self._backend = getattr(config, "backend", "mjx")
        if self._backend not in BACKENDS:
            raise ValueError(f"unknown backend {self._backend!r}; valid: {list(BACKENDS)}")
        self._c_physics = None
        if self._backend == "c":
            from mjx_edp.envs.physics_c import CPhysics

            self._c_physics = CPhysics(mj_model, self._n_frames)
        self._episode_length = int(episode_length)
        self.config = config
        data = mjx.make_data(mj_model, device=device)
        self._data_template = data
        self._init_qpos = jnp.asarray(mj_model.qpos0, dtype=jnp.float32)
        self._init_qvel = jnp.zeros(mj_model.nv, dtype=jnp.float32)

    # ---- properties users rely on ---------------------------------------------------------
    @property
    def mj_model(self) -> mujoco.MjModel:
        return self._mj_model

    @property
    def mjx_model(self) -> mjx.Model:
        return self._mjx_model

    @property
    def dt(self) -> float:
        return float(self._mj_model.opt.timestep) * self._n_frames

    @property
    def n_frames(self) -> int:
        return self._n_frames

    @property
    def episode_length(self) -> int:
        return self._episode_length

    @property
    def action_size(self) -> int:
        return int(self._mj_model.nu)

    @property
    def observation_size(self) -> int:
        # Evaluated abstractly: no simulation is run.
        obs = jax.eval_shape(self.reset, jax.random.PRNGKey(0)).obs
        return int(obs.shape[-1])

    @property
    def backend(self) -> str:
        return self._backend

    @property
    def unwrapped(self) -> MjxEnv:
        return self

    # ---- physics helpers --------------------------------------------------------------------
    def pipeline_init(self, qpos: jax.Array, qvel: jax.Array) -> mjx.Data:
        """mjx.Data at (qpos, qvel), with derived quantities (positions, contacts) computed."""
        data = self._data_template.replace(qpos=qpos, qvel=qvel, ctrl=jnp.zeros(self.action_size))
        if self._c_physics is not None:
            return data  # C physics reads only the state fields
        return mjx.forward(self._mjx_model, data)

    def pipeline_step(self, data: mjx.Data, action: jax.Array) -> mjx.Data:
        """`n_frames` physics steps with the control held, as gym's `do_simulation` does."""
        if self._c_physics is not None:
            return self._c_physics.step(data, action)
        data = data.replace(ctrl=action)

        def body(_, d):
            return mjx.step(self._mjx_model, d)

        return jax.lax.fori_loop(0, self._n_frames, body, data)

    def first_state(self, data: mjx.Data, obs: jax.Array, metrics: dict, info: dict) -> State:
        """The State that starts an episode: zero reward, not done, not truncated."""
        zero = jnp.zeros((), jnp.float32)
        info = {**info, "steps": jnp.zeros((), jnp.int32)}
        return State(
            data=data, obs=obs, reward=zero, done=zero, truncation=zero, metrics=metrics, info=info
        )

    # ---- the API subclasses implement ---------------------------------------------------------
    def reset(self, rng: jax.Array) -> State:
        raise NotImplementedError

    def reset_to(self, qpos: jax.Array, qvel: jax.Array, rng: jax.Array | None = None) -> State:
        """Start an episode at a given (qpos, qvel) — e.g. from a dataset's `infos/qpos`."""
        raise NotImplementedError

    def step(self, state: State, action: jax.Array) -> State:
        raise NotImplementedError


def config_replace(config: Any, overrides: dict[str, Any], env_name: str) -> Any:
    """Apply keyword overrides to a frozen config dataclass, naming the valid keys on error."""
    valid = {f.name for f in dataclasses.fields(config)}
    unknown = sorted(set(overrides) - valid)
    if unknown:
        raise ValueError(
            f"unknown option(s) {unknown} for env '{env_name}'; valid options: {sorted(valid)}"
        )
    return dataclasses.replace(config, **overrides)
