"""Shared pytree types."""

from __future__ import annotations

import jax
from flax import struct


@struct.dataclass
class Transition:
    """One step (or a batch: leading axes [B]). A time-limit end is stored with done = 0."""

    obs: jax.Array  # [B, obs_dim]
    action: jax.Array  # [B, act_dim]
    reward: jax.Array  # [B]: the environment's true reward
    next_obs: jax.Array  # [B, obs_dim]
    done: jax.Array  # [B]: 1 only for a terminal state (never for a time-limit end)
