"""The actor-critic learner: SAC (critic Q), SARC (critic C) and Naive-Diff (no critic) as data.

One immutable `AgentState`; `Agent.update(state, batch, reward_fn, key)` is one agent step:
`critic_steps` critic steps on the batch, one actor step, an optional temperature step, then
Polyak averaging of the target critics (the parts are the module functions `critic_steps`,
`actor_step` and `alpha_step`). `Agent.bc_update` is behaviour cloning's step on the same
actor. The three variants differ only in `AgentConfig.critic`, and `Agent.rewards` is the one
place where that decides how the reward enters:

| variant    | critic | reward in the critic target      | reward in the actor loss          |
| ---------- | ------ | -------------------------------- | --------------------------------- |
| SAC        | "q"    | r(s, a) of the batch, a constant | none                              |
| SARC       | "c"    | reward_fn(s', a~'), no gradient  | reward_fn(s, a~), differentiated  |
| Naive-Diff | "none" | (no critic)                      | reward_fn(s, a~), differentiated  |

The critic targets of one agent step depend on the actor and the target critics only, which stay
fixed over its `critic_steps` steps: all of them are computed at once, one batched pass over the
step's fresh a~' samples, before the critic steps (the same numbers as computing each in turn).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import optax
from flax import struct

from arc_jax import bc, losses
from arc_jax.networks import Actor, TwinCritic, deterministic_action, squashed_sample
from arc_jax.types import Transition

CRITIC_KINDS = ("q", "c", "none")


@dataclass(frozen=True)
class AgentConfig:
    obs_size: int
    action_size: int
    critic: str = "q"  # "q" (SAC) | "c" (SARC) | "none" (Naive-Diff)
    hidden: tuple[int, ...] = (256, 256)
    activation: str = "relu"
    actor_lr: float = 1e-3
    critic_lr: float = 1e-3
    alpha: float = 0.2  # initial (or fixed) entropy weight
    learn_alpha: bool = False
    target_entropy: float | None = None  # default -action_size
    alpha_lr: float = 3e-4
    gamma: float = 0.99
    polyak: float = 0.995
    critic_steps: int = 1  # critic steps per actor step (SARC: 10 in the paper)
    critic_unroll: int = 1  # lax.scan unroll of the critic steps (speed only)

    def __post_init__(self):
        if self.critic not in CRITIC_KINDS:
            raise ValueError(f"unknown critic '{self.critic}'; choose one of {CRITIC_KINDS}")
        if self.critic_steps < 1:
            raise ValueError("critic_steps must be >= 1")

    @property
    def differentiates_reward(self) -> bool:
        """Whether the actor's loss contains r(s, a~) (SARC and Naive-Diff) or not (SAC)."""
        return self.critic != "q"


@struct.dataclass
class AgentState:
    actor_params: dict
    critic_params: dict
    target_critic_params: dict
    actor_opt_state: optax.OptState
    critic_opt_state: optax.OptState
    log_alpha: jax.Array
    alpha_opt_state: optax.OptState
    steps: jax.Array  # actor steps taken


