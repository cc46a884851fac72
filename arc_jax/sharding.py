"""Split vmapped seeds across local devices with jax.sharding (one Mesh axis, 'seeds').

The training functions are unchanged: they are `jit(vmap(...))` over the leading seed axis, so
placing the state with a NamedSharding over that axis lets XLA partition every chunk across the
devices, each device running its own seeds with no communication. Results are gathered by
`jax.device_get` exactly as on one device. Over several hosts, call `jax.distributed.initialize()`
first; `jax.devices()` then lists every host's devices and the same code path applies.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def resolve_devices(devices) -> list:
    """devices: 1, a count, or 'all' -> a list of jax devices."""
    available = jax.devices()
    if devices in ("all", "ALL"):
        return available
    try:
        count = int(devices)
    except (TypeError, ValueError):
        raise ValueError(f"devices must be a count or 'all', got {devices!r}") from None
    if not 1 <= count <= len(available):
        raise ValueError(f"devices={count}, but {len(available)} device(s) are available: {available}")
    return available[:count]


def seed_sharding(devices: list) -> NamedSharding:
    return NamedSharding(Mesh(np.array(devices), ("seeds",)), PartitionSpec("seeds"))


def place_on_devices(state, devices=1):
    """Put a seed-stacked pytree on `devices`, split along its leading (seed) axis."""
    devs = resolve_devices(devices)
    if len(devs) == 1:
        return jax.device_put(state, devs[0])
    seeds = jax.tree_util.tree_leaves(state)[0].shape[0]
    if seeds % len(devs):
        raise ValueError(f"{seeds} seeds cannot be split evenly over {len(devs)} devices; use a multiple")
    return jax.device_put(state, seed_sharding(devs))
