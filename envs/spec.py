"""What every environment module shares: `EnvSpec` (an env and its facts), the demo folder, the task names.

Imports nothing from the rest of `envs/`, so the task modules (`brax_tasks`, `fetch`) and the
registry that resolves names to them can all import it without a circle.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field

import jax
from brax.envs.base import Env

DEMO_DIR = os.path.join(os.path.dirname(__file__), "demos")
BRAX_TASKS = ("ant", "walker2d", "halfcheetah", "hopper")
FETCH_TASKS = ("fetch_reach", "fetch_push")


@dataclass(frozen=True)
class EnvSpec:
    """An environment and its facts.

    env: a Brax `Env` with no wrappers: `done` is termination only; the time limit is
      `episode_length`, applied by the trainers and evaluators (a time-limit end is not terminal).
    reward_fn: the true reward as a differentiable function r(obs [B, o], action [B, a]) -> [B],
      or None where the reward depends on the simulator state.
    expert: a jax controller obs [..., o] -> action [..., a], or None (Mujoco experts are SAC policies).
    """

    name: str
    env: Env
    episode_length: int
    family: str  # "mujoco" | "fetch" | "toy": selects the SPEC's default settings
    reward_fn: Callable[[jax.Array, jax.Array], jax.Array] | None = None
    expert: Callable[[jax.Array], jax.Array] | None = None
    info: dict = field(default_factory=dict)

    @property
    def obs_size(self) -> int:
        return int(self.env.observation_size)

    @property
    def action_size(self) -> int:
        return int(self.env.action_size)

    @property
    def demo_path(self) -> str:
        return os.path.join(DEMO_DIR, f"{self.name}.npz")
