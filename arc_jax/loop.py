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

The parts, one job each: `arc_jax.build` checks the settings and builds the agent, the
discriminator and the normaliser (`Parts`, the initial `TrainState`); `arc_jax.acting` steps the
envs and fills the buffer; `arc_jax.learning` holds the discriminator's, the agent's and BC's
steps. This module composes them into one iteration and one chunk, and `Trainer` compiles and
caches the programs (initialisation, chunk, evaluation).

Which part of an iteration runs (warm-up acting only, the discriminator's pre-training at the first
training iteration, acting and learning, or nothing past `stop`) is chosen by `lax.cond` on the
iteration index. The index is the same for every member and is not vmapped, so each cond stays a
branch (members never pay for both sides) and every chunk, whatever its part of the schedule, is
the same program: a run compiles one training program, one evaluation and one initialisation.

With `eval_along` (where a chunk holds an episode), the evaluation has no program of its own: a
chunk also steps `eval_episodes` episodes per member of the deterministic policy it started with,
as extra rows of the same vectorised env step, and returns their returns (`eval_returns`); the host
loop (`arc_jax.runs`) logs each point's record once the next chunk has evaluated it, and ends a run
with `Trainer.evaluate_along`, the chunk program with every iteration past its stop. Past the stop
an iteration then still acts, for the evaluation's rows only.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from arc_jax import learning
from arc_jax.acting import act
from arc_jax.build import Parts, TrainState, agent_config, build, discriminator, init_state, normalise
from arc_jax.config import ConfigError, TrainConfig
from arc_jax.demos import Demos
from arc_jax.evaluate import rollout

__all__ = ["Trainer", "TrainState", "agent_config", "discriminator", "iteration", "run_chunk"]


def _zeros_like_shapes(tree):
    return jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), tree)


def iteration(parts: Parts, state: TrainState, it: jax.Array, along=None):
    """Iteration `it` (an unbatched int32) of the schedule; metrics carry a 'learned' flag.

    along: (start, eval_key, active) when the evaluation rides along (`arc_jax.acting.act`): the
    iteration then always acts, and learns only when `active`."""
    if parts.algo.learner == "bc":
        state, metrics = learning.bc_step(parts, state)
        return state.replace(iterations=state.iterations + 1), {**metrics, "learned": jnp.ones(())}
    warm, learn = parts.schedule.warmup_iterations, functools.partial(learning.learn, parts)
    active = True if along is None else along[2]
    if parts.disc is not None and parts.cfg.disc_pretrain_steps > 0:
        state = jax.lax.cond((it == warm) & active, functools.partial(learning.pretrain_disc, parts), lambda s: s,
                             state)
    state, metrics = act(parts, state, (it < warm) & parts.cfg.random_warmup, along)
    learn_shapes = jax.eval_shape(learn, state)[1]
    learns = (it >= warm) & active
    state, learn_metrics = jax.lax.cond(learns, learn, lambda s: (s, _zeros_like_shapes(learn_shapes)), state)
    metrics = {**metrics, **learn_metrics, "learned": learns.astype(jnp.float32)}
    done = 1 if along is None else jnp.asarray(active, jnp.int32)
    return state.replace(iterations=state.iterations + done), metrics


def run_chunk(parts: Parts, state: TrainState, first: jax.Array, stop: jax.Array, eval_key: jax.Array):
    """`schedule.chunk_iterations` iterations from `first`; those at or past `stop` do nothing.

    Returns the state and the chunk's summary: learning metrics averaged over the iterations that
    learned, the ended episodes' count, mean return and how many ended by termination rather than
    the time limit, and whether every parameter is finite.
    Where the evaluation rides along (`Parts.eval_rows`), every iteration acts, the training part
    only up to `stop`, and the summary's `eval_returns` [eval_rows] are the true returns of the
    deterministic policy of the state at `first` over episodes started with `eval_key` (those of
    `Trainer.evaluate(state at first, eval_key)`)."""
    one = functools.partial(iteration, parts)
    if parts.eval_rows:
        def body(state, it):
            active = it < stop
            state, metrics = one(state, it, (it == first, eval_key, active))
            return state, {**metrics, "active": active.astype(jnp.float32)}
    else:
        metric_shapes = jax.eval_shape(one, state, first)[1]

        def body(state, it):
            def skip(s):
                return s, {**_zeros_like_shapes(metric_shapes), "learned": jnp.zeros(())}

            state, metrics = jax.lax.cond(it < stop, one, lambda s, _: skip(s), state, it)
            return state, {**metrics, "active": (it < stop).astype(jnp.float32)}

    its = first + jnp.arange(parts.schedule.chunk_iterations, dtype=jnp.int32)
    state, metrics = jax.lax.scan(body, state, its)
    learned, active = metrics.pop("learned"), metrics.pop("active")
    episodes = metrics.pop("train_episodes", None)
    return_sum = metrics.pop("train_return_sum", None)
    terminals = metrics.pop("train_terminals", None)
    # Means over the iterations that learned (all of them for BC); nothing learned: 0.
    summary = {k: jnp.sum(v * learned) / jnp.maximum(jnp.sum(learned), 1.0) for k, v in metrics.items()}
    if episodes is not None:
        summary["train_episodes"] = jnp.sum(episodes * active)
        summary["train_return"] = jnp.sum(return_sum * active) / jnp.maximum(summary["train_episodes"], 1)
        summary["train_terminals"] = jnp.sum(terminals * active)
    leaves = jax.tree_util.tree_leaves((state.agent, state.disc))
    finite = [jnp.all(jnp.isfinite(x)) for x in leaves if jnp.issubdtype(x.dtype, jnp.floating)]
    summary["finite"] = jnp.all(jnp.stack(finite))
    if parts.eval_rows:
        summary["eval_returns"] = state.eval_return
    return state, summary


