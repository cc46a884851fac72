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
    action_key: jax.Array | None = None,
) -> dict[str, jax.Array]:
    """Run `episodes` fresh episodes in parallel for up to `episode_length` steps.

    policy: obs [E, o] -> action [E, a] (deterministic, e.g. tanh of the actor's mean); with
    `action_key`, (obs, key) -> action (sampled), step t's key fold_in(action_key, t).
    Returns returns [E] (true reward summed until termination or the time limit), and the first
    episode's actions [T, a], observations [T, o], and alive mask [T] (zeros after its end).

    The rollout is a `lax.while_loop` that stops once every episode has ended: the steps it skips
    would add nothing to any return, so the returns are exactly those of the full-length rollout.
    Vmapped (over seeds), it runs until the last episode of every seed has ended.
    """
    if action_key is None:
        act = lambda obs, t: policy(obs)
    else:
        act = lambda obs, t: policy(obs, jax.random.fold_in(action_key, t))
    states = jax.vmap(env.reset)(jax.random.split(key, episodes))
    action_shape = jax.eval_shape(lambda obs: act(obs, 0), states.obs)
    trace = (
        jnp.zeros((episode_length,) + action_shape.shape[1:], action_shape.dtype),
        jnp.zeros((episode_length,) + states.obs.shape[1:], states.obs.dtype),
        jnp.zeros((episode_length,), jnp.float32),
    )

    def running(carry):
        t, _, alive, _, _ = carry
        return (t < episode_length) & jnp.any(alive > 0)

    def step(carry):
        t, states, alive, total, (actions, observations, alive_trace) = carry
        obs = states.obs
        action = act(obs, t)
        trace = (actions.at[t].set(action[0]), observations.at[t].set(obs[0]), alive_trace.at[t].set(alive[0]))
        states = jax.vmap(env.step)(states, action)
        total = total + alive * states.reward
        alive = alive * (1.0 - states.done)
        return t + 1, states, alive, total, trace

    carry = (jnp.zeros((), jnp.int32), states, jnp.ones((episodes,)), jnp.zeros((episodes,)), trace)
    _, _, _, total, (actions, observations, alive_trace) = jax.lax.while_loop(running, step, carry)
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
