"""Building a run: its settings checked, then the agent, the discriminator and the normaliser.

`build(spec, cfg, demos, transforms)` returns `Parts`, everything static about one run, which
acting (`arc_jax.acting`) and learning (`arc_jax.learning`) take explicitly; `init_state(parts,
key, reward_id)` is one member's initial `TrainState`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from arc_jax import bc
from arc_jax import buffer as replay
from arc_jax.ail import Discriminator, DiscState
from arc_jax.algorithms import Algorithm, get_algorithm
from arc_jax.config import ConfigError, TrainConfig
from arc_jax.demos import Demos, normaliser
from arc_jax.learner import Agent, AgentConfig, AgentState, make_agent
from arc_jax.networks import make_discriminator
from arc_jax.schedule import Schedule
from arc_jax.types import Transition


@struct.dataclass
class TrainState:
    agent: AgentState
    disc: DiscState | None
    buffer: replay.BufferState
    env_state: object  # brax State, leaves [num_envs (+ eval_rows), ...]: training envs, then evaluation's
    episode_step: jax.Array  # [num_envs] int32; -1: not started (a run's first iteration resets it)
    episode_return: jax.Array  # [num_envs]
    obs_mean: jax.Array  # [obs_dim]: the expert normaliser, fixed for the run
    obs_std: jax.Array  # [obs_dim]
    rng: jax.Array
    env_steps: jax.Array  # int32, over all envs
    iterations: jax.Array  # int32: completed iterations (or BC gradient steps)
    reward_id: jax.Array  # int32: this member's entry of Parts.transforms
    # The evaluation riding along a chunk (Parts.eval_rows > 0, else None): the actor evaluated (the
    # chunk's first), its episodes' returns, alive flags [eval_rows] and steps taken.
    eval_actor: object = None
    eval_return: jax.Array | None = None
    eval_alive: jax.Array | None = None
    eval_t: jax.Array | None = None


@dataclass(frozen=True, eq=False)
class Parts:
    """The built, static pieces of one run.

    transforms: the reward transforms of the members, for algorithms that differ only in their
    reward and run vmapped together (e.g. ('gail', 'f_max_rkl')); `transform` is the run's own.
    expert_obs, expert_actions: the demonstrations' pairs (imitation only, else None).
    eval_rows: the evaluation's episodes stepped beside the training envs (`cfg.eval_along` where a
    chunk holds an episode and the algorithm acts), else 0.
    """

    spec: object  # envs.registry.EnvSpec
    cfg: TrainConfig
    algo: Algorithm
    schedule: Schedule
    episode_length: int
    transform: str
    transforms: tuple[str, ...]
    agent: Agent
    disc: Discriminator | None
    obs_mean: jax.Array
    obs_std: jax.Array
    expert_obs: jax.Array | None
    expert_actions: jax.Array | None
    eval_rows: int = 0

    @property
    def env(self):
        return self.spec.env


def normalise(state: TrainState, obs: jax.Array) -> jax.Array:
    return (obs - state.obs_mean) / state.obs_std


def agent_config(cfg: TrainConfig, obs_size: int, action_size: int, critic: str) -> AgentConfig:
    """The learner's settings, all read from the run's TrainConfig."""
    return AgentConfig(
        obs_size=obs_size,
        action_size=action_size,
        critic=critic,
        hidden=tuple(cfg.hidden),
        activation=cfg.activation,
        actor_lr=cfg.actor_lr,
        critic_lr=cfg.critic_lr,
        alpha=cfg.alpha,
        learn_alpha=cfg.learn_alpha,
        target_entropy=cfg.target_entropy,
        gamma=cfg.gamma,
        polyak=cfg.polyak,
        critic_steps=cfg.critic_steps,
        critic_unroll=min(cfg.critic_unroll, cfg.critic_steps),
    )


def discriminator(cfg: TrainConfig, kind: str) -> Discriminator:
    """The discriminator of `kind` ('mlp' | 'resnet') with the run's settings."""
    net = make_discriminator(
        kind, cfg.disc_hidden, cfg.disc_activation, batch_norm=cfg.disc_bn != "none", blocks=cfg.disc_blocks,
        leaky_slope=cfg.disc_leaky_slope,
    )
    return Discriminator(
        net, lr=cfg.disc_lr, beta1=cfg.disc_beta1, gp_weight=cfg.gp_weight, bn_mode=cfg.disc_bn,
        logit_clip=cfg.logit_clip, gp_logit=cfg.gp_logit,
    )


