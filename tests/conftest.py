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
