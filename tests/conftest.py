"""Shared test setup: JAX's persistent compilation cache (MJX programs take 10-40 s to compile)
and session-scoped envs so each physics program is compiled once per test run."""

import os

import jax
import pytest

_CACHE = os.environ.get(
    "MJX_EDP_JAX_CACHE", os.path.join(os.path.dirname(os.path.dirname(__file__)), ".jax_cache")
)
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)


@pytest.fixture(scope="session")
def env_cache():
    """{key: (env, jitted fns...)} shared across test modules."""
    return {}


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory):
    """(config, run directory) of one tiny trained run (`tiny_config` on the default tiny
    dataset: 1 seed, 40 steps, evaluated at 20 and 40), for the modules that only read it: a
    test that writes to it copies it into its tmp_path first."""
    from test_train_support import tiny_config, write_tiny_dataset

    from mjx_edp.train.loop import train

    root = tmp_path_factory.mktemp("tiny_run")
    cfg = tiny_config(write_tiny_dataset(root / "hopper-tiny.hdf5"), root / "full")
    return cfg, train(cfg)
