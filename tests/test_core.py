"""Core learners (issue 2): closed-form probes, actor gradients, the driving toy, vmap, tracing, buffer, actor."""

from __future__ import annotations

import dataclasses
import json
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from arc_jax import buffer as replay
from arc_jax import losses
from arc_jax.config import TrainConfig
from arc_jax.learner import AgentConfig, make_agent
from arc_jax.loop import Trainer
from arc_jax.networks import LOG_STD_MAX, LOG_STD_MIN, Actor, squashed_sample
from arc_jax.types import Transition
from envs import driving1d
from experiments.analyses.driving_report import train

GAMMA = 0.9


def _fit(agent, batch, reward_fn, steps: int, seed: int = 0):
    """`steps` agent updates on one fixed batch, scanned and jitted."""

    @jax.jit
    def run(state, key):
        def one(state, k):
            return agent.update(state, batch, reward_fn, k)[0], None

        return jax.lax.scan(one, state, jax.random.split(key, steps))[0]

    key = jax.random.PRNGKey(seed)
    return run(agent.init(key), key)


def _probe_agent(critic: str):
    # alpha = 0 removes the entropy term so the fixed points are the closed-form values; a fast
    # target (polyak 0.9) lets a two-step chain converge within a few hundred steps.
    return make_agent(
        AgentConfig(obs_size=1, action_size=1, critic=critic, hidden=(32, 32), critic_lr=3e-3,
                    alpha=0.0, gamma=GAMMA, polyak=0.9)
    )


def _probe_batch(obs, reward, done, next_obs):
    n = obs.shape[0]
    action = jax.random.uniform(jax.random.PRNGKey(3), (n, 1), minval=-1.0, maxval=1.0)
    return Transition(obs=obs, action=action, reward=reward, next_obs=next_obs, done=done)


def _assert_fitted(values, expected, label):
    """Both twins near the closed form: on average tightly, everywhere loosely (Adam keeps jittering)."""
    err = np.abs(np.asarray(values) - np.broadcast_to(expected, values.shape))
    assert err.mean() < 0.02 and err.max() < 0.1, (label, err.mean(), err.max())


def test_one_step_probe_c_is_zero_and_q_is_one():
    obs = jnp.linspace(-1.0, 1.0, 64)[:, None]
    batch = _probe_batch(obs, jnp.ones(64), jnp.ones(64), obs[::-1])
    reward_fn = lambda o, a: jnp.ones(o.shape[0])
    for critic, expected in (("c", 0.0), ("q", 1.0)):
        agent = _probe_agent(critic)
        state = _fit(agent, batch, reward_fn, steps=600)
        values = agent.critic_fn(state.critic_params, batch.obs, batch.action)
        _assert_fitted(values, expected, critic)


def test_two_step_chain_probe():
    # s0 = 0 -> s1 = 1 (done 0) -> terminal (done 1). r(s, a) = r0 at s0, r1 at s1 (any action).
    r0, r1 = 0.5, 1.0
    reward_fn = lambda o, a: jnp.where(o[:, 0] < 0.5, r0, r1)
    half = 32
    obs = jnp.concatenate([jnp.zeros((half, 1)), jnp.ones((half, 1))])
    next_obs = jnp.concatenate([jnp.ones((half, 1)), jnp.full((half, 1), 2.0)])
    done = jnp.concatenate([jnp.zeros(half), jnp.ones(half)])
    batch = _probe_batch(obs, reward_fn(obs, None), done, next_obs)
    expected = {
        "c": np.r_[np.full(half, GAMMA * r1), np.zeros(half)],  # C(s0) = gamma r1, C(s1) = 0
        "q": np.r_[np.full(half, r0 + GAMMA * r1), np.full(half, r1)],  # Q = r + C
    }
    for critic in ("c", "q"):
        agent = _probe_agent(critic)
        state = _fit(agent, batch, reward_fn, steps=600)
        values = agent.critic_fn(state.critic_params, batch.obs, batch.action)
        _assert_fitted(values, expected[critic], critic)


