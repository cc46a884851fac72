"""Split vmapped seeds across local devices with jax.sharding (one Mesh axis, 'seeds').

The training functions are unchanged: they are `jit(vmap(...))` over the leading seed axis, so
placing the state with a NamedSharding over that axis lets XLA partition every chunk across the
devices, each device running its own seeds with no communication. Results are gathered by
`jax.device_get` exactly as on one device. Over several processes (hosts), `arc_jax.distributed`
builds the same two layouts over every process's devices, each process feeding only its part.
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
    """Put a seed-stacked TrainState on `devices`.

    Seeds are split along the leading axis when their count is a multiple of the device count.
    Otherwise (e.g. one seed) the vectorised environments are split instead: the env states
    (axis 1, [seeds, num_envs, ...]) are sharded and everything else is replicated; XLA then
    steps each device's envs locally and gathers their transitions into the replicated buffer.
    """
    if any(isinstance(x, jax.Array) and not x.is_fully_addressable for x in jax.tree_util.tree_leaves(state)):
        return state  # a multi-process job's global state, placed by arc_jax.distributed.init_state
    devs = resolve_devices(devices)
    if len(devs) == 1:
        return jax.device_put(state, devs[0])
    seeds = jax.tree_util.tree_leaves(state)[0].shape[0]
    if seeds % len(devs) == 0:
        return jax.device_put(state, seed_sharding(devs))
    env_state = getattr(state, "env_state", None)
    num_envs = state.episode_step.shape[1] if env_state is not None else 0
    rows = jax.tree_util.tree_leaves(env_state)[0].shape[1] if env_state is not None else 0  # + evaluation's
    if not num_envs or num_envs % len(devs) or rows % len(devs):
        along = f" (with eval_along's {rows - num_envs} evaluation rows: {rows})" if rows != num_envs else ""
        raise ValueError(
            f"{seeds} seed(s) and {num_envs} envs{along} cannot be split evenly over {len(devs)} devices; "
            "use a multiple of the device count for seeds or for num_envs (and eval_episodes)"
        )
    mesh = Mesh(np.array(devs), ("envs",))
    replicated = NamedSharding(mesh, PartitionSpec())
    by_env = NamedSharding(mesh, PartitionSpec(None, "envs"))
    placed = jax.device_put(state, replicated)
    return placed.replace(
        env_state=jax.device_put(state.env_state, by_env),
        episode_step=jax.device_put(state.episode_step, by_env),
        episode_return=jax.device_put(state.episode_return, by_env),
    )