@dataclass(frozen=True)
class Agent:
    config: AgentConfig
    actor: Actor
    critic: TwinCritic
    actor_opt: optax.GradientTransformation
    critic_opt: optax.GradientTransformation
    alpha_opt: optax.GradientTransformation

    # -- networks as functions --------------------------------------------------------------
    def policy_fn(self, actor_params, obs):
        return self.actor.apply(actor_params, obs)

    def critic_fn(self, critic_params, obs, action):
        return self.critic.apply(critic_params, obs, action)

    def act(self, actor_params, obs: jax.Array, key: jax.Array) -> jax.Array:
        """Stochastic action for acting in the env. obs [B, o] -> [B, a]."""
        mean, log_std = self.policy_fn(actor_params, obs)
        return squashed_sample(mean, log_std, key)[0]

    def act_deterministic(self, actor_params, obs: jax.Array) -> jax.Array:
        return deterministic_action(self.policy_fn(actor_params, obs)[0])

    # -- state -----------------------------------------------------------------------------
    def init(self, key: jax.Array) -> AgentState:
        k_actor, k_critic = jax.random.split(key)
        obs = jnp.zeros((1, self.config.obs_size))
        action = jnp.zeros((1, self.config.action_size))
        actor_params = self.actor.init(k_actor, obs)
        critic_params = self.critic.init(k_critic, obs, action)
        log_alpha = jnp.log(jnp.asarray(self.config.alpha, jnp.float32))
        return AgentState(
            actor_params=actor_params,
            critic_params=critic_params,
            target_critic_params=critic_params,
            actor_opt_state=self.actor_opt.init(actor_params),
            critic_opt_state=self.critic_opt.init(critic_params),
            log_alpha=log_alpha,
            alpha_opt_state=self.alpha_opt.init(log_alpha),
            steps=jnp.zeros((), jnp.int32),
        )

    # -- one agent step --------------------------------------------------------------------
    def update(
        self,
        state: AgentState,
        batch: Transition,
        reward_fn: Callable[[jax.Array, jax.Array], jax.Array] | None,
        key: jax.Array,
    ) -> tuple[AgentState, dict]:
        """critic_steps critic steps, one actor step, alpha step, Polyak.

        batch: normalised obs/next_obs [B, o], action [B, a], reward [B] (the stored, scaled reward;
        read only when reward_fn is None), done [B].
        reward_fn: (normalised obs [B, o], action [B, a]) -> [B], or None for the stored reward;
        required for SARC and Naive-Diff.
        """
        cfg = self.config
        batch, reward_fn = self.rewards(batch, reward_fn)
        alpha = jnp.exp(state.log_alpha)
        k_critic, k_actor = jax.random.split(key)
        metrics = {}
        if cfg.critic != "none":
            state, critic_metrics = critic_steps(self, state, batch, reward_fn, alpha, k_critic)
            metrics.update(critic_metrics)
        state, actor_metrics = actor_step(self, state, batch, reward_fn, alpha, k_actor)
        metrics.update(actor_metrics)
        if cfg.learn_alpha:
            state = alpha_step(self, state, -actor_metrics["entropy"])
        if cfg.critic != "none":
            target = optax.incremental_update(state.critic_params, state.target_critic_params, 1.0 - cfg.polyak)
            state = state.replace(target_critic_params=target)
        return state.replace(steps=state.steps + 1), metrics

    def rewards(self, batch: Transition, reward_fn) -> tuple[Transition, Callable | None]:
        """Where the reward enters, decided by the critic kind alone.

        "q": the batch's reward is r(s, a), held constant (reward_fn at the batch's pairs, no
        gradient; or the stored reward), and the actor's loss has no reward term. "c", "none": the
        reward is reward_fn itself, differentiated by the actor (and taken at (s', a~') by "c").
        Returns the batch for the critic and the actor's reward function (None for "q").
        """
        if not self.config.differentiates_reward:
            if reward_fn is not None:
                batch = batch.replace(reward=jax.lax.stop_gradient(reward_fn(batch.obs, batch.action)))
            return batch, None
        if reward_fn is None:
            raise ValueError(f"critic '{self.config.critic}' needs a differentiable reward_fn")
        return batch, reward_fn

    def bc_update(
        self, state: AgentState, obs: jax.Array, target_action: jax.Array, key: jax.Array, style: str = "mean"
    ) -> tuple[AgentState, dict]:
        """Behaviour cloning's step: the actor's Adam (`actor_lr`) on `arc_jax.bc.loss` of `style`.

        obs: normalised [B, o]; target_action: the expert's [B, a]; key: the sampled action's
        noise (style 'reference').
        """

        def loss(params):
            return bc.loss(style, self.policy_fn, params, obs, target_action, key)

        value, grads = jax.value_and_grad(loss)(state.actor_params)
        params, opt_state = _apply(self.actor_opt, grads, state.actor_opt_state, state.actor_params)
        return state.replace(actor_params=params, actor_opt_state=opt_state, steps=state.steps + 1), {"bc_loss": value}

    def critic_target(self, state: AgentState, batch: Transition, reward_fn, alpha, key) -> jax.Array:
        """y [B] for the configured critic, with a fresh a~' ~ pi(.|s')."""
        cfg = self.config
        next_action, next_log_prob = losses.sample_policy(self.policy_fn, state.actor_params, batch.next_obs, key)
        if cfg.critic == "q":
            return losses.q_target(
                batch.reward, batch.next_obs, batch.done, next_action, next_log_prob,
                state.target_critic_params, self.critic_fn, alpha, cfg.gamma,
            )
        return losses.c_target(
            batch.next_obs, batch.done, next_action, next_log_prob,
            state.target_critic_params, self.critic_fn, reward_fn, alpha, cfg.gamma,
        )


