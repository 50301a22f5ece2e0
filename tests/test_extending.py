"""The example of docs/extending.md, run: a new env (a MuJoCo point mass) and a new agent
(behaviour cloning with an MLP), each one module's worth of code plus one registration call,
trained end to end from outside the package: dataset -> `train` -> checkpoints -> the batched
evaluation of the checkpoints.

In a user's modules the two `register` calls sit at module level. Here a fixture makes them, so
that it can take them back: the registries are process-wide, and other test files of the same
worker check the exact lists of built-in envs and agents."""

from __future__ import annotations

import dataclasses
import json
import logging
from typing import Any, ClassVar

import flax.linen as nn
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import optax
import pytest
from flax import struct

from mjx_edp.agents import spec as agent_registry
from mjx_edp.agents.spec import per_family
from mjx_edp.agents.updates import gradient_step
from mjx_edp.data import catalog, scores
from mjx_edp.data import registry as data_registry
from mjx_edp.data.d4rl import write_d4rl_hdf5
from mjx_edp.data.dataset import Transitions
from mjx_edp.envs import spec as env_registry
from mjx_edp.envs.base import MjxEnv, State
from mjx_edp.envs.registry import make
from mjx_edp.eval.batch import evaluate_runs, load_run
from mjx_edp.run import checkpoint as ck
from mjx_edp.run.config import RunConfig
from mjx_edp.train.loop import train

# ------------------------------------------------------------------ the env module: point_mass

POINT_XML = """
<mujoco model="point_mass">
  <option timestep="0.02"/>
  <worldbody>
    <body name="mass">
      <joint name="x" type="slide" axis="1 0 0" damping="1"/>
      <joint name="y" type="slide" axis="0 1 0" damping="1"/>
      <geom type="sphere" size="0.05" mass="1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="x" ctrlrange="-1 1" gear="2"/>
    <motor joint="y" ctrlrange="-1 1" gear="2"/>
  </actuator>
</mujoco>
"""


@dataclasses.dataclass(frozen=True)
class PointMassConfig:
    # `envs.make` always passes `backend` (and `episode_length` when a run sets env.episode_length).
    backend: str = "mjx"
    episode_length: int = 50
    start_radius: float = 1.0  # resets draw x, y uniformly in [-r, r]


class PointMass(MjxEnv):
    """Push a point mass on a plane to the origin; reward -|position| per step, no terminal."""

    def __init__(self, config: PointMassConfig):
        model = mujoco.MjModel.from_xml_string(POINT_XML)
        super().__init__(model, n_frames=5, episode_length=config.episode_length, config=config)

    def _get_obs(self, data) -> jax.Array:
        return jnp.concatenate([data.qpos, data.qvel]).astype(jnp.float32)

    def _state(self, data, rng) -> State:
        return self.first_state(data, self._get_obs(data), {}, {"rng": rng})

    def reset(self, rng: jax.Array) -> State:
        rng, k = jax.random.split(rng)
        r = self.config.start_radius
        qpos = jax.random.uniform(k, (2,), minval=-r, maxval=r)
        return self._state(self.pipeline_init(qpos, self._init_qvel), rng)

    def reset_to(self, qpos, qvel, rng=None) -> State:
        rng = jax.random.PRNGKey(0) if rng is None else rng
        data = self.pipeline_init(jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32))
        return self._state(data, rng)

    def step(self, state: State, action: jax.Array) -> State:
        data = self.pipeline_step(state.data, action)
        reward = -jnp.linalg.norm(data.qpos)
        return state.replace(data=data, obs=self._get_obs(data), reward=reward.astype(jnp.float32))


