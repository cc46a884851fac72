"""Brax's Mujoco locomotion tasks (Ant, Walker2d, HalfCheetah, Hopper) behind our `EnvSpec`.

The env is Brax's own (`brax.envs.get_environment`), on a selectable physics backend, wrapped
only in `ClipAction`: the policy's action space is [-1, 1]^a and Brax's envs do not clip (the
MJX pipeline would feed an out-of-range action straight to the actuators' ctrl, which MuJoCo
clamps only where `ctrllimited`; clipping here makes "the action space is [-1, 1]" true for every
backend). No time limit or auto-reset: `done` is Brax's termination (e.g. Ant or Hopper falling);
the 1000-step limit is `EnvSpec.episode_length`, applied by the trainers.

Observation / action sizes (Brax 0.14.2, which drops the Gym v2 contact forces):
ant 27 / 8, halfcheetah 17 / 6, hopper 11 / 3, walker2d 17 / 6.
"""

from __future__ import annotations

import brax.envs
import jax
import jax.numpy as jnp
from brax.envs.base import Env, State, Wrapper

from envs.spec import BRAX_TASKS, EnvSpec

# The physics pipelines `brax.envs.base.PipelineEnv` accepts in brax 0.14.2.
BACKENDS = ("mjx", "generalized", "positional", "spring")
SIZES = {"ant": (27, 8), "halfcheetah": (17, 6), "hopper": (11, 3), "walker2d": (17, 6)}


class ClipAction(Wrapper):
    """Clips the action to [-1, 1] before the wrapped env sees it (action: [a] or [B, a])."""

    def step(self, state: State, action: jax.Array) -> State:
        return self.env.step(state, jnp.clip(action, -1.0, 1.0))

    @property
    def observation_size(self) -> int:
        # Brax's own property runs an eager, op-by-op `reset` (seconds per env on CPU); the shape
        # of an abstract evaluation is the same number at no cost.
        return int(jax.eval_shape(self.env.reset, jax.random.PRNGKey(0)).obs.shape[-1])


def make_brax_env(name: str, backend: str = "mjx") -> Env:
    """Brax's env `name` on `backend`, with actions clipped to [-1, 1]."""
    if name not in BRAX_TASKS:
        raise ValueError(f"unknown Brax task '{name}'; known: {', '.join(BRAX_TASKS)}")
    if backend not in BACKENDS:
        raise ValueError(f"unknown Brax backend '{backend}'; valid backends: {', '.join(BACKENDS)}")
    return ClipAction(brax.envs.get_environment(name, backend=backend))


def make(name: str, backend: str = "mjx", episode_length: int = 1000) -> EnvSpec:
    """The `EnvSpec` of a Brax task: family 'mujoco', no differentiable reward, no hand-coded expert
    (Mujoco experts are SAC policies, see `experiments.expert`)."""
    env = make_brax_env(name, backend)
    return EnvSpec(
        name=name,
        env=env,
        episode_length=int(episode_length),
        family="mujoco",
        reward_fn=None,
        expert=None,
        info={"backend": backend, "dt": float(env.unwrapped.dt)},
    )
