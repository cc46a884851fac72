"""The 1D driving toy of the paper's appendix D.2, behind Brax's `Env` interface.

State x in [0, 1], start x = 0, goal x = 1. Action a in [-1, 1] is the distance driven in one
step (the appendix gives no dynamics; we take x' = clip(x + a, 0, 1)). The episode ends
(terminal, done = 1) when the car reaches the goal, or is cut by the time limit (not terminal).

The expert drives fast far from the goal and slows down near it:
    expert(x) = 0.1 * (1 - x) + 0.1
and the reward is the imitation reward of Listing 1:
    r(x, a) = -100 * (a - expert(x))^2
which is a differentiable function of (obs, action): SARC can use it directly.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

GOAL = 1.0
GAIN = 0.1
HORIZON = 50


def expert_action(x: jax.Array) -> jax.Array:
    """Expert speed at position x (any shape)."""
    return GAIN * (GOAL - x) + 0.1


def reward_fn(obs: jax.Array, action: jax.Array) -> jax.Array:
    """r(s, a) = -100 (a - expert(x))^2.  obs: [..., 1], action: [..., 1] -> [...]."""
    return -100.0 * jnp.square(action[..., 0] - expert_action(obs[..., 0]))


def agent_policy(obs: jax.Array) -> jax.Array:
    """The fixed agent policy of Listing 1 (a = 0.15), whose Q the gradient-accuracy analysis fits."""
    return jnp.full(obs.shape[:-1] + (1,), 0.15)


def transition(x: jax.Array, action: jax.Array) -> tuple[jax.Array, jax.Array]:
    """x' = clip(x + a, 0, 1) with a clipped to [-1, 1]; returns (x', reached_goal)."""
    a = jnp.clip(action, -1.0, 1.0)
    next_x = jnp.clip(x + a, 0.0, GOAL)
    return next_x, next_x >= GOAL


class Driving1D(Env):
    """Brax-style env: obs = [x], action = [distance], reward = reward_fn(obs, action)."""

    def __init__(self, start_noise: float = 0.0):
        self._start_noise = start_noise

    def reset(self, rng: jax.Array) -> State:
        x = jax.random.uniform(rng, (), minval=0.0, maxval=self._start_noise)
        obs = jnp.reshape(x, (1,))
        zero = jnp.zeros(())
        return State(pipeline_state=None, obs=obs, reward=zero, done=zero, metrics={}, info={})

    def step(self, state: State, action: jax.Array) -> State:
        action = jnp.clip(action, -1.0, 1.0)
        reward = reward_fn(state.obs, action)
        next_x, at_goal = transition(state.obs[0], action[0])
        return state.replace(obs=jnp.reshape(next_x, (1,)), reward=reward, done=at_goal.astype(jnp.float32))

    @property
    def observation_size(self) -> int:
        return 1

    @property
    def action_size(self) -> int:
        return 1

    @property
    def backend(self) -> str:
        return "jax"