POINT_MASS = env_registry.EnvSpec(
    name="point_mass",
    family="locomotion",  # dense rewards: the agents' locomotion presets
    obs_dim=4,
    act_dim=2,
    # Returns of doing nothing (about -50 x the mean start distance 0.77) and of an ideal policy.
    ref_scores=(-38.0, 0.0),
    dataset_prefix="point_mass",
    datasets=("point_mass-expert",),
    default_dataset="point_mass-expert",
    terminals_end_episodes=True,
    goal_conditioned=False,
    tracks_flips=False,
    has_maze=False,
    presets=("faithful",),
    config=PointMassConfig,
    build=PointMass,
)

# ------------------------------------------------------------------ the agent module: mlp_bc


@dataclasses.dataclass(frozen=True)
class BCConfig:
    hidden: tuple[int, ...] = (256, 256)  # `algo.hidden` overrides it
    lr: float = 1e-3
    batch_size: int = 256  # read by the training loop; `algo.batch_size` overrides it
    # The loop scales dataset rewards by this rule before training; BC reads no rewards.
    reward_normalization: ClassVar[str] = "none"


def bc_preset(family: str, **overrides) -> BCConfig:
    return BCConfig(**overrides)  # one preset for every env family


class Policy(nn.Module):
    hidden: tuple[int, ...]
    act_dim: int

    @nn.compact
    def __call__(self, obs):
        x = obs
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        return jnp.tanh(nn.Dense(self.act_dim)(x))  # actions live in [-1, 1]


@struct.dataclass
class BCState:
    params: Any
    opt_state: Any
    config: BCConfig = struct.field(pytree_node=False)  # static: it shapes the program
    act_dim: int = struct.field(pytree_node=False)


def _policy(config: BCConfig, act_dim: int) -> Policy:
    return Policy(tuple(config.hidden), act_dim)


def bc_init(key: jax.Array, obs_dim: int, act_dim: int, config: BCConfig) -> BCState:
    params = _policy(config, act_dim).init(key, jnp.zeros((1, obs_dim)))
    return BCState(params, optax.adam(config.lr).init(params), config, act_dim)


def bc_update(state: BCState, batch: Transitions, key: jax.Array):
    policy = _policy(state.config, state.act_dim)

    def loss_fn(params):
        return jnp.mean(jnp.square(policy.apply(params, batch.obs) - batch.action))

    loss, grads = jax.value_and_grad(loss_fn)(state.params)
    params, opt_state = gradient_step(
        optax.adam(state.config.lr), state.params, state.opt_state, grads
    )
    return state.replace(params=params, opt_state=opt_state), {"train/bc_loss": loss}


def bc_act(state: BCState, obs: jax.Array, key: jax.Array = None, sampling_config=None):
    return _policy(state.config, state.act_dim).apply(state.params, obs)


MLP_BC = dict(
    init=bc_init,
    update=bc_update,
    act=bc_act,
    config_class=BCConfig,
    presets=per_family(bc_preset),
    eval_sampling=None,  # a deterministic actor: no diffusion sampler to configure
)

# ------------------------------------------------------------------ the test


@pytest.fixture(scope="module")
def registered():
    """The two registration calls of the user's modules, taken back afterwards."""
    added = []  # (registry, name) of what this fixture added, and only that
    try:
        added.append((env_registry.SPECS, env_registry.register(POINT_MASS).name))
        added.append((agent_registry.SPECS, agent_registry.register("mlp_bc", **MLP_BC).name))
        yield
    finally:
        for specs, name in added:
            del specs[name]


