"""The 1D driving toy of the paper's appendix D.2, behind Brax's `Env` interface.

State x in [0, 1], start x = 0, goal x = 1. Action a in [-1, 1] is the distance driven in one
step (the appendix gives no dynamics; we take x' = clip(x + a, 0, 1)). The episode ends
(terminal, done = 1) when the car reaches the goal, or is cut by the time limit (not terminal).

The expert drives fast far from the goal and slows down near it:
    expert(x) = 0.1 * (1 - x) + 0.1
and the reward is the imitation reward of Listing 1:
    r(x, a) = -100 * (a - expert(x))^2
which is a differentiable function of (obs, action): SARC can use it directly.

Two registered variants (envs/registry.py):

- `driving1d` (the SPEC's toy, `terminate_at_goal=True`, horizon 50): reaching the goal is terminal.
  The analyses and the SARC/SAC tests use it with its true reward.
- `driving1d_fixed` (`terminate_at_goal=False`, horizon FIXED_HORIZON = 12): for adversarial imitation.
  Reaching the goal is not terminal; the clip keeps the car at x = 1 (the expert keeps driving
  0.1 there) until the time limit, so every expert and agent episode has the same length.

Why a second variant: with termination, GAIL's reward log D(s, a) is negative at every step, so a
shorter episode earns more and every GAIL-family learner is paid to reach the goal as fast as
possible (ARC-GAIL learned a ~ 1, goal in 2 steps, action error 0.83). This is the termination
(survival) bias of Kostrikov et al. 2019 (DAC); the standard fixes are absorbing states or a fixed
horizon, and the fixed horizon is the simpler one here because the goal is a fixed point of the
dynamics (x = 1 under any a >= 0): "staying at the goal" already is an absorbing state, visible to
the discriminator as (x = 1, a = 0.1).
Why horizon 12 rather than 50 (measured, ARC-GAIL, TOY_SETTINGS with disc_bn='running', 2 seeds):
the expert reaches the goal in 7 steps, so with 50 steps 86% of the expert's occupancy is the single
point (1, 0.1) and the approach profile is 14% of the data; with 5000 env steps ARC-GAIL's error on
the approach steps stayed at 0.13 - 0.44 (10000 steps: 0.07 - 0.16). With 12 steps (7 approach, 5 at
the goal) it is 0.006 - 0.03 over 4 seeds, and GAIL's 0.5 - 0.8.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

GOAL = 1.0
GAIN = 0.1
HORIZON = 50
FIXED_HORIZON = 12  # driving1d_fixed: 7 expert steps to the goal, 5 at it (see the module docstring)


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
    """Brax-style env: obs = [x], action = [distance], reward = reward_fn(obs, action).

    terminate_at_goal: True (the SPEC's toy, env name `driving1d`): reaching the goal is terminal.
      False (`driving1d_fixed`): never terminal; the car stays at the goal until the time limit.
    """

    def __init__(self, start_noise: float = 0.0, terminate_at_goal: bool = True):
        self._start_noise = start_noise
        self._terminate_at_goal = terminate_at_goal

    def reset(self, rng: jax.Array) -> State:
        x = jax.random.uniform(rng, (), minval=0.0, maxval=self._start_noise)
        obs = jnp.reshape(x, (1,))
        zero = jnp.zeros(())
        return State(pipeline_state=None, obs=obs, reward=zero, done=zero, metrics={}, info={})

    def step(self, state: State, action: jax.Array) -> State:
        action = jnp.clip(action, -1.0, 1.0)
        reward = reward_fn(state.obs, action)
        next_x, at_goal = transition(state.obs[0], action[0])
        done = at_goal.astype(jnp.float32) if self._terminate_at_goal else jnp.zeros(())
        return state.replace(obs=jnp.reshape(next_x, (1,)), reward=reward, done=done)

    @property
    def observation_size(self) -> int:
        return 1

    @property
    def action_size(self) -> int:
        return 1

    @property
    def backend(self) -> str:
        return "jax"
