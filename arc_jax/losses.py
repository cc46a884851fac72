"""The losses of SAC and SARC, written as the math in SPEC section 2.

Notation: obs and next_obs are normalised; a~ ~ pi(.|s) by reparameterisation; `reward_fn(obs,
action) -> [B]` is the reward the agent imitates or maximises (the discriminator's, or a known
differentiable true reward). `critic_fn(params, obs, action) -> [2, B]` gives the twin critics.

SAC (critic = Q):  y = r + gamma (1 - done) (min Qtarg(s', a~') - alpha log pi(a~'|s'))
                   L_actor = mean[alpha log pi(a~|s) - min Q(s, a~)]
SARC (critic = C): y = gamma (1 - done) (r(s', a~') + min Ctarg(s', a~') - alpha log pi(a~'|s'))
                   L_actor = mean[alpha log pi(a~|s) - r(s, a~) - min C(s, a~)]
Naive-Diff (no critic): L_actor = mean[alpha log pi(a~|s) - r(s, a~)]
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from arc_jax.networks import squashed_sample

RewardFn = Callable[[jax.Array, jax.Array], jax.Array]
CriticFn = Callable[..., jax.Array]
PolicyFn = Callable[..., tuple[jax.Array, jax.Array]]


def sample_policy(policy_fn: PolicyFn, actor_params, obs: jax.Array, key: jax.Array):
    """a~ ~ pi(.|obs) and its log-prob: ([B, a], [B])."""
    mean, log_std = policy_fn(actor_params, obs)
    return squashed_sample(mean, log_std, key)


def q_target(
    reward: jax.Array,
    next_obs: jax.Array,
    done: jax.Array,
    next_action: jax.Array,
    next_log_prob: jax.Array,
    target_critic_params,
    critic_fn: CriticFn,
    alpha: jax.Array,
    gamma: float,
) -> jax.Array:
    """SAC's y [B]; `reward` is a constant here (stored or discriminator reward)."""
    next_q = jnp.min(critic_fn(target_critic_params, next_obs, next_action), axis=0)
    return reward + gamma * (1.0 - done) * (next_q - alpha * next_log_prob)


def c_target(
    next_obs: jax.Array,
    done: jax.Array,
    next_action: jax.Array,
    next_log_prob: jax.Array,
    target_critic_params,
    critic_fn: CriticFn,
    reward_fn: RewardFn,
    alpha: jax.Array,
    gamma: float,
) -> jax.Array:
    """SARC's y [B]: the residual critic counts only future rewards, so r enters at (s', a~')."""
    next_c = jnp.min(critic_fn(target_critic_params, next_obs, next_action), axis=0)
    next_reward = reward_fn(next_obs, next_action)
    return gamma * (1.0 - done) * (next_reward + next_c - alpha * next_log_prob)


def critic_regression_loss(critic_params, critic_fn: CriticFn, obs, action, target) -> jax.Array:
    """sum over the twins of mean (critic_i(s, a) - y)^2; y carries no gradient."""
    values = critic_fn(critic_params, obs, action)  # [2, B]
    return jnp.sum(jnp.mean(jnp.square(values - jax.lax.stop_gradient(target)[None]), axis=-1))


def actor_loss(
    actor_params,
    policy_fn: PolicyFn,
    obs: jax.Array,
    key: jax.Array,
    alpha: jax.Array,
    critic_params,
    critic_fn: CriticFn | None,
    reward_fn: RewardFn | None,
) -> tuple[jax.Array, dict]:
    """mean[alpha log pi(a~|s) - r(s, a~) - min critic(s, a~)], terms present as configured.

    The gradient reaches actor_params through a~ into the reward and the critics (and through
    log pi); the reward network and the critics are not updated by this loss, because only
    actor_params is differentiated.
    """
    action, log_prob = sample_policy(policy_fn, actor_params, obs, key)
    objective = jnp.zeros_like(log_prob)
    if reward_fn is not None:
        objective = objective + reward_fn(obs, action)
    if critic_fn is not None:
        objective = objective + jnp.min(critic_fn(critic_params, obs, action), axis=0)
    loss = jnp.mean(alpha * log_prob - objective)
    return loss, {"entropy": -jnp.mean(log_prob), "actor_objective": jnp.mean(objective)}


def alpha_loss(log_alpha: jax.Array, log_prob: jax.Array, target_entropy: float) -> jax.Array:
    """SAC's temperature loss: -log_alpha * (log pi + target_entropy), log pi held constant."""
    return -jnp.mean(log_alpha * jax.lax.stop_gradient(log_prob + target_entropy))
