"""Placing a batch over all local JAX devices: the leading (batch) axis is split across a 1-D mesh."""

from __future__ import annotations

import functools

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def device_count() -> int:
    """Number of local JAX devices; batches are padded to a multiple of it."""
    return jax.local_device_count()


@functools.cache
def _batch_sharding() -> NamedSharding:
    mesh = Mesh(np.array(jax.local_devices()), ("batch",))
    return NamedSharding(mesh, PartitionSpec("batch"))


def shard(cells: dict[str, np.ndarray]) -> dict[str, jax.Array]:
    """name -> (B,) array, B a multiple of `device_count()`, as arrays split over the devices."""
    sharding = _batch_sharding()
    return {name: jax.device_put(np.asarray(values), sharding) for name, values in cells.items()}


def describe() -> list[str]:
    """The local devices, e.g. ['cpu:0 (cpu)'], for the resolved config and bench records."""
    return [f"{d.platform}:{d.id} ({d.device_kind})" for d in jax.local_devices()]