def _mean_policy(params, obs):
    """A policy whose pre-tanh mean is a free parameter per row and whose std is ~0 (exp(-20))."""
    return params["mean"], jnp.full_like(params["mean"], LOG_STD_MIN)


def test_sarc_actor_gradient_is_reward_plus_critic_gradient():
    agent = make_agent(AgentConfig(obs_size=1, action_size=1, critic="c", hidden=(32, 32)))
    critic_params = agent.init(jax.random.PRNGKey(0)).critic_params
    obs = jnp.linspace(0.0, 1.0, 8)[:, None]
    params = {"mean": jnp.linspace(-1.0, 1.0, 8)[:, None]}
    reward_fn = driving1d.reward_fn
    key = jax.random.PRNGKey(1)

    grad = jax.grad(
        lambda p: losses.actor_loss(p, _mean_policy, obs, key, 0.0, critic_params, agent.critic_fn, reward_fn)[0]
    )(params)["mean"]

    action = jnp.tanh(params["mean"])  # the std is exp(-20): the sample is the mean to float precision
    grad_r = jax.grad(lambda a: jnp.sum(reward_fn(obs, a)))(action)
    grad_c = jax.grad(lambda a: jnp.sum(jnp.min(agent.critic_fn(critic_params, obs, a), axis=0)))(action)
    assert float(jnp.max(jnp.abs(grad_r))) > 1.0 and float(jnp.max(jnp.abs(grad_c))) > 1e-3
    # loss = mean(-r - min C): d loss / d mean = -(grad_a r + grad_a min C) (1 - tanh^2) / B
    expected = -(grad_r + grad_c) * (1.0 - action**2) / obs.shape[0]
    np.testing.assert_allclose(grad, expected, rtol=1e-4, atol=1e-7)

    # The same loss without the reward term (SAC's) has only the critic's gradient.
    grad_sac = jax.grad(
        lambda p: losses.actor_loss(p, _mean_policy, obs, key, 0.0, critic_params, agent.critic_fn, None)[0]
    )(params)["mean"]
    np.testing.assert_allclose(grad_sac, -grad_c * (1.0 - action**2) / obs.shape[0], rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize("critic, uses_reward", [("q", False), ("c", True), ("none", True)])
def test_actor_update_uses_reward_only_when_it_differentiates_it(critic, uses_reward):
    agent = make_agent(AgentConfig(obs_size=1, action_size=1, critic=critic, hidden=(16, 16)))
    # SGD(1) moves the actor by exactly its gradient (Adam's first step is ~lr * sign(grad) and would blur it).
    agent = dataclasses.replace(agent, actor_opt=optax.sgd(1.0))
    state = agent.init(jax.random.PRNGKey(0))
    obs = jnp.linspace(0.0, 1.0, 16)[:, None]
    batch = _probe_batch(obs, jnp.zeros(16), jnp.zeros(16), obs)
    key = jax.random.PRNGKey(2)
    # Two rewards that agree at the stored pairs but have different action gradients.
    stored = batch.action
    other_reward = lambda o, a: driving1d.reward_fn(o, stored) + 50.0 * (a - stored)[:, 0]
    after_true = agent.update(state, batch, driving1d.reward_fn, key)[0].actor_params
    after_other = agent.update(state, batch, other_reward, key)[0].actor_params
    pairs = zip(jax.tree.leaves(after_true), jax.tree.leaves(after_other), strict=True)
    diff = max(float(jnp.max(jnp.abs(x - y))) for x, y in pairs)
    if uses_reward:
        assert diff > 1e-2
    else:
        # SAC's critic takes r at the stored pairs as a constant and its actor has no reward term:
        # nothing may differ.
        assert diff == 0.0


# -- the driving toy -------------------------------------------------------------------------------------

TOY = dict(hidden=(64, 64), num_envs=10, train_every=50, loops=10, min_steps=500, batch_size=128, alpha=0.01,
           total_steps=3000, eval_every=3000, eval_episodes=2)


def _random_return(spec, episodes: int = 200) -> float:
    """True return of uniform random actions over the full horizon (time limit or goal)."""

    def episode(key):
        state = spec.env.reset(key)

        def step(carry, k):
            state, alive, total = carry
            state = spec.env.step(state, jax.random.uniform(k, (1,), minval=-1.0, maxval=1.0))
            return (state, alive * (1.0 - state.done), total + alive * state.reward), None

        keys = jax.random.split(key, spec.episode_length)
        return jax.lax.scan(step, (state, 1.0, 0.0), keys)[0][2]

    return float(jnp.mean(jax.jit(jax.vmap(episode))(jax.random.split(jax.random.PRNGKey(0), episodes))))


@pytest.fixture(scope="module")
def toy_runs(driving_spec):
    runs = {}
    for algo in ("sarc", "sac"):
        trainer = Trainer(driving_spec, TrainConfig(algo, **TOY))
        state, metrics = train(trainer, trainer.init([0, 1]))
        runs[algo] = (trainer, state, metrics)
    return runs


@pytest.mark.parametrize("algo", ["sarc", "sac"])
def test_rl_on_driving_toy_reaches_expert(algo, toy_runs, driving_spec):
    trainer, state, metrics = toy_runs[algo]
    random_return, expert_return = _random_return(driving_spec), 0.0
    returns = trainer.evaluate(state, jax.random.PRNGKey(7))["returns"].mean(-1)
    progress = (returns - random_return) / (expert_return - random_return)
    print(f"{algo}: random {random_return:.1f}, eval returns {returns}, progress {progress}")
    assert random_return < -50.0
    assert bool(np.all(metrics["finite"]))
    assert np.all(progress >= 0.9), (algo, returns, random_return)


def test_a_run_compiles_one_training_chunk(driving_spec):
    # Warm-up, pre-training, training, a short last chunk and a resume between evaluations: one program.
    cfg = TrainConfig("sarc", **{**TOY, "loops": 2, "min_steps": 100, "hidden": (8, 8), "total_steps": 1250,
                                 "eval_every": 500})
    trainer = Trainer(driving_spec, cfg)
    assert trainer.schedule.chunks(0) == [(0, 10), (10, 20), (20, 25)]  # evaluations at 500, 1000, 1250 steps
    state = trainer.init([0, 1])
    for first, stop in trainer.schedule.chunks(0):
        state, _ = trainer.chunk(state, first, stop)
        trainer.evaluate(state, jax.random.PRNGKey(0))
    state, _ = trainer.chunk(state, 13, 20)  # from an iteration between two evaluations
    jax.block_until_ready(state)
    assert trainer.trace_count == 1
    assert trainer.programs == 3  # init, chunk, evaluate
    assert trainer.compile_s > 0


def test_vmapped_seeds_equal_seeds_run_alone(driving_spec):
    cfg = TrainConfig("sarc", **{**TOY, "loops": 2, "min_steps": 50, "hidden": (16, 16)})
    trainer = Trainer(driving_spec, cfg)

    def short_run(seeds):
        state, _ = trainer.chunk(trainer.init(seeds), 0, 3)  # one warm-up and two training iterations
        return jax.device_get(state), trainer.evaluate(state, jax.random.PRNGKey(3))["returns"]

    both, both_returns = short_run([0, 1])
    for i, seed in enumerate((0, 1)):
        alone, alone_returns = short_run([seed])
        for x, y in zip(jax.tree.leaves(both), jax.tree.leaves(alone), strict=True):
            np.testing.assert_allclose(np.asarray(x)[i], np.asarray(y)[0], rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(both_returns[i], alone_returns[0], rtol=1e-4, atol=1e-4)
    assert not np.allclose(both_returns[0], both_returns[1])  # the seeds really differ


# -- buffer ------------------------------------------------------------------------------------------------


def test_buffer_ring_wraps_caps_size_and_samples_stored_rows():
    state = replay.init(5, {"x": jnp.zeros(()), "v": jnp.zeros(2)})
    rows = lambda lo, hi: {"x": jnp.arange(lo, hi, dtype=jnp.float32), "v": jnp.ones((hi - lo, 2))}
    state = replay.add(state, rows(0, 3))
    assert int(state.size) == 3 and int(state.position) == 3
    sample = replay.sample(state, jax.random.PRNGKey(0), 1000)
    assert set(np.asarray(sample["x"]).tolist()) == {0.0, 1.0, 2.0}  # never an empty (zero-filled) row beyond 3
    state = replay.add(state, rows(3, 7))  # 7 rows into 5 slots: 5 and 6 overwrite 0 and 1
    assert int(state.size) == 5 and int(state.position) == 2
    np.testing.assert_array_equal(state.data["x"], [5, 6, 2, 3, 4])
    sample = replay.sample(state, jax.random.PRNGKey(1), 1000)
    assert set(np.asarray(sample["x"]).tolist()) == {2.0, 3.0, 4.0, 5.0, 6.0}
    with pytest.raises(ValueError):
        replay.add(state, rows(0, 6))


def test_trainer_stores_time_limit_ends_as_not_done(driving_spec):
    # Short episodes so that both kinds of end happen in one warm-up chunk of random actions.
    num_envs, length, per_env = 8, 4, 25
    cfg = TrainConfig("sac", num_envs=num_envs, train_every=num_envs * per_env, min_steps=num_envs * per_env,
                      episode_length=length, replay_size=num_envs * per_env, batch_size=num_envs * per_env,
                      hidden=(8, 8))
    trainer = Trainer(driving_spec, cfg)
    state, metrics = trainer.chunk(trainer.init([0]), 0, 1)  # the warm-up iteration
    data = jax.device_get(state.buffer.data)
    # The buffer rows are step-major: row t * num_envs + e is env e's t-th step.
    shaped = lambda x: np.asarray(x)[0].reshape(per_env, num_envs, *np.shape(x)[2:])
    obs, next_obs, done = shaped(data.obs)[..., 0], shaped(data.next_obs)[..., 0], shaped(data.done)
    terminal_ends = time_limit_ends = 0
    for e in range(num_envs):
        step = 0
        for t in range(per_env):
            step += 1
            at_goal = next_obs[t, e] >= driving1d.GOAL
            assert done[t, e] == float(at_goal)
            if at_goal or step == length:
                terminal_ends += int(at_goal)
                time_limit_ends += int(not at_goal)
                if t + 1 < per_env:
                    assert obs[t + 1, e] == 0.0  # reset to the start
                step = 0
            elif t + 1 < per_env:
                assert obs[t + 1, e] == next_obs[t, e]  # the episode went on
    assert terminal_ends > 0 and time_limit_ends > 0, (terminal_ends, time_limit_ends)
    # The chunk's counts tell the two kinds of end apart.
    assert int(metrics["train_terminals"][0]) == terminal_ends
    assert int(metrics["train_episodes"][0]) == terminal_ends + time_limit_ends


def test_trainer_ignoring_terminations_steps_on_to_the_time_limit(driving_spec):
    """train_terminations=false: an episode that reaches the goal (a termination) goes on, stored with
    done 0, and every env resets at the time limit alone."""
    num_envs, length, per_env = 8, 4, 25
    cfg = TrainConfig("sac", num_envs=num_envs, train_every=num_envs * per_env, min_steps=num_envs * per_env,
                      episode_length=length, replay_size=num_envs * per_env, batch_size=num_envs * per_env,
                      hidden=(8, 8), train_terminations=False)
    trainer = Trainer(driving_spec, cfg)
    state, metrics = trainer.chunk(trainer.init([0]), 0, 1)
    data = jax.device_get(state.buffer.data)
    shaped = lambda x: np.asarray(x)[0].reshape(per_env, num_envs, *np.shape(x)[2:])
    obs, next_obs, done = shaped(data.obs)[..., 0], shaped(data.next_obs)[..., 0], shaped(data.done)
    assert (done == 0).all()
    assert int(metrics["train_terminals"][0]) == 0  # every end is the time limit
    assert int(metrics["train_episodes"][0]) == num_envs * (per_env // length)
    assert (next_obs >= driving1d.GOAL).any()  # terminations happened, and were stepped through
    for t in range(per_env - 1):
        if (t + 1) % length == 0:
            np.testing.assert_array_equal(obs[t + 1], 0.0)  # the time limit resets every env
        else:
            np.testing.assert_array_equal(obs[t + 1], next_obs[t])


# -- actor ----------------------------------------------------------------------------------------------------


def test_squashed_log_prob_matches_change_of_variables():
    mean = jnp.array([[-1.5, 0.0, 0.7], [2.0, -0.3, 1.0]])
    log_std = jnp.array([[-1.0, 0.0, 0.5], [-2.0, 0.3, -0.5]])
    key = jax.random.PRNGKey(0)
    action, log_prob = squashed_sample(mean, log_std, key)
    noise = np.asarray(jax.random.normal(key, mean.shape), np.float64)
    m, s = np.asarray(mean, np.float64), np.exp(np.asarray(log_std, np.float64))
    u = m + s * noise
    naive = -0.5 * ((u - m) / s) ** 2 - np.log(s) - 0.5 * np.log(2 * np.pi) - np.log(1.0 - np.tanh(u) ** 2)
    np.testing.assert_allclose(action, np.tanh(u), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(log_prob, naive.sum(-1), rtol=1e-5, atol=1e-4)

    # For large |u| the float32 naive form overflows (tanh(u)^2 rounds to 1); the library's stays exact.
    big = jnp.array([[8.0, -9.0]])
    _, lp = squashed_sample(big, jnp.full_like(big, LOG_STD_MIN), key)
    z = np.asarray(jax.random.normal(key, big.shape), np.float64) * np.exp(LOG_STD_MIN)
    u = np.asarray(big, np.float64) + z
    exact = -0.5 * (z / np.exp(LOG_STD_MIN)) ** 2 - LOG_STD_MIN - 0.5 * np.log(2 * np.pi) - np.log(np.cosh(u) ** -2.0)
    np.testing.assert_allclose(lp, exact.sum(-1), rtol=1e-5)


def test_actor_log_std_is_clipped():
    actor = Actor(action_size=2, hidden=(8,))
    obs = jnp.ones((3, 4))
    params = actor.init(jax.random.PRNGKey(0), obs)
    for bias, bound in ((100.0, LOG_STD_MAX), (-100.0, LOG_STD_MIN)):
        p = jax.tree_util.tree_map(lambda x: x, params)
        p["params"]["log_std"]["bias"] = jnp.full((2,), bias)
        _, log_std = actor.apply(p, obs)
        np.testing.assert_allclose(log_std, bound)
    _, log_std = actor.apply(params, obs)
    assert float(jnp.max(log_std)) < LOG_STD_MAX and float(jnp.min(log_std)) > LOG_STD_MIN


def test_config_hash_of_earlier_runs_is_kept():
    # A run recorded before `logit_clip` existed (a halfcheetah arc_gail run): its run.json has no
    # such key, and its config must still hash to the stored value, or its checkpoints would refuse to resume.
    run_json = pathlib.Path(__file__).parent / "data" / "run_before_logit_clip.json"
    info = json.loads(run_json.read_text())
    assert "logit_clip" not in info["config"]
    cfg = TrainConfig.from_dict(info["config"])
    assert cfg.logit_clip == 10.0 and cfg.hash() == info["config_hash"]
    assert cfg.replace(logit_clip=20.0).hash() != info["config_hash"]  # a change that matters is seen
