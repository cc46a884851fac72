"""A replay buffer in device memory: a ring over a pytree of arrays, as pure functions.

    state = init(capacity, example)           # example: one transition (no batch axis)
    state = add(state, transitions)           # transitions: the same pytree with a leading [n] axis
    batch = sample(state, key, batch_size)    # uniform over the stored transitions

Inserting writes n rows at the ring index with one scatter; nothing is rolled or copied.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class BufferState:
    data: chex.ArrayTree  # leaves [capacity, ...]
    position: jax.Array  # int32: the next row to write
    size: jax.Array  # int32: rows holding data, <= capacity

    @property
    def capacity(self) -> int:
        return int(jax.tree_util.tree_leaves(self.data)[0].shape[0])


def init(capacity: int, example: chex.ArrayTree) -> BufferState:
    data = jax.tree_util.tree_map(lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.asarray(x).dtype), example)
    return BufferState(data=data, position=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32))


def add(state: BufferState, transitions: chex.ArrayTree) -> BufferState:
    """Write n transitions (leading axis n <= capacity) at the ring index, wrapping around."""
    capacity = state.capacity
    n = jax.tree_util.tree_leaves(transitions)[0].shape[0]
    chex.assert_trees_all_equal_structs(state.data, transitions)
    if n > capacity:
        raise ValueError(f"cannot add {n} transitions to a buffer of capacity {capacity}")
    rows = (state.position + jnp.arange(n, dtype=jnp.int32)) % capacity
    data = jax.tree_util.tree_map(lambda d, x: d.at[rows].set(x.astype(d.dtype)), state.data, transitions)
    return BufferState(
        data=data,
        position=(state.position + n) % capacity,
        size=jnp.minimum(state.size + n, capacity),
    )


def sample(state: BufferState, key: jax.Array, batch_size: int) -> chex.ArrayTree:
    """Uniform sample with replacement of `batch_size` stored transitions ([batch_size, ...] leaves)."""
    rows = jax.random.randint(key, (batch_size,), 0, jnp.maximum(state.size, 1))
    return jax.tree_util.tree_map(lambda d: d[rows], state.data)
