"""Acting: one iteration's vectorised env steps, their transitions inserted into the buffer."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from arc_jax import buffer as replay
from arc_jax.build import Parts, TrainState, normalise
from arc_jax.types import Transition


def tree_where(cond: jax.Array, a, b):
    """Per-env select between two pytrees whose leaves have a leading [num_envs] axis."""

    def pick(x, y):
        c = jnp.reshape(cond, cond.shape + (1,) * (x.ndim - cond.ndim))
        return jnp.where(c, x, y)

    return jax.tree_util.tree_map(pick, a, b)


def act(parts: Parts, state: TrainState, random_actions: jax.Array):
    """`train_every / num_envs` vectorised env steps; transitions go into the buffer at once.

    random_actions: a bool scalar, uniform actions instead of the policy's (warm-up). One fresh
    reset state per env is drawn per iteration (not per step: an MJX reset costs about a step)
    and used by any env whose episode ends during the iteration. Returns the state and
    {"train_return_sum", "train_episodes"} of the episodes that ended.
    """
    cfg, env = parts.cfg, parts.env
    n_steps = cfg.train_every // cfg.num_envs
    act_dim = parts.spec.action_size
    rng, k_steps, k_reset = jax.random.split(state.rng, 3)
    fresh = jax.vmap(env.reset)(jax.random.split(k_reset, cfg.num_envs))

    def env_step(carry, key):
        env_state, episode_step, episode_return = carry
        obs = env_state.obs
        uniform = jax.random.uniform(key, (cfg.num_envs, act_dim), minval=-1.0, maxval=1.0)
        policy = parts.agent.act(state.agent.actor_params, normalise(state, obs), key)
        action = jnp.where(random_actions, uniform, policy)
        next_state = jax.vmap(env.step)(env_state, action)
        episode_step = episode_step + 1
        episode_return = episode_return + next_state.reward
        terminal = next_state.done
        # A time-limit end is not a terminal: it is stored with done = 0 and only resets.
        ended = (terminal > 0) | (episode_step >= parts.episode_length)
        transition = Transition(obs, action, next_state.reward, next_state.obs, terminal)
        env_state = tree_where(ended, fresh, next_state)
        finished = (jnp.sum(jnp.where(ended, episode_return, 0.0)), jnp.sum(ended))
        episode_step = jnp.where(ended, 0, episode_step)
        episode_return = jnp.where(ended, 0.0, episode_return)
        return (env_state, episode_step, episode_return), (transition, finished)

    carry = (state.env_state, state.episode_step, state.episode_return)
    carry, (transitions, (return_sum, count)) = jax.lax.scan(env_step, carry, jax.random.split(k_steps, n_steps))
    flat = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), transitions)
    state = state.replace(
        env_state=carry[0],
        episode_step=carry[1],
        episode_return=carry[2],
        buffer=replay.add(state.buffer, flat),
        rng=rng,
        env_steps=state.env_steps + cfg.train_every,
    )
    return state, {"train_return_sum": jnp.sum(return_sum), "train_episodes": jnp.sum(count)}
