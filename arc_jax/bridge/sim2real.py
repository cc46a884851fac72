"""The sim-to-real transform (SPEC section 5), as an explicit wrapper around a numpy policy.

The paper ran its FetchReach / FetchPush policies on a Kinova Jaco arm. The robot's workspace
is larger than the simulated one, so a real observation is scaled into the simulator's range
before the policy sees it (x 20/48), and the policy's action, a small per-step displacement in
the simulator, is scaled up (x 7) so that one real step covers what seven simulated steps would.
The episode is shortened by the same factor: ceil(20 / 7) = 3 steps for reach and
ceil(30 / 7) = 5 for push, the paper's horizons.

    policy = load_policy("reach.npz")
    robot = Sim2RealPolicy(policy, JACO)       # robot.horizon == 3 for a fetch_reach export
    for _ in range(robot.horizon):
        send_displacement(robot(read_observation()))

Numpy only, like the rest of `arc_jax.bridge`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Sim2RealConfig:
    """real action = action_scale * policy(obs_scale * real obs), then optionally clipped.

    obs_scale: a float or one factor per observation dimension [obs_size].
    horizon_factor: the real horizon is ceil(sim horizon / horizon_factor); None: action_scale
      (larger steps, proportionally fewer of them).
    action_limit: clip |real action| to this (a safety bound for the hardware); None: no clip.
    """

    obs_scale: float | tuple[float, ...] = 1.0
    action_scale: float = 1.0
    horizon_factor: float | None = None
    action_limit: float | None = None

    def horizon(self, sim_horizon: int) -> int:
        """The real episode length for a simulated one of `sim_horizon` steps."""
        factor = self.action_scale if self.horizon_factor is None else self.horizon_factor
        if factor <= 0:
            raise ValueError(f"horizon factor must be positive, got {factor}")
        return max(1, math.ceil(sim_horizon / factor))


# The paper's Jaco setting, for both JacoReach (3 steps) and JacoPush (5 steps).
JACO = Sim2RealConfig(obs_scale=20.0 / 48.0, action_scale=7.0)


class Sim2RealPolicy:
    """A policy obs [..., o] -> action [..., a] seen through a Sim2RealConfig.

    sim_horizon: the simulated episode length; default the exported `episode_length`
    (`policy.meta`), if the policy has one.
    """

    def __init__(self, policy: Callable[[np.ndarray], np.ndarray], config: Sim2RealConfig,
                 sim_horizon: int | None = None):
        self.policy = policy
        self.config = config
        if sim_horizon is None:
            sim_horizon = getattr(policy, "meta", {}).get("episode_length")
        self.sim_horizon = sim_horizon
        self._obs_scale = np.asarray(config.obs_scale, np.float32)

    @property
    def horizon(self) -> int:
        """Real steps per episode."""
        if self.sim_horizon is None:
            raise ValueError("no simulated horizon known: pass sim_horizon")
        return self.config.horizon(int(self.sim_horizon))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        action = self.config.action_scale * np.asarray(self.policy(self._obs_scale * np.asarray(obs, np.float32)))
        if self.config.action_limit is not None:
            action = np.clip(action, -self.config.action_limit, self.config.action_limit)
        return action