def _part(name: str) -> property:
    return property(lambda self: getattr(self.parts, name), doc=f"`Parts.{name}` of this run.")


class Trainer:
    """One run's built parts (`self.parts`, arc_jax.build) and its compiled programs.

    transforms: the reward transforms of the members, for algorithms that differ only in their
    reward and run vmapped together (e.g. ('gail', 'f_max_rkl')); `init` takes one per seed.
    """

    def __init__(self, spec, cfg: TrainConfig, demos: Demos | None = None, transforms: Sequence[str] | None = None):
        self.parts = build(spec, cfg, demos, transforms)
        self.trace_count = 0  # incremented each time a chunk is traced (tests use it)
        self.compile_s = 0.0  # seconds spent compiling this trainer's programs
        self._compiled: dict = {}

    # The parts, read as the trainer's attributes.
    spec, cfg, algo, env, schedule, episode_length = map(
        _part, ("spec", "cfg", "algo", "env", "schedule", "episode_length"))
    transform, transforms, agent, disc = map(_part, ("transform", "transforms", "agent", "disc"))
    obs_mean, obs_std, expert_obs, expert_actions = map(_part, ("obs_mean", "obs_std", "expert_obs", "expert_actions"))

    @property
    def steps_per_iteration(self) -> int:
        return self.schedule.steps_per_iteration

    @property
    def total_iterations(self) -> int:
        return self.schedule.total_iterations

    # -- the learning steps, on this run's parts (analyses and benchmarks call them) ------------
    def normalise(self, state: TrainState, obs: jax.Array) -> jax.Array:
        return normalise(state, obs)

    def reward_fn(self, state: TrainState):
        return learning.reward_fn(self.parts, state)

    def learner_batch(self, state: TrainState, key: jax.Array):
        return learning.learner_batch(self.parts, state, key)

    def _sample(self, state: TrainState, key: jax.Array):
        return learning.sample(self.parts, state, key)

    def _expert_x(self, state: TrainState, key: jax.Array) -> jax.Array:
        return learning.expert_x(self.parts, state, key)

    def _learn(self, state: TrainState):
        return learning.learn(self.parts, state)

    # -- compiled entry points ------------------------------------------------------------------
    def _executable(self, name: str, jitted, *args):
        """`jitted` compiled ahead of time for these arguments, once per signature (shapes, dtypes,
        placement); the compile time is counted in `compile_s`, the programs in `programs`."""
        leaves, treedef = jax.tree_util.tree_flatten(args)
        signature = (name, treedef, tuple((jnp.shape(x), jnp.result_type(x), getattr(x, "sharding", None))
                                          for x in leaves))
        if signature not in self._compiled:
            t = time.perf_counter()
            self._compiled[signature] = jitted.lower(*args).compile()
            self.compile_s += time.perf_counter() - t
        return self._compiled[signature]

    def _program(self, name: str, jitted, *args):
        """Call `jitted` on `args`, through `_executable`."""
        return self._executable(name, jitted, *args)(*args)

    def compile(self, state: TrainState) -> None:
        """Compile, ahead of time, the programs the run's loop (`arc_jax.runs`) calls on `state`: the
        chunk, and the evaluation where it runs apart; the calls then find them compiled. XLA compiles
        outside Python's lock, so trainers compiling in threads overlap (`arc_jax.runs.train_groups`)."""
        self._executable("chunk", self._chunk_fn(), *self._chunk_args(state, 0, 0, None))
        if not self.evaluates_along:
            self._executable("evaluate", self._evaluate_fn(), state, jax.random.PRNGKey(0))

    @property
    def programs(self) -> int:
        """How many programs this trainer has compiled."""
        return len(self._compiled)

    def init(self, seeds: Sequence[int], transforms: Sequence[str] | None = None) -> TrainState:
        """A TrainState per member, stacked on a leading [len(seeds)] axis.

        transforms: each member's reward transform (one of `self.transforms`); default the first.
        """
        names = list(transforms) if transforms is not None else [self.transforms[0]] * len(seeds)
        if len(names) != len(seeds) or any(t not in self.transforms for t in names):
            raise ConfigError(f"transforms {names} must give one of {self.transforms} per seed ({len(seeds)})")
        keys = jnp.stack([jax.random.PRNGKey(int(s)) for s in seeds])
        ids = jnp.asarray([self.transforms.index(t) for t in names], jnp.int32)
        return self._program("init", jax.jit(jax.vmap(functools.partial(init_state, self.parts))), keys, ids)

    @property
    def evaluates_along(self) -> bool:
        """Whether a chunk evaluates its first state on the way (`TrainConfig.eval_along`)."""
        return self.parts.eval_rows > 0

    def _chunk_one(self, state: TrainState, first: jax.Array, stop: jax.Array, eval_key: jax.Array):
        self.trace_count += 1
        return run_chunk(self.parts, state, first, stop, eval_key)

    def _chunk_fn(self):
        return jax.jit(jax.vmap(self._chunk_one, in_axes=(0, None, None, None)), donate_argnums=0)

    @staticmethod
    def _chunk_args(state: TrainState, first: int, stop: int, eval_key: jax.Array | None) -> tuple:
        """The chunk program's arguments (one signature for the call and for `compile`)."""
        key = jax.random.PRNGKey(0) if eval_key is None else eval_key
        return state, jnp.int32(first), jnp.int32(stop), key

    def _run_chunk(self, state: TrainState, first: int, stop: int, eval_key: jax.Array | None):
        return self._program("chunk", self._chunk_fn(), *self._chunk_args(state, first, stop, eval_key))

    def chunk(self, state: TrainState, first: int, stop: int | None = None, eval_key: jax.Array | None = None):
        """Iterations first .. stop - 1 for every member (stop - first <= chunk_iterations; default a
        whole chunk, capped at the budget). Returns the state and the chunk's metrics [members].

        eval_key: where the evaluation rides along (`evaluates_along`), the key of its episodes'
        starts; the metrics' `eval_returns` [members, eval_episodes] are then those of the state at
        `first` (as `evaluate(state at first, eval_key)` gives them)."""
        stop = self.schedule.chunk_end(first) if stop is None else stop
        if not 0 < stop - first <= self.schedule.chunk_iterations:
            raise ValueError(f"a chunk runs 1 to {self.schedule.chunk_iterations} iterations, got {first}..{stop}")
        return self._run_chunk(state, first, stop, eval_key)

    def evaluate_along(self, state: TrainState, iteration: int, key: jax.Array):
        """The riding-along evaluation of `state` alone: the chunk program with every iteration past
        its stop, so only the evaluation's episodes are stepped (no other program is compiled);
        `iteration`: the state's.
        Returns the state (its training part unchanged) and {"returns": [members, eval_episodes]}."""
        if not self.evaluates_along:
            raise ValueError("this run evaluates apart (eval_along is off or a chunk is shorter than an episode)")
        state, metrics = self._run_chunk(state, iteration, iteration, key)
        return state, self.split_evaluation(metrics["eval_returns"])

    def split_evaluation(self, returns) -> dict:
        """A riding-along evaluation's returns [members, eval_rows] as {"returns": the deterministic
        policy's [members, eval_episodes]} and, with `cfg.eval_sampled`, "returns_sampled": the sampled
        policy's from the same starts (as `evaluate` gives them)."""
        d = self.cfg.eval_episodes
        out = {"returns": returns[..., :d]}
        if self.cfg.eval_sampled:
            out["returns_sampled"] = returns[..., d:]
        return out

    def train(self, state: TrainState, start_iteration: int = 0):
        """Every chunk from `start_iteration` to the end of the budget, without evaluations.

        Returns the final state and the last chunk's metrics."""
        metrics = {}
        for first, stop in self.schedule.chunks(start_iteration):
            state, metrics = self.chunk(state, first, stop)
        return state, metrics

    # -- evaluation ---------------------------------------------------------------------------
    def deterministic_policy(self, state: TrainState):
        """The evaluated policy of one member's state: the actor's deterministic action on observations
        normalised by that state's statistics."""
        return lambda obs: self.agent.act_deterministic(state.agent.actor_params, normalise(state, obs))

    def sampled_policy(self, state: TrainState):
        """The policy one member acts with in training: (obs, key) -> a sampled action."""
        return lambda obs, key: self.agent.act(state.agent.actor_params, normalise(state, obs), key)

    def _evaluate_one(self, state: TrainState, key: jax.Array):
        out = rollout(self.env, self.deterministic_policy(state), key, self.cfg.eval_episodes, self.episode_length)
        if self.cfg.eval_sampled:  # the same starts, the sampled policy
            out["returns_sampled"] = rollout(self.env, self.sampled_policy(state), key, self.cfg.eval_episodes,
                                             self.episode_length, action_key=jax.random.fold_in(key, 1))["returns"]
        return out

    def evaluate(self, state: TrainState, key: jax.Array) -> dict[str, np.ndarray]:
        """Deterministic policy, fresh episodes, true return. Returns returns [S, E] and traces [S, T, ...]
        (with `cfg.eval_sampled`, returns_sampled [S, E] too: the sampled policy from the same starts)."""
        return jax.device_get(self._program("evaluate", self._evaluate_fn(), state, key))

    def _evaluate_fn(self):
        return jax.jit(jax.vmap(self._evaluate_one, in_axes=(0, None)))
