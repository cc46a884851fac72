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


def act(parts: Parts, state: TrainState, random_actions: jax.Array, along=None):
    """`train_every / num_envs` vectorised env steps; transitions go into the buffer at once.

    random_actions: a bool scalar, uniform actions instead of the policy's (warm-up). One fresh
    reset state per env is drawn per iteration (not per step, which would add a vectorised reset to
    every env step) and used by any env whose episode ends during the iteration. Returns the state and
    {"train_return_sum", "train_episodes", "train_terminals"} of the episodes that ended: their
    returns' sum, their count, and how many of them ended by the env's termination (a stored
    terminal) rather than at the time limit.

    along: (start, eval_key, active) when the evaluation rides along (`Parts.eval_rows` > 0). `start`
    (a bool scalar) begins its episodes with the current actor, from the starts
    `arc_jax.evaluate.rollout` would draw with `eval_key`; every env step then steps them too, with
    the deterministic policy (and, with `cfg.eval_sampled`, as many more from the same starts with the
    sampled policy), in the same vectorised env step as the training envs, summing their true rewards
    until they end or reach the episode length. They never enter the buffer and are never reset in
    between. `active` False (an iteration past the chunk's stop): only the evaluation advances; the
    training envs, buffer, counters and rng stay as they were.
    """
    cfg, env = parts.cfg, parts.env
    n, e = cfg.num_envs, parts.eval_rows
    n_steps = cfg.train_every // n
    act_dim = parts.spec.action_size
    rng, k_steps, k_reset = jax.random.split(state.rng, 3)
    reset_keys = jax.random.split(k_reset, n)
    env_state, evaluation = state.env_state, {}
    if e:
        start, eval_key, active = along
        # Those of the sampled policy (cfg.eval_sampled: the second half of the rows) from the same starts.
        starts = jax.random.split(eval_key, cfg.eval_episodes)
        reset_keys = jnp.concatenate([reset_keys, starts, starts] if cfg.eval_sampled else [reset_keys, starts])
    fresh = jax.vmap(env.reset)(reset_keys)
    # Envs not started yet (episode_step -1: the run's first iteration) start from `fresh`, and so do
    # the evaluation's rows at its start.
    starting = state.episode_step < 0
    env_state = tree_where(jnp.concatenate([starting, jnp.full((e,), start)]) if e else starting, fresh, env_state)
    episode_step = jnp.maximum(state.episode_step, 0)
    if e:
        eval_actor = jax.tree_util.tree_map(lambda new, old: jnp.where(start, new, old),
                                            state.agent.actor_params, state.eval_actor)
        evaluation = {"eval_return": jnp.where(start, 0.0, state.eval_return),
                      "eval_alive": jnp.where(start, 1.0, state.eval_alive),
                      "eval_t": jnp.where(start, 0, state.eval_t)}
        never_reset = jnp.zeros((e,), bool)

    def env_step(carry, key):
        env_state, episode_step, episode_return, evaluation = carry
        obs = env_state.obs[:n]
        uniform = jax.random.uniform(key, (n, act_dim), minval=-1.0, maxval=1.0)
        policy = parts.agent.act(state.agent.actor_params, normalise(state, obs), key)
        action = jnp.where(random_actions, uniform, policy)
        actions = action
        if e:
            d = cfg.eval_episodes
            evaluated = parts.agent.act_deterministic(eval_actor, normalise(state, env_state.obs[n:n + d]))
            if cfg.eval_sampled:
                obs_sampled = normalise(state, env_state.obs[n + d:])
                sampled = parts.agent.act(eval_actor, obs_sampled, jax.random.fold_in(key, 1))
                evaluated = jnp.concatenate([evaluated, sampled])
            actions = jnp.concatenate([action, evaluated])
        next_state = jax.vmap(env.step)(env_state, actions)
        reward = next_state.reward[:n]
        terminal = next_state.done[:n] if cfg.train_terminations else jnp.zeros_like(reward)
        episode_step = episode_step + 1
        episode_return = episode_return + reward
        # A time-limit end is not a terminal: it is stored with done = 0 and only resets.
        terminated = terminal > 0
        ended = terminated | (episode_step >= parts.episode_length)
        transition = Transition(obs, action, reward, next_state.obs[:n], terminal)
        env_state = tree_where(jnp.concatenate([ended, never_reset]) if e else ended, fresh, next_state)
        finished = (jnp.sum(jnp.where(ended, episode_return, 0.0)), jnp.sum(ended), jnp.sum(terminated))
        episode_step = jnp.where(ended, 0, episode_step)
        episode_return = jnp.where(ended, 0.0, episode_return)
        if e:
            evaluation = _evaluation_step(parts, evaluation, next_state.reward[n:], next_state.done[n:])
        return (env_state, episode_step, episode_return, evaluation), (transition, finished)

    carry = (env_state, episode_step, state.episode_return, evaluation)
    carry, (transitions, (return_sum, count, terminals)) = jax.lax.scan(env_step, carry,
                                                                         jax.random.split(k_steps, n_steps))
    ends = {"train_return_sum": jnp.sum(return_sum), "train_episodes": jnp.sum(count),
            "train_terminals": jnp.sum(terminals)}
    flat = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), transitions)
    acted = {"env_state": carry[0], "episode_step": carry[1], "episode_return": carry[2], "rng": rng,
             "env_steps": state.env_steps + cfg.train_every}
    if not e:
        return state.replace(buffer=replay.add(state.buffer, flat), **acted), ends
    # Past the stop the training part is kept (the buffer by a branch: no copy of it), the rest stepped.
    buffer = jax.lax.cond(active, lambda b: replay.add(b, flat), lambda b: b, state.buffer)
    kept = {k: jax.tree_util.tree_map(lambda new, old: jnp.where(active, new, old), v, getattr(state, k))
            for k, v in acted.items() if k != "env_state"}
    training_rows = (jnp.arange(n + e) < n) & ~active
    env_state = tree_where(training_rows, state.env_state, carry[0])
    state = state.replace(buffer=buffer, env_state=env_state, eval_actor=eval_actor, **kept, **carry[3])
    return state, ends


def _evaluation_step(parts: Parts, evaluation: dict, reward: jax.Array, done: jax.Array) -> dict:
    """One step of the riding-along episodes: the rewards of those alive within the episode length
    (as `arc_jax.evaluate.rollout` sums them), then termination."""
    live = evaluation["eval_alive"] * (evaluation["eval_t"] < parts.episode_length)
    return {"eval_return": evaluation["eval_return"] + jnp.where(live > 0, reward, 0.0),
            "eval_alive": live * (1.0 - done), "eval_t": evaluation["eval_t"] + 1}
