"""Honest evaluation: the true environment return of a deterministic policy over fresh episodes."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
from brax.envs.base import Env


def rollout(
    env: Env,
    policy: Callable[[jax.Array], jax.Array],
    key: jax.Array,
    episodes: int,
    episode_length: int,
) -> dict[str, jax.Array]:
    """Run `episodes` fresh episodes in parallel for up to `episode_length` steps.

    policy: obs [E, o] -> action [E, a] (deterministic, e.g. tanh of the actor's mean).
    Returns returns [E] (true reward summed until termination or the time limit), and the first episode's actions [T, a], observations [T, o] and alive mask [T], and length0.
    """
    states = jax.vmap(env.reset)(jax.random.split(key, episodes))

    def step(carry, _):
        states, alive, total = carry
        obs = states.obs
        action = policy(obs)
        states = jax.vmap(env.step)(states, action)
        total = total + alive * states.reward
        trace = (action[0], obs[0], alive[0])
        alive = alive * (1.0 - states.done)
        return (states, alive, total), trace

    alive0 = jnp.ones((episodes,))
    (_, alive, total), (actions, observations, alive_trace) = jax.lax.scan(
        step, (states, alive0, jnp.zeros((episodes,))), None, length=episode_length
    )
    del alive
    return {
        "returns": total,
        "length0": jnp.sum(alive_trace),
        "actions": actions,
        "observations": observations,
        "alive": alive_trace,
    }