def expert_dataset(path, episodes: int = 32, seed: int = 0) -> float:
    """A noisy PD controller's episodes in D4RL's HDF5 layout; returns their mean return."""
    env = make("point_mass", backend="c" if jax.default_backend() == "cpu" else "mjx")
    horizon = env.episode_length

    def episode(key):
        k_reset, k_noise = jax.random.split(key)

        def step(state, k):
            pos, vel = state.obs[:2], state.obs[2:]
            a = jnp.clip(-2.0 * pos - 1.0 * vel + 0.1 * jax.random.normal(k, (2,)), -1.0, 1.0)
            nxt = env.step(state, a)
            return nxt, (state.obs, a, nxt.reward, nxt.obs)

        _, rows = jax.lax.scan(step, env.reset(k_reset), jax.random.split(k_noise, horizon))
        return rows

    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    obs, act, rew, nxt = (np.asarray(x) for x in jax.jit(jax.vmap(episode))(keys))
    flat = lambda x: x.reshape((-1,) + x.shape[2:])  # noqa: E731  (episodes x steps -> rows)
    timeouts = np.zeros((episodes, horizon), bool)
    timeouts[:, -1] = True  # the time limit, never a terminal
    arrays = {
        "observations": flat(obs),
        "actions": flat(act),
        "rewards": flat(rew),
        "next_observations": flat(nxt),
        "terminals": np.zeros(episodes * horizon, bool),
        "timeouts": timeouts.reshape(-1),
    }
    write_d4rl_hdf5(path, arrays, {"env": "point_mass", "dataset_name": "point_mass-expert"})
    return float(rew.sum(-1).mean())


def test_new_env_and_agent_train_checkpoint_and_evaluate(registered, tmp_path, monkeypatch, caplog):
    data = tmp_path / "point_mass-expert.hdf5"
    expert_return = expert_dataset(data)
    expert_score = float(scores.normalized_score("point_mass", expert_return))
    assert expert_score > 50, expert_score  # the controller reaches the origin

    # The tree the CLI's Hydra composes: env.name / algo.name take the registered names.
    cfg = RunConfig.from_dict(
        {
            "env": {"name": "point_mass"},
            "algo": {"name": "mlp_bc", "hidden": [32, 32], "batch_size": 64},
            "train": {"steps": 400, "chunk": 100},
            "eval": {"every": 200, "episodes": 8, "at_start": True},
            "dataset_path": str(data),
            "num_seeds": 2,
            "run_dir": str(tmp_path / "run"),
            "progress": False,
        }
    )
    run_dir = train(cfg)

    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    losses = [r["train/bc_loss"] for r in rows if "train/bc_loss" in r]
    # Down to the floor the data set: the controller's action noise, 0.1^2 per action entry.
    assert len(losses) == 4 and losses[-1] < min(0.5 * losses[0], 2 * 0.1**2), losses
    evals = {r["step"]: r["eval/normalized_score"] for r in rows if "eval/normalized_score" in r}
    assert sorted(evals) == [0, 200, 400]
    # The cloned controller beats the untrained policy by far and nearly matches the data's.
    assert evals[400] > evals[0] + 40 and evals[400] > expert_score - 10, (evals, expert_score)
    stored = json.loads((run_dir / "config.json").read_text())["config"]
    assert stored["dataset"] == "point_mass-expert"  # the run's label: the file's name
    # The spec's dataset names are catalog names: the same file is found by name in the cache.
    monkeypatch.setenv("MJX_EDP_DATA_DIR", str(tmp_path))
    assert catalog.dataset_spec("point_mass-expert").env == "point_mass"
    assert data_registry.locate("point_mass-expert", generate=False).path == data

    assert ck.saved_steps(run_dir) == [200, 400]
    run = load_run(run_dir, "all")
    assert run.steps == [200, 400] and (run.obs_dim, run.act_dim) == (4, 2)
    with caplog.at_level(logging.INFO, logger="mjx_edp.eval.batch"):
        (result,), timing = evaluate_runs([run], episodes=cfg.eval.episodes)
    assert timing["programs"] == 1  # both checkpoints x both seeds in one program
    # each program says when it ends, and of how many
    assert "evaluation program 1 of 1: 1 runs, 4 policies x 8 episodes" in caplog.text
    assert result["scores"].shape == (2, 2, 8)  # (checkpoints, seeds, episodes)
    # The training run's own evaluation keys: each checkpoint scores as it did during training.
    np.testing.assert_allclose(
        result["scores"].mean((1, 2)), [evals[200], evals[400]], rtol=1e-4, atol=1e-3
    )
