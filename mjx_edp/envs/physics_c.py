"""MuJoCo C physics inside a jitted program, for CPU: `backend="c"`.

On CPU, MJX's JAX physics pays XLA's per-operation overhead many times per step (the RK4 models
run 16 forward passes per env step), about 5x slower than MuJoCo C on one thread. With
`backend="c"` the physics of a step is a `jax.pure_callback` into `mujoco.mj_step` (the exact
MuJoCo C dynamics; the batch split over one thread per core, as mj_step releases the GIL), while
resets, rewards, observations, policies and everything else stay in the compiled JAX program. Only the state fields of `State.data` (time, qpos, qvel, act)
and the solver's warm start are advanced; derived fields (positions, contacts) are left as at
reset. Use it on CPU only: on a GPU each step would copy the batch to the host and back. The state
crosses the callback in float32, the only difference to a plain C loop.
"""

from __future__ import annotations

import concurrent.futures
import os
import threading

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

# Physics state plus the solver's warm start, so a step continues exactly as a C loop would.
_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS | mujoco.mjtState.mjSTATE_WARMSTART
_CONTROL = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED


class CPhysics:
    def __init__(self, mj_model: mujoco.MjModel, n_frames: int, nthread: int | None = None):
        m = mj_model
        nstate = mujoco.mj_stateSize(m, _STATE)
        if nstate != 1 + m.nq + 2 * m.nv + m.na:
            raise NotImplementedError(
                "backend='c' supports models whose physics state is (time, qpos, qvel, act); this "
                "one has plugin or history state: use backend='mjx'"
            )
        self._m = m
        self._n_frames = int(n_frames)
        self._nthread = int(nthread or os.cpu_count() or 1)
        self._executor = None
        # Created here, on the host thread that builds the env, not lazily inside XLA's callback
        # thread (that crashed intermittently); the lock serialises concurrent programs.
        self._data_list = [mujoco.MjData(m) for _ in range(self._nthread)]
        self._lock = threading.Lock()
        self._nstate, self._ncontrol = nstate, mujoco.mj_stateSize(m, _CONTROL)

    def _datas(self):
        return self._data_list

    def _host_step(self, state, control):
        state = np.asarray(state, np.float64)
        control = np.asarray(control, np.float64)
        batch_shape = state.shape[:-1]
        state = state.reshape(-1, self._nstate)
        control = control.reshape(state.shape[0], self._ncontrol)
        out = np.empty_like(state)
        with self._lock:
            self._step_batch(state, control, out)
        return out.reshape(batch_shape + (self._nstate,)).astype(np.float32)

    def _step_batch(self, state, control, out):
        datas = self._datas()
        n, k = state.shape[0], len(datas)
        # One contiguous slice of the batch per thread of our own pool; mj_step releases the
        # GIL, so the slices run in parallel.
        k = min(k, n)
        bounds = np.linspace(0, n, k + 1).astype(int)
        futures = [
            self._pool().submit(self._run, datas[i], state, control, out, bounds[i], bounds[i + 1])
            for i in range(k)
        ]
        for f in futures:
            f.result()

    def _run(self, d, state, control, out, lo, hi):
        m = self._m
        for i in range(lo, hi):
            mujoco.mj_setState(m, d, state[i], _STATE)
            mujoco.mj_setState(m, d, control[i], _CONTROL)
            mujoco.mj_step(m, d, self._n_frames)
            mujoco.mj_getState(m, d, out[i], _STATE)

    def _pool(self):
        if self._executor is None:
            self._executor = concurrent.futures.ThreadPoolExecutor(self._nthread)
        return self._executor

    def step(self, data, action: jax.Array):
        """Advance `data` (an mjx.Data) by `n_frames` physics steps with `action` held."""
        m = self._m
        state = jnp.concatenate(
            [jnp.reshape(data.time, (1,)), data.qpos, data.qvel, data.act, data.qacc_warmstart]
        )
        control = jnp.concatenate([action, jnp.reshape(data.xfrc_applied, (-1,))])
        out = jax.pure_callback(
            self._host_step,
            jax.ShapeDtypeStruct(state.shape, jnp.float32),
            state.astype(jnp.float32),
            control.astype(jnp.float32),
            vmap_method="broadcast_all",
        )
        i = np.cumsum([1, m.nq, m.nv, m.na])
        time, qpos, qvel = out[0], out[i[0] : i[1]], out[i[1] : i[2]]
        act, warmstart = out[i[2] : i[3]], out[i[3] :]
        return data.replace(
            time=time, qpos=qpos, qvel=qvel, act=act, qacc_warmstart=warmstart, ctrl=action
        )
