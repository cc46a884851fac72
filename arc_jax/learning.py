"""Learning: the discriminator's step, the agent's step on the chosen reward, and BC's step.

Every function takes the run's `Parts` (arc_jax.build) and a `TrainState`, and returns the new
state and its metrics. `learn` is one iteration's learning: `loops` times {1 discriminator step,
1 agent step}. `reward_fn` and `learner_batch` are the one place the reward is chosen and scaled;
the learner (`Agent.rewards`) alone decides, from its critic kind, how it enters.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from arc_jax import bc
from arc_jax import buffer as replay
from arc_jax.build import Parts, TrainState, normalise
from arc_jax.types import Transition


def sample(parts: Parts, state: TrainState, key: jax.Array) -> Transition:
    """A replay batch of `batch_size`, obs and next_obs normalised."""
    batch = replay.sample(state.buffer, key, parts.cfg.batch_size)
    return batch.replace(obs=normalise(state, batch.obs), next_obs=normalise(state, batch.next_obs))


def expert_x(parts: Parts, state: TrainState, key: jax.Array) -> jax.Array:
    """`batch_size` expert (normalised obs, action) rows, [B, o + a]."""
    rows = jax.random.randint(key, (parts.cfg.batch_size,), 0, parts.expert_obs.shape[0])
    return jnp.concatenate([normalise(state, parts.expert_obs[rows]), parts.expert_actions[rows]], -1)


def disc_step(parts: Parts, state: TrainState, key: jax.Array):
    k_policy, k_expert, k_loss = jax.random.split(key, 3)
    policy = sample(parts, state, k_policy)
    policy_x = jnp.concatenate([policy.obs, policy.action], -1)
    disc, metrics = parts.disc.update(state.disc, expert_x(parts, state, k_expert), policy_x, k_loss)
    return state.replace(disc=disc), metrics


def reward_fn(parts: Parts, state: TrainState):
    """The reward the agent learns from, r(normalised obs [B, o], action [B, a]) -> [B], scaled by
    `reward_scale`; None for the stored env reward (`learner_batch` scales that one)."""
    scale = parts.cfg.reward_scale
    if parts.algo.reward_source == "disc":
        return parts.disc.reward_fn(state.disc, parts.transforms, scale, state.reward_id)
    if parts.algo.reward_source == "env_fn":
        true_reward = parts.spec.reward_fn
        return lambda obs, action: scale * true_reward(obs * state.obs_std + state.obs_mean, action)
    return None


def learner_batch(parts: Parts, state: TrainState, key: jax.Array):
    """A replay batch and the reward function for one agent step; the one place the reward is
    chosen and scaled (the learner decides, from its critic kind, how it enters)."""
    batch, fn = sample(parts, state, key), reward_fn(parts, state)
    if fn is None:
        batch = batch.replace(reward=parts.cfg.reward_scale * batch.reward)
    return batch, fn


def agent_step(parts: Parts, state: TrainState, key: jax.Array):
    k_batch, k_update = jax.random.split(key)
    batch, fn = learner_batch(parts, state, k_batch)
    agent, metrics = parts.agent.update(state.agent, batch, fn, k_update)
    return state.replace(agent=agent), metrics


def learn(parts: Parts, state: TrainState):
    """`loops` times {1 discriminator step, 1 agent step}; metrics averaged over the loops."""

    def one(state, key):
        k_disc, k_agent = jax.random.split(key)
        metrics = {}
        if parts.disc is not None:
            state, disc_metrics = disc_step(parts, state, k_disc)
            metrics.update(disc_metrics)
        state, agent_metrics = agent_step(parts, state, k_agent)
        metrics.update(agent_metrics)
        return state, metrics

    rng, key = jax.random.split(state.rng)
    state, metrics = jax.lax.scan(
        one, state.replace(rng=rng), jax.random.split(key, parts.cfg.loops), unroll=parts.cfg.loop_unroll
    )
    return state, jax.tree_util.tree_map(jnp.mean, metrics)


def pretrain_disc(parts: Parts, state: TrainState) -> TrainState:
    """`disc_pretrain_steps` discriminator steps (at the first training iteration)."""
    rng, key = jax.random.split(state.rng)
    state, _ = jax.lax.scan(
        functools.partial(disc_step, parts), state.replace(rng=rng),
        jax.random.split(key, parts.cfg.disc_pretrain_steps),
    )
    return state


def bc_step(parts: Parts, state: TrainState):
    """Behaviour cloning's iteration: one `Agent.bc_update` on expert rows of `bc_style`."""
    cfg = parts.cfg
    rng, key = jax.random.split(state.rng)
    rows = bc.batch_rows(cfg.bc_style, state.iterations, key, parts.expert_obs.shape[0], cfg.bc_batch_size)
    obs = normalise(state, parts.expert_obs[rows])
    agent, metrics = parts.agent.bc_update(state.agent, obs, parts.expert_actions[rows], key, cfg.bc_style)
    return state.replace(agent=agent, rng=rng), metrics