def validate(spec, cfg: TrainConfig, algo: Algorithm, demos: Demos | None) -> None:
    """Every setting's own range (arc_jax/config.py), then what depends on the env and the demos."""
    cfg.validate()
    if algo.reward_source == "env_fn" and spec.reward_fn is None:
        raise ConfigError(
            f"algo '{algo.name}' needs a reward that is a differentiable function of (obs, action); "
            f"env '{spec.name}' has none (envs with one: driving1d, driving1d_fixed)"
        )
    if algo.imitation and demos is None:
        raise ConfigError(f"algo '{algo.name}' learns from demonstrations: give a demo file")
    if algo.learner == "bc":
        bc.check(cfg.bc_style, demos.transitions(cfg.expert_episodes)["obs"].shape[0], cfg.bc_batch_size)


def build(spec, cfg: TrainConfig, demos: Demos | None = None, transforms: Sequence[str] | None = None) -> Parts:
    """The run's parts: settings checked, expert pairs and normaliser, agent and discriminator."""
    algo = get_algorithm(cfg.algo)
    validate(spec, cfg, algo, demos)
    transform = cfg.reward_transform or algo.transform
    obs_dim, act_dim = spec.obs_size, spec.action_size
    mean, std, expert_obs, expert_actions = None, None, None, None
    if demos is not None and algo.imitation:
        expert = demos.transitions(cfg.expert_episodes)
        if cfg.normalise_obs:
            mean, std = normaliser(expert["obs"], cfg.obs_std_floor)
        expert_obs = jnp.asarray(expert["obs"])
        expert_actions = jnp.asarray(expert["actions"])
    if mean is None:
        mean, std = np.zeros(obs_dim, np.float32), np.ones(obs_dim, np.float32)
    schedule = Schedule.of(cfg, bc=algo.learner == "bc")
    episode_length = int(cfg.episode_length or spec.episode_length)
    chunk_env_steps = schedule.chunk_iterations * (cfg.train_every // cfg.num_envs)  # sequential, per env
    along = cfg.eval_along and algo.learner != "bc" and chunk_env_steps >= episode_length
    return Parts(
        spec=spec,
        cfg=cfg,
        algo=algo,
        schedule=schedule,
        episode_length=episode_length,
        transform=transform,
        transforms=tuple(transforms) if transforms else (transform,),
        agent=make_agent(agent_config(cfg, obs_dim, act_dim, algo.critic)),
        disc=None if algo.discriminator is None else discriminator(cfg, algo.discriminator),
        obs_mean=jnp.asarray(mean),
        obs_std=jnp.asarray(std),
        expert_obs=expert_obs,
        expert_actions=expert_actions,
        eval_rows=cfg.eval_episodes * (2 if cfg.eval_sampled else 1) if along else 0,
    )


def init_state(parts: Parts, key: jax.Array, reward_id: jax.Array) -> TrainState:
    """One member's initial state (unbatched); `Trainer.init` vmaps it over the members."""
    k_agent, k_disc, k_env, k_rng = jax.random.split(key, 4)
    agent = parts.agent.init(k_agent)
    obs_dim, act_dim = parts.spec.obs_size, parts.spec.action_size
    example = Transition(
        obs=jnp.zeros(obs_dim), action=jnp.zeros(act_dim), reward=jnp.zeros(()),
        next_obs=jnp.zeros(obs_dim), done=jnp.zeros(()),
    )
    capacity = 1 if parts.algo.learner == "bc" else parts.cfg.replay_size
    n, e = parts.cfg.num_envs, parts.eval_rows
    # Placeholders of the env states' shapes: every training env starts (episode_step -1) from the
    # first iteration's fresh reset states, the evaluation's rows at each chunk's first iteration, so
    # the initialisation holds no physics to compile.
    shapes = jax.eval_shape(parts.env.reset, k_env)
    env_state = jax.tree_util.tree_map(lambda x: jnp.zeros((n + e,) + x.shape, x.dtype), shapes)
    along = {} if e == 0 else {
        "eval_actor": jax.tree_util.tree_map(jnp.zeros_like, agent.actor_params),
        "eval_return": jnp.zeros((e,)),
        "eval_alive": jnp.zeros((e,)),
        "eval_t": jnp.zeros((), jnp.int32),
    }
    return TrainState(
        agent=agent,
        disc=None if parts.disc is None else parts.disc.init(k_disc, obs_dim + act_dim),
        buffer=replay.init(capacity, example),
        env_state=env_state,
        episode_step=jnp.full((n,), -1, jnp.int32),
        episode_return=jnp.zeros((n,)),
        obs_mean=parts.obs_mean,
        obs_std=parts.obs_std,
        rng=k_rng,
        env_steps=jnp.zeros((), jnp.int32),
        iterations=jnp.zeros((), jnp.int32),
        reward_id=reward_id,
        **along,
    )
