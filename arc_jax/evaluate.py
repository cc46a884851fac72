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
    Returns returns [E] (true reward summed until termination or the time limit), and the first
    episode's actions [T, a], observations [T, o], and alive mask [T].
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
        "actions": actions,
        "observations": observations,
        "alive": alive_trace,
    }


def record(
    env: Env,
    policy: Callable[[jax.Array, jax.Array], jax.Array],
    key: jax.Array,
    episodes: int,
    episode_length: int,
) -> dict[str, jax.Array]:
    """Record `episodes` full trajectories in the demo format's layout (arc_jax.demos).

    policy: (obs [E, o], key) -> action [E, a]. Steps after a termination are padding
    (`lengths` says how many are valid). Returns obs/actions/next_obs [E, T, .], dones [E, T],
    returns [E], lengths [E].
    """
    k_reset, k_act = jax.random.split(key)
    states = jax.vmap(env.reset)(jax.random.split(k_reset, episodes))

    def step(carry, k):
        states, alive = carry
        obs = states.obs
        action = policy(obs, k)
        states = jax.vmap(env.step)(states, action)
        out = (obs, action, states.obs, states.done * alive, states.reward * alive, alive)
        return (states, alive * (1.0 - states.done)), out

    _, (obs, actions, next_obs, dones, rewards, alive) = jax.lax.scan(
        step, (states, jnp.ones((episodes,))), jax.random.split(k_act, episode_length)
    )
    swap = lambda x: jnp.swapaxes(x, 0, 1)
    return {
        "obs": swap(obs),
        "actions": swap(actions),
        "next_obs": swap(next_obs),
        "dones": swap(dones),
        "returns": jnp.sum(rewards, axis=0),
        "lengths": jnp.sum(alive, axis=0).astype(jnp.int32),
    }
