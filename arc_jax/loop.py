"""The fused training loop: act -> insert -> discriminator and agent steps, jitted, scanned, vmapped.

The schedule (`arc_jax.schedule`) cuts a run into chunks of one fixed length, the evaluation
interval. A chunk is one compiled program: a `lax.scan` over its iterations, vmapped over seeds
(or over algorithm x seed members that share a learner), with the state donated. The host only
sees the state between chunks, for evaluation, logging and checkpoints.

    trainer = Trainer(spec, cfg, demos)
    state = trainer.init(seeds=[0, 1, 2])           # a TrainState with a leading [members] axis
    for first, stop in trainer.schedule.chunks(0):
        state, metrics = trainer.chunk(state, first, stop)
        returns = trainer.evaluate(state, key)["returns"]

Which part of an iteration runs (warm-up acting only, the discriminator's pre-training at the first
training iteration, acting and learning, or nothing past `stop`) is chosen by `lax.cond` on the
iteration index. The index is the same for every member and is not vmapped, so each cond stays a
branch (members never pay for both sides) and every chunk, whatever its part of the schedule, is
the same program: a run compiles one training program, one evaluation and one initialisation.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from arc_jax import bc
from arc_jax import buffer as replay
from arc_jax.ail import Discriminator, DiscState
from arc_jax.algorithms import get_algorithm
from arc_jax.config import ConfigError, TrainConfig
from arc_jax.demos import Demos, normaliser
from arc_jax.evaluate import rollout
from arc_jax.learner import AgentConfig, AgentState, make_agent
from arc_jax.networks import make_discriminator
from arc_jax.schedule import Schedule
from arc_jax.types import Transition


@struct.dataclass
class TrainState:
    agent: AgentState
    disc: DiscState | None
    buffer: replay.BufferState
    env_state: object  # brax State, leaves [num_envs, ...]
    episode_step: jax.Array  # [num_envs] int32
    episode_return: jax.Array  # [num_envs]
    obs_mean: jax.Array  # [obs_dim]: the expert normaliser, fixed for the run
    obs_std: jax.Array  # [obs_dim]
    rng: jax.Array
    env_steps: jax.Array  # int32, over all envs
    iterations: jax.Array  # int32: completed iterations (or BC gradient steps)
    reward_id: jax.Array  # int32: this member's entry of Trainer.transforms


def _tree_where(cond: jax.Array, a, b):
    """Per-env select between two pytrees whose leaves have a leading [num_envs] axis."""

    def pick(x, y):
        c = jnp.reshape(cond, cond.shape + (1,) * (x.ndim - cond.ndim))
        return jnp.where(c, x, y)

    return jax.tree_util.tree_map(pick, a, b)


def _zeros_like_shapes(tree):
    return jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), tree)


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


class Trainer:
    """Everything static about one run (env, algorithm, settings, demos) and its compiled programs.

    transforms: the reward transforms of the members, for algorithms that differ only in their
    reward and run vmapped together (e.g. ('gail', 'f_max_rkl')); `init` takes one per seed.
    """

    def __init__(self, spec, cfg: TrainConfig, demos: Demos | None = None, transforms: Sequence[str] | None = None):
        self.spec = spec
        self.cfg = cfg
        self.algo = get_algorithm(cfg.algo)
        self.env = spec.env
        self.episode_length = int(cfg.episode_length or spec.episode_length)
        self.trace_count = 0  # incremented each time a chunk is traced (tests use it)
        self.compile_s = 0.0  # seconds spent compiling this trainer's programs
        self._validate(demos)
        self.schedule = Schedule.of(cfg, bc=self.algo.learner == "bc")
        self.transform = cfg.reward_transform or self.algo.transform
        self.transforms = tuple(transforms) if transforms else (self.transform,)

        obs_dim, act_dim = spec.obs_size, spec.action_size
        mean, std, self.expert_obs, self.expert_actions = None, None, None, None
        if demos is not None and self.algo.imitation:
            expert = demos.transitions(cfg.expert_episodes)
            if cfg.normalise_obs:
                mean, std = normaliser(expert["obs"], cfg.obs_std_floor)
            self.expert_obs = jnp.asarray(expert["obs"])
            self.expert_actions = jnp.asarray(expert["actions"])
        if mean is None:
            mean, std = np.zeros(obs_dim, np.float32), np.ones(obs_dim, np.float32)
        self.obs_mean, self.obs_std = jnp.asarray(mean), jnp.asarray(std)
        self.agent = make_agent(agent_config(cfg, obs_dim, act_dim, self.algo.critic))
        self.disc = None if self.algo.discriminator is None else discriminator(cfg, self.algo.discriminator)
        self._compiled: dict = {}

    # -- validation -------------------------------------------------------------------------
    def _validate(self, demos: Demos | None) -> None:
        cfg, algo, spec = self.cfg, self.algo, self.spec
        cfg.validate()  # every setting's own range (arc_jax/config.py); below, what depends on env and demos
        if algo.reward_source == "env_fn" and spec.reward_fn is None:
            raise ConfigError(
                f"algo '{algo.name}' needs a reward that is a differentiable function of (obs, action); "
                f"env '{spec.name}' has none (envs with one: driving1d, driving1d_fixed)"
            )
        if algo.imitation and demos is None:
            raise ConfigError(f"algo '{algo.name}' learns from demonstrations: give a demo file")
        if algo.learner == "bc":
            bc.check(cfg.bc_style, demos.transitions(cfg.expert_episodes)["obs"].shape[0], cfg.bc_batch_size)

    # -- the schedule, as the host loop reads it ---------------------------------------------
    @property
    def steps_per_iteration(self) -> int:
        return self.schedule.steps_per_iteration

    @property
    def total_iterations(self) -> int:
        return self.schedule.total_iterations

    # -- state ------------------------------------------------------------------------------
    def normalise(self, state: TrainState, obs: jax.Array) -> jax.Array:
        return (obs - state.obs_mean) / state.obs_std

    def _init_one(self, key: jax.Array, reward_id: jax.Array) -> TrainState:
        k_agent, k_disc, k_env, k_rng = jax.random.split(key, 4)
        obs_dim, act_dim = self.spec.obs_size, self.spec.action_size
        example = Transition(
            obs=jnp.zeros(obs_dim), action=jnp.zeros(act_dim), reward=jnp.zeros(()),
            next_obs=jnp.zeros(obs_dim), done=jnp.zeros(()),
        )
        capacity = 1 if self.algo.learner == "bc" else self.cfg.replay_size
        n = self.cfg.num_envs
        return TrainState(
            agent=self.agent.init(k_agent),
            disc=None if self.disc is None else self.disc.init(k_disc, obs_dim + act_dim),
            buffer=replay.init(capacity, example),
            env_state=jax.vmap(self.env.reset)(jax.random.split(k_env, n)),
            episode_step=jnp.zeros((n,), jnp.int32),
            episode_return=jnp.zeros((n,)),
            obs_mean=self.obs_mean,
            obs_std=self.obs_std,
            rng=k_rng,
            env_steps=jnp.zeros((), jnp.int32),
            iterations=jnp.zeros((), jnp.int32),
            reward_id=reward_id,
        )

    def init(self, seeds: Sequence[int], transforms: Sequence[str] | None = None) -> TrainState:
        """A TrainState per member, stacked on a leading [len(seeds)] axis.

        transforms: each member's reward transform (one of `self.transforms`); default the first.
        """
        names = list(transforms) if transforms is not None else [self.transforms[0]] * len(seeds)
        if len(names) != len(seeds) or any(t not in self.transforms for t in names):
            raise ConfigError(f"transforms {names} must give one of {self.transforms} per seed ({len(seeds)})")
        keys = jnp.stack([jax.random.PRNGKey(int(s)) for s in seeds])
        ids = jnp.asarray([self.transforms.index(t) for t in names], jnp.int32)
        return self._program("init", jax.jit(jax.vmap(self._init_one)), keys, ids)

    # -- acting -----------------------------------------------------------------------------
    def _act(self, state: TrainState, random_actions: jax.Array):
        """`train_every / num_envs` vectorised env steps; transitions go into the buffer at once.

        random_actions: a bool scalar, uniform actions instead of the policy's (warm-up). One fresh
        reset state per env is drawn per iteration (not per step: an MJX reset costs about a step)
        and used by any env whose episode ends during the iteration.
        """
        n_steps = self.cfg.train_every // self.cfg.num_envs
        act_dim = self.spec.action_size
        rng, k_steps, k_reset = jax.random.split(state.rng, 3)
        fresh = jax.vmap(self.env.reset)(jax.random.split(k_reset, self.cfg.num_envs))

        def env_step(carry, key):
            env_state, episode_step, episode_return = carry
            obs = env_state.obs
            uniform = jax.random.uniform(key, (self.cfg.num_envs, act_dim), minval=-1.0, maxval=1.0)
            policy = self.agent.act(state.agent.actor_params, self.normalise(state, obs), key)
            action = jnp.where(random_actions, uniform, policy)
            next_state = jax.vmap(self.env.step)(env_state, action)
            episode_step = episode_step + 1
            episode_return = episode_return + next_state.reward
            terminal = next_state.done
            # A time-limit end is not a terminal: it is stored with done = 0 and only resets.
            ended = (terminal > 0) | (episode_step >= self.episode_length)
            transition = Transition(obs, action, next_state.reward, next_state.obs, terminal)
            env_state = _tree_where(ended, fresh, next_state)
            finished = (jnp.sum(jnp.where(ended, episode_return, 0.0)), jnp.sum(ended))
            episode_step = jnp.where(ended, 0, episode_step)
            episode_return = jnp.where(ended, 0.0, episode_return)
            return (env_state, episode_step, episode_return), (transition, finished)

        carry = (state.env_state, state.episode_step, state.episode_return)
        carry, (transitions, (return_sum, count)) = jax.lax.scan(
            env_step, carry, jax.random.split(k_steps, n_steps)
        )
        flat = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), transitions)
        state = state.replace(
            env_state=carry[0],
            episode_step=carry[1],
            episode_return=carry[2],
            buffer=replay.add(state.buffer, flat),
            rng=rng,
            env_steps=state.env_steps + self.cfg.train_every,
        )
        return state, {"train_return_sum": jnp.sum(return_sum), "train_episodes": jnp.sum(count)}

    # -- learning ---------------------------------------------------------------------------
    def _sample(self, state: TrainState, key: jax.Array) -> Transition:
        batch = replay.sample(state.buffer, key, self.cfg.batch_size)
        return batch.replace(obs=self.normalise(state, batch.obs), next_obs=self.normalise(state, batch.next_obs))

    def _expert_x(self, state: TrainState, key: jax.Array) -> jax.Array:
        rows = jax.random.randint(key, (self.cfg.batch_size,), 0, self.expert_obs.shape[0])
        return jnp.concatenate([self.normalise(state, self.expert_obs[rows]), self.expert_actions[rows]], -1)

    def _disc_step(self, state: TrainState, key: jax.Array):
        k_policy, k_expert, k_loss = jax.random.split(key, 3)
        policy = self._sample(state, k_policy)
        policy_x = jnp.concatenate([policy.obs, policy.action], -1)
        disc, metrics = self.disc.update(state.disc, self._expert_x(state, k_expert), policy_x, k_loss)
        return state.replace(disc=disc), metrics

    def reward_fn(self, state: TrainState):
        """The reward the agent learns from, r(normalised obs [B, o], action [B, a]) -> [B], scaled by
        `reward_scale`; None for the stored env reward (`learner_batch` scales that one)."""
        scale = self.cfg.reward_scale
        if self.algo.reward_source == "disc":
            return self.disc.reward_fn(state.disc, self.transforms, scale, state.reward_id)
        if self.algo.reward_source == "env_fn":
            true_reward = self.spec.reward_fn
            return lambda obs, action: scale * true_reward(obs * state.obs_std + state.obs_mean, action)
        return None

    def learner_batch(self, state: TrainState, key: jax.Array):
        """A replay batch and the reward function for one agent step; the one place the reward is
        chosen and scaled (the learner decides, from its critic kind, how it enters)."""
        batch, reward_fn = self._sample(state, key), self.reward_fn(state)
        if reward_fn is None:
            batch = batch.replace(reward=self.cfg.reward_scale * batch.reward)
        return batch, reward_fn

    def _agent_step(self, state: TrainState, key: jax.Array):
        k_batch, k_update = jax.random.split(key)
        batch, reward_fn = self.learner_batch(state, k_batch)
        agent, metrics = self.agent.update(state.agent, batch, reward_fn, k_update)
        return state.replace(agent=agent), metrics

    def _learn(self, state: TrainState):
        """`loops` times {1 discriminator step, 1 agent step}; metrics averaged over the loops."""

        def one(state, key):
            k_disc, k_agent = jax.random.split(key)
            metrics = {}
            if self.disc is not None:
                state, disc_metrics = self._disc_step(state, k_disc)
                metrics.update(disc_metrics)
            state, agent_metrics = self._agent_step(state, k_agent)
            metrics.update(agent_metrics)
            return state, metrics

        rng, key = jax.random.split(state.rng)
        state, metrics = jax.lax.scan(
            one, state.replace(rng=rng), jax.random.split(key, self.cfg.loops), unroll=self.cfg.loop_unroll
        )
        return state, jax.tree_util.tree_map(jnp.mean, metrics)

    def _pretrain_disc(self, state: TrainState) -> TrainState:
        rng, key = jax.random.split(state.rng)
        state, _ = jax.lax.scan(
            self._disc_step, state.replace(rng=rng), jax.random.split(key, self.cfg.disc_pretrain_steps)
        )
        return state

    def _bc_step(self, state: TrainState):
        rng, key = jax.random.split(state.rng)
        rows = bc.batch_rows(self.cfg.bc_style, state.iterations, key, self.expert_obs.shape[0], self.cfg.bc_batch_size)
        obs = self.normalise(state, self.expert_obs[rows])
        agent, metrics = self.agent.bc_update(state.agent, obs, self.expert_actions[rows], key, self.cfg.bc_style)
        return state.replace(agent=agent, rng=rng), metrics

    # -- one iteration and one chunk ----------------------------------------------------------
    def _iteration(self, state: TrainState, it: jax.Array):
        """Iteration `it` (an unbatched int32) of the schedule; metrics carry a 'learned' flag."""
        if self.algo.learner == "bc":
            state, metrics = self._bc_step(state)
            return state.replace(iterations=state.iterations + 1), {**metrics, "learned": jnp.ones(())}
        warm = self.schedule.warmup_iterations
        if self.disc is not None and self.cfg.disc_pretrain_steps > 0:
            state = jax.lax.cond(it == warm, self._pretrain_disc, lambda s: s, state)
        state, metrics = self._act(state, (it < warm) & self.cfg.random_warmup)
        learn_shapes = jax.eval_shape(self._learn, state)[1]
        state, learn_metrics = jax.lax.cond(
            it >= warm, self._learn, lambda s: (s, _zeros_like_shapes(learn_shapes)), state
        )
        metrics = {**metrics, **learn_metrics, "learned": (it >= warm).astype(jnp.float32)}
        return state.replace(iterations=state.iterations + 1), metrics

    def _chunk_one(self, state: TrainState, first: jax.Array, stop: jax.Array):
        """`schedule.chunk_iterations` iterations from `first`; those at or past `stop` do nothing."""
        self.trace_count += 1
        metric_shapes = jax.eval_shape(self._iteration, state, first)[1]

        def body(state, it):
            def skip(s):
                return s, {**_zeros_like_shapes(metric_shapes), "learned": jnp.zeros(())}

            state, metrics = jax.lax.cond(it < stop, self._iteration, lambda s, _: skip(s), state, it)
            return state, {**metrics, "active": (it < stop).astype(jnp.float32)}

        its = first + jnp.arange(self.schedule.chunk_iterations, dtype=jnp.int32)
        state, metrics = jax.lax.scan(body, state, its)
        learned, active = metrics.pop("learned"), metrics.pop("active")
        episodes = metrics.pop("train_episodes", None)
        return_sum = metrics.pop("train_return_sum", None)
        # Means over the iterations that learned (all of them for BC); nothing learned: 0.
        summary = {k: jnp.sum(v * learned) / jnp.maximum(jnp.sum(learned), 1.0) for k, v in metrics.items()}
        if episodes is not None:
            summary["train_episodes"] = jnp.sum(episodes * active)
            summary["train_return"] = jnp.sum(return_sum * active) / jnp.maximum(summary["train_episodes"], 1)
        leaves = jax.tree_util.tree_leaves((state.agent, state.disc))
        finite = [jnp.all(jnp.isfinite(x)) for x in leaves if jnp.issubdtype(x.dtype, jnp.floating)]
        summary["finite"] = jnp.all(jnp.stack(finite))
        return state, summary

    # -- compiled entry points ------------------------------------------------------------------
    def _program(self, name: str, jitted, *args):
        """Call `jitted`, compiled ahead of time once per argument signature (shapes, dtypes,
        placement); the compile time is counted in `compile_s`, the programs in `programs`."""
        leaves, treedef = jax.tree_util.tree_flatten(args)
        signature = (name, treedef, tuple((jnp.shape(x), jnp.result_type(x), getattr(x, "sharding", None))
                                          for x in leaves))
        if signature not in self._compiled:
            t = time.perf_counter()
            self._compiled[signature] = jitted.lower(*args).compile()
            self.compile_s += time.perf_counter() - t
        return self._compiled[signature](*args)

    @property
    def programs(self) -> int:
        """How many programs this trainer has compiled."""
        return len(self._compiled)

    def chunk(self, state: TrainState, first: int, stop: int | None = None):
        """Iterations first .. stop - 1 for every member (stop - first <= chunk_iterations; default a
        whole chunk, capped at the budget). Returns the state and the chunk's metrics [members]."""
        stop = self.schedule.chunk_end(first) if stop is None else stop
        if not 0 < stop - first <= self.schedule.chunk_iterations:
            raise ValueError(f"a chunk runs 1 to {self.schedule.chunk_iterations} iterations, got {first}..{stop}")
        fn = jax.jit(jax.vmap(self._chunk_one, in_axes=(0, None, None)), donate_argnums=0)
        return self._program("chunk", fn, state, jnp.int32(first), jnp.int32(stop))

    def train(self, state: TrainState, start_iteration: int = 0):
        """Every chunk from `start_iteration` to the end of the budget, without evaluations.

        Returns the final state and the last chunk's metrics."""
        metrics = {}
        for first, stop in self.schedule.chunks(start_iteration):
            state, metrics = self.chunk(state, first, stop)
        return state, metrics

    # -- evaluation ---------------------------------------------------------------------------
    def _evaluate_one(self, state: TrainState, key: jax.Array):
        policy = lambda obs: self.agent.act_deterministic(state.agent.actor_params, self.normalise(state, obs))
        return rollout(self.env, policy, key, self.cfg.eval_episodes, self.episode_length)

    def evaluate(self, state: TrainState, key: jax.Array) -> dict[str, np.ndarray]:
        """Deterministic policy, fresh episodes, true return. Returns returns [S, E] and traces [S, T, ...]."""
        fn = jax.jit(jax.vmap(self._evaluate_one, in_axes=(0, None)))
        return jax.device_get(self._program("evaluate", fn, state, key))