# -- the parts of one agent step, on the agent's networks and optimisers -----------------------
def _apply(opt: optax.GradientTransformation, grads, opt_state, params):
    """One optimiser step: (new params, new optimiser state)."""
    updates, opt_state = opt.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state


def critic_steps(agent: Agent, state: AgentState, batch: Transition, reward_fn, alpha, key):
    """`critic_steps` regression steps of the twin critic, on targets computed all at once."""
    keys = jax.random.split(key, agent.config.critic_steps)
    # [critic_steps, B]: each step's y with its own a~' ~ pi(.|s'), in one batched pass.
    targets = jax.vmap(lambda k: agent.critic_target(state, batch, reward_fn, alpha, k))(keys)

    def one_step(carry, target):
        params, opt_state = carry
        loss, grads = jax.value_and_grad(losses.critic_regression_loss)(
            params, agent.critic_fn, batch.obs, batch.action, target
        )
        return _apply(agent.critic_opt, grads, opt_state, params), (loss, jnp.mean(target))

    (params, opt_state), (loss, target_mean) = jax.lax.scan(
        one_step, (state.critic_params, state.critic_opt_state), targets, unroll=agent.config.critic_unroll
    )
    state = state.replace(critic_params=params, critic_opt_state=opt_state)
    return state, {"critic_loss": loss[-1], "critic_target": target_mean[-1]}


def actor_step(agent: Agent, state: AgentState, batch: Transition, reward_fn, alpha, key):
    """One actor step on `losses.actor_loss` (critic and reward terms as the critic kind gives)."""
    critic_fn = None if agent.config.critic == "none" else agent.critic_fn

    def loss(actor_params):
        return losses.actor_loss(
            actor_params, agent.policy_fn, batch.obs, key, alpha, state.critic_params, critic_fn, reward_fn,
        )

    (actor_loss, aux), grads = jax.value_and_grad(loss, has_aux=True)(state.actor_params)
    params, opt_state = _apply(agent.actor_opt, grads, state.actor_opt_state, state.actor_params)
    state = state.replace(actor_params=params, actor_opt_state=opt_state)
    return state, {"actor_loss": actor_loss, "alpha": alpha, **aux}


def alpha_step(agent: Agent, state: AgentState, log_prob: jax.Array) -> AgentState:
    """One temperature step towards `target_entropy` (default -action_size)."""
    cfg = agent.config
    target_entropy = -float(cfg.action_size) if cfg.target_entropy is None else cfg.target_entropy
    g = jax.grad(losses.alpha_loss)(state.log_alpha, log_prob, target_entropy)
    log_alpha, opt_state = _apply(agent.alpha_opt, g, state.alpha_opt_state, state.log_alpha)
    return state.replace(log_alpha=log_alpha, alpha_opt_state=opt_state)


def make_agent(config: AgentConfig) -> Agent:
    return Agent(
        config=config,
        actor=Actor(config.action_size, tuple(config.hidden), config.activation),
        critic=TwinCritic(tuple(config.hidden), config.activation),
        actor_opt=optax.adam(config.actor_lr),
        critic_opt=optax.adam(config.critic_lr),
        alpha_opt=optax.adam(config.alpha_lr),
    )
