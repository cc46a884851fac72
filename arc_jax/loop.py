"""The fused training loop: act -> insert -> discriminator and agent steps, jitted, scanned, vmapped.

One *iteration* is `train_every` env steps (over `num_envs` vectorised envs) followed by `loops`
times {1 discriminator step, 1 agent step}. A *chunk* is a `lax.scan` over iterations, compiled
once per chunk length, vmapped over seeds, with the state donated. The host only sees the state
between chunks (for evaluation, logging and checkpoints).

    trainer = Trainer(spec, cfg, demos)
    state = trainer.init(seeds=[0, 1, 2])          # a TrainState with a leading [seeds] axis
    for event in trainer.run(state): ...            # or drive chunks yourself:
    state, metrics = trainer.chunk(state, iterations=10, train=True)

The schedule is static: warm-up iterations (buffer below `min_steps`) run the acting half only,
the first training call runs `disc_pretrain_steps` extra discriminator steps, then training
iterations follow. No `lax.cond` on run-time counters, so vmapped seeds never pay for both sides.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from arc_jax import buffer as replay
from arc_jax.ail import Discriminator, DiscState
from arc_jax.algorithms import get_algorithm
from arc_jax.config import ConfigError, TrainConfig
from arc_jax.demos import Demos, normaliser
from arc_jax.evaluate import rollout
from arc_jax.learner import AgentConfig, AgentState, make_agent
from arc_jax.networks import make_discriminator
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


def _tree_where(cond: jax.Array, a, b):
    """Per-env select between two pytrees whose leaves have a leading [num_envs] axis."""

    def pick(x, y):
        c = jnp.reshape(cond, cond.shape + (1,) * (x.ndim - cond.ndim))
        return jnp.where(c, x, y)

    return jax.tree_util.tree_map(pick, a, b)


class Trainer:
    """Everything static about one run (env, algorithm, settings, demos) and its compiled pieces."""

    def __init__(self, spec, cfg: TrainConfig, demos: Demos | None = None):
        self.spec = spec
        self.cfg = cfg
        self.algo = get_algorithm(cfg.algo)
        self.env = spec.env
        self.episode_length = int(cfg.episode_length or spec.episode_length)
        self.trace_count = 0  # incremented each time a chunk is traced (tests use it)
        self._validate(demos)

        obs_dim, act_dim = spec.obs_size, spec.action_size
        if demos is not None and self.algo.imitation:
            expert = demos.transitions(cfg.expert_episodes)
            mean, std = normaliser(expert["obs"], cfg.obs_std_floor) if cfg.normalise_obs else (None, None)
            self.expert_obs = jnp.asarray(expert["obs"])
            self.expert_actions = jnp.asarray(expert["actions"])
        else:
            mean, std, self.expert_obs, self.expert_actions = None, None, None, None
        if mean is None:
            mean, std = np.zeros(obs_dim, np.float32), np.ones(obs_dim, np.float32)
        self.obs_mean, self.obs_std = jnp.asarray(mean), jnp.asarray(std)

        self.agent = make_agent(
            AgentConfig(
                obs_size=obs_dim,
                action_size=act_dim,
                critic=self.algo.critic,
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
            )
        )
        self.disc = None
        if self.algo.discriminator is not None:
            self.disc = Discriminator(
                make_discriminator(
                    self.algo.discriminator, cfg.disc_hidden, cfg.disc_activation, batch_norm=cfg.disc_bn != "none"
                ),
                lr=cfg.disc_lr,
                beta1=cfg.disc_beta1,
                gp_weight=cfg.gp_weight,
                bn_mode=cfg.disc_bn,
                logit_clip=cfg.logit_clip,
            )
        self.transform = cfg.reward_transform or self.algo.transform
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

    # -- schedule (host side, static) -----------------------------------------------------
    @property
    def steps_per_iteration(self) -> int:
        """Env steps per iteration (BC: one gradient step per iteration)."""
        return 1 if self.algo.learner == "bc" else self.cfg.train_every

    @property
    def warmup_iterations(self) -> int:
        """Iterations before the buffer holds `min_steps` (acting only)."""
        if self.algo.learner == "bc":
            return 0
        return -(-self.cfg.min_steps // self.cfg.train_every)

    @property
    def total_iterations(self) -> int:
        return max(1, self.cfg.total_steps // self.steps_per_iteration)

    # -- state ------------------------------------------------------------------------------
    def normalise(self, state: TrainState, obs: jax.Array) -> jax.Array:
        return (obs - state.obs_mean) / state.obs_std

    def _init_one(self, key: jax.Array) -> TrainState:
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
        )

    def init(self, seeds: Sequence[int]) -> TrainState:
        """A TrainState per seed, stacked on a leading [len(seeds)] axis."""
        keys = jnp.stack([jax.random.PRNGKey(int(s)) for s in seeds])
        if "init" not in self._compiled:
            self._compiled["init"] = jax.jit(jax.vmap(self._init_one))
        return self._compiled["init"](keys)

    # -- acting -----------------------------------------------------------------------------
    def _act(self, state: TrainState, random_actions: bool):
        """`train_every / num_envs` vectorised env steps; transitions go into the buffer at once.

        One fresh reset state per env is drawn per iteration (not per step: an MJX reset costs about
        a step) and used by any env whose episode ends during the iteration.
        """
        n_steps = self.cfg.train_every // self.cfg.num_envs
        act_dim = self.spec.action_size
        rng, k_steps, k_reset = jax.random.split(state.rng, 3)
        fresh = jax.vmap(self.env.reset)(jax.random.split(k_reset, self.cfg.num_envs))

        def env_step(carry, key):
            env_state, episode_step, episode_return = carry
            obs = env_state.obs
            if random_actions:
                action = jax.random.uniform(key, (self.cfg.num_envs, act_dim), minval=-1.0, maxval=1.0)
            else:
                action = self.agent.act(state.agent.actor_params, self.normalise(state, obs), key)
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
        """The reward the agent learns from, as r(normalised obs, action) -> [B], or None."""
        source = self.algo.reward_source
        if source == "disc":
            return self.disc.reward_fn(state.disc, self.transform, self.cfg.reward_scale)
        if source == "env_fn":
            true_reward = self.spec.reward_fn
            return lambda obs, action: self.cfg.reward_scale * true_reward(obs * state.obs_std + state.obs_mean, action)
        return None

    def _agent_step(self, state: TrainState, key: jax.Array):
        k_batch, k_update = jax.random.split(key)
        batch = self._sample(state, k_batch)
        reward_fn = self.reward_fn(state)
        if self.algo.critic == "q":
            if reward_fn is not None:  # SAC on the discriminator's reward: a constant to the critic
                batch = batch.replace(reward=jax.lax.stop_gradient(reward_fn(batch.obs, batch.action)))
            else:
                batch = batch.replace(reward=self.cfg.reward_scale * batch.reward)
        agent, metrics = self.agent.update(state.agent, batch, reward_fn, k_update)
        return state.replace(agent=agent), metrics

    def _learn(self, state: TrainState, steps: int):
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
        state, metrics = jax.lax.scan(one, state.replace(rng=rng), jax.random.split(key, steps))
        return state, jax.tree_util.tree_map(jnp.mean, metrics)

    def _pretrain_disc(self, state: TrainState):
        rng, key = jax.random.split(state.rng)
        state, metrics = jax.lax.scan(
            self._disc_step, state.replace(rng=rng), jax.random.split(key, self.cfg.disc_pretrain_steps)
        )
        return state, jax.tree_util.tree_map(jnp.mean, metrics)

    def _bc_step(self, state: TrainState, key: jax.Array):
        agent = state.agent
        rows = jax.random.randint(key, (self.cfg.bc_batch_size,), 0, self.expert_obs.shape[0])
        obs, target = self.normalise(state, self.expert_obs[rows]), self.expert_actions[rows]

        def loss(params):
            return jnp.mean(jnp.square(self.agent.act_deterministic(params, obs) - target))

        value, grads = jax.value_and_grad(loss)(agent.actor_params)
        updates, opt_state = self.agent.actor_opt.update(grads, agent.actor_opt_state, agent.actor_params)
        params = optax.apply_updates(agent.actor_params, updates)
        agent = agent.replace(actor_params=params, actor_opt_state=opt_state, steps=agent.steps + 1)
        return state.replace(agent=agent, iterations=state.iterations + 1), {"bc_loss": value}

    def _iteration(self, state: TrainState, mode: str):
        if mode == "bc":
            rng, key = jax.random.split(state.rng)
            return self._bc_step(state.replace(rng=rng), key)
        state, metrics = self._act(state, random_actions=(mode == "warmup" and self.cfg.random_warmup))
        if mode == "train":
            state, learn_metrics = self._learn(state, self.cfg.loops)
            metrics.update(learn_metrics)
        return state.replace(iterations=state.iterations + 1), metrics

    def _chunk_one(self, state: TrainState, iterations: int, mode: str):
        self.trace_count += 1
        state, metrics = jax.lax.scan(lambda s, _: self._iteration(s, mode), state, None, length=iterations)
        summary = {k: jnp.mean(v) for k, v in metrics.items() if k not in ("train_return_sum", "train_episodes")}
        if "train_episodes" in metrics:
            summary["train_episodes"] = jnp.sum(metrics["train_episodes"])
            summary["train_return"] = jnp.sum(metrics["train_return_sum"]) / jnp.maximum(summary["train_episodes"], 1)
        leaves = jax.tree_util.tree_leaves((state.agent, state.disc))
        finite = [jnp.all(jnp.isfinite(x)) for x in leaves if jnp.issubdtype(x.dtype, jnp.floating)]
        summary["finite"] = jnp.all(jnp.stack(finite))
        return state, summary

    # -- compiled entry points ------------------------------------------------------------------
    def _compiled_fn(self, name: str, fn):
        if name not in self._compiled:
            self._compiled[name] = jax.jit(jax.vmap(fn), donate_argnums=0)
        return self._compiled[name]

    def chunk(self, state: TrainState, iterations: int, mode: str = "train"):
        """Run `iterations` iterations for every seed. mode: 'warmup' | 'train' | 'bc'."""
        fn = self._compiled_fn(
            f"chunk-{mode}-{iterations}", functools.partial(self._chunk_one, iterations=iterations, mode=mode)
        )
        return fn(state)

    def pretrain_disc(self, state: TrainState):
        """The first training call's extra discriminator steps (no-op without a discriminator)."""
        if self.disc is None or self.cfg.disc_pretrain_steps <= 0:
            return state, {}
        return self._compiled_fn("pretrain-disc", self._pretrain_disc)(state)

    # -- evaluation ---------------------------------------------------------------------------
    def _evaluate_one(self, state: TrainState, key: jax.Array):
        policy = lambda obs: self.agent.act_deterministic(state.agent.actor_params, self.normalise(state, obs))
        return rollout(self.env, policy, key, self.cfg.eval_episodes, self.episode_length)

    def evaluate(self, state: TrainState, key: jax.Array) -> dict[str, np.ndarray]:
        """Deterministic policy, fresh episodes, true return. Returns returns [S, E] and traces [S, T, ...]."""
        if "evaluate" not in self._compiled:
            self._compiled["evaluate"] = jax.jit(jax.vmap(self._evaluate_one, in_axes=(0, None)))
        return jax.device_get(self._compiled["evaluate"](state, key))

    # -- the whole schedule -------------------------------------------------------------------
    def plan(self, start_iteration: int = 0, eval_every_iterations: int | None = None) -> list[tuple[str, int]]:
        """The static schedule from `start_iteration` on: a list of (mode, iterations) chunks.

        Chunks end at every evaluation point; a ('pretrain', 0) entry marks the first training call.
        """
        total = self.total_iterations
        every = eval_every_iterations or max(1, self.cfg.eval_every // self.steps_per_iteration)
        warm = min(self.warmup_iterations, total)
        plan, it = [], start_iteration
        while it < total:
            stop = min(total, (it // every + 1) * every)
            if self.algo.learner == "bc":
                plan.append(("bc", stop - it))
                it = stop
                continue
            if it < warm:
                stop = min(stop, warm)
                plan.append(("warmup", stop - it))
            else:
                if it == warm:
                    plan.append(("pretrain", 0))
                plan.append(("train", stop - it))
            it = stop
        return plan
