"""Data parallelism over the devices of one host or of several, with JAX's own sharding.

The independent work of a run lies on leading array axes: the training seeds, and in evaluation
the policies (seeds x checkpoints) and their episodes. `make_mesh` lays those axes over a
`jax.sharding.Mesh` of the visible devices (of every process, after `jax.distributed.initialize`)
and `jit` partitions the program (GSPMD): the same global program runs on 1 CPU, 1 GPU or N
GPUs. With `jax_threefry_partitionable` (JAX's default since 0.5, checked here) random draws do
not depend on how arrays are split, so a seed's results do not depend on the device count
(`tests/test_parallel.py` checks 1 vs 4 devices).

An axis whose size the device count does not divide is spread over the largest number of
devices that divides it, with a warning naming the idle ones (6 seeds on 4 GPUs use 3): no
padding, and no device redoing another's work.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

log = logging.getLogger(__name__)

SEEDS = "seeds"  # training seeds; in evaluation, every policy (checkpoint x seed)
EPISODES = "episodes"  # evaluation episodes of one policy


def force_host_devices(count: int) -> None:
    """Split the host CPU into `count` XLA devices (to try multi-device code without GPUs).
    XLA reads the flag when the backend starts, so call this before the first device query."""
    flag = f"--xla_force_host_platform_device_count={count}"
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {flag}".strip()


def _check_partitionable() -> None:
    if not jax.config.jax_threefry_partitionable:
        raise RuntimeError(
            "jax_threefry_partitionable is off: random draws would depend on the device count; "
            "leave JAX's default (on) or set jax.config.update('jax_threefry_partitionable', True)"
        )


def largest_divisor(size: int, at_most: int) -> int:
    """The largest d <= at_most that divides size (>= 1)."""
    return max(d for d in range(1, max(1, min(size, at_most)) + 1) if size % d == 0)


def make_mesh(
    seeds: int, episodes: int | None = None, devices: int | Sequence | None = None
) -> Mesh:
    """A mesh with axis `seeds` (and `episodes` if given) over as many of `devices` (default:
    all; an int takes the first N) as the axis sizes allow: most devices used, then most on the
    seed axis (a policy's parameters then stay on its devices)."""
    _check_partitionable()
    if devices is None or isinstance(devices, int):
        available = jax.devices()
        if isinstance(devices, int):
            if not 1 <= devices <= len(available):
                raise ValueError(f"devices={devices}: {len(available)} device(s) are visible")
            available = available[:devices]
    else:
        available = list(devices)
    n = len(available)
    if episodes is None:
        shape, names = (largest_divisor(seeds, n),), (SEEDS,)
    else:
        options = [
            (s, largest_divisor(episodes, n // s)) for s in range(1, n + 1) if seeds % s == 0
        ]
        shape, names = max(options, key=lambda o: (o[0] * o[1], o[0])), (SEEDS, EPISODES)
    used = int(np.prod(shape))
    if used < n:
        sizes = f"{seeds} seeds" + (f" x {episodes} episodes" if episodes else "")
        log.warning(
            "%s split over %d of %d devices (%s); %d idle: make the sizes multiples of %d to use all",
            sizes,
            used,
            n,
            " x ".join(f"{k}={v}" for k, v in zip(names, shape, strict=True)),
            n - used,
            n,
        )
    return Mesh(np.array(available[:used]).reshape(shape), names)


def sharded(mesh: Mesh, *spec) -> NamedSharding:
    """`NamedSharding(mesh, PartitionSpec(*spec))`; default: the leading axis over all the
    mesh's axes (seeds, or seeds x episodes flattened)."""
    return NamedSharding(mesh, PartitionSpec(*(spec or (mesh.axis_names,))))


def replicated(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, PartitionSpec())


def shard(tree, mesh: Mesh, *spec):
    """Place every leaf of `tree` split on its leading axis (see `sharded`)."""
    return jax.device_put(tree, sharded(mesh, *spec))


def replicate(tree, mesh: Mesh):
    """A full copy of `tree` on every device of `mesh` (the dataset, normalizer stats)."""
    return jax.device_put(tree, replicated(mesh))


def describe(mesh: Mesh) -> dict:
    """For run records: how the work was split."""
    d = mesh.devices.flat[0]
    return {
        "mesh": dict(mesh.shape),
        "devices": int(mesh.devices.size),
        "visible_devices": jax.device_count(),
        "device_kind": d.device_kind,
        "platform": d.platform,
        "processes": jax.process_count(),
    }


def initialize_distributed(
    coordinator_address: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
) -> None:
    """`jax.distributed.initialize` once per process (before any JAX computation), so that
    `jax.devices()` lists the devices of every host. Arguments left None are detected by JAX
    (SLURM, Open MPI, ...; `JAX_COORDINATOR_ADDRESS` for the address)."""
    if jax.distributed.is_initialized():
        return
    jax.distributed.initialize(
        coordinator_address=coordinator_address,
        num_processes=num_processes,
        process_id=process_id,
    )
    log.info(
        "jax.distributed: process %d of %d, %d local / %d global devices",
        jax.process_index(),
        jax.process_count(),
        jax.local_device_count(),
        jax.device_count(),
    )
