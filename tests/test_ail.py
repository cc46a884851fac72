"""Adversarial imitation (issue 3): discriminator, rewards, penalty, which actor sees the reward, all algorithms."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from arc_jax import losses
from arc_jax.ail import Discriminator, reward_from_logit
from arc_jax.algorithms import get_algorithm
from arc_jax.config import TrainConfig
from arc_jax.learner import AgentConfig, make_agent
from arc_jax.loop import Trainer
from arc_jax.networks import LOG_STD_MIN, MLPDiscriminator, make_discriminator
from arc_jax.types import Transition
from envs.registry import make_env
from experiments.analyses.driving_report import (
    ALGOS,
    FIXED_TOY_SETTINGS,
    TOY_SETTINGS,
    action_error,
    driving_demos,
    train,
)


def _fixed_batches(n: int = 128, dim: int = 3):
    k1, k2 = jax.random.split(jax.random.PRNGKey(0))
    expert = 0.5 + 0.3 * jax.random.normal(k1, (n, dim))
    policy = -0.5 + 0.3 * jax.random.normal(k2, (n, dim))
    return expert, policy


@pytest.mark.parametrize("kind", ["mlp", "resnet"])
def test_discriminator_loss_falls_on_fixed_batches(kind):
    expert, policy = _fixed_batches()
    disc = Discriminator(make_discriminator(kind, (32, 32)), lr=1e-3)
    state = disc.init(jax.random.PRNGKey(1), expert.shape[1])

    @jax.jit
    def steps(state, key):
        def one(state, k):
            state, metrics = disc.update(state, expert, policy, k)
            return state, metrics["disc_loss"]

        return jax.lax.scan(one, state, jax.random.split(key, 100))

    state, bce = steps(state, jax.random.PRNGKey(2))
    assert float(bce[-1]) < 0.5 * float(bce[0]), (float(bce[0]), float(bce[-1]))
    # Logits on the mixed batch, as in training (batch norm normalises over the batch it is given).
    logit, _ = disc.logits(state.params, state.batch_stats, jnp.concatenate([expert, policy]), train=True)
    expert_logit, policy_logit = logit[: expert.shape[0]], logit[expert.shape[0]:]
    assert float(jnp.mean(expert_logit)) > float(jnp.mean(policy_logit)) + 1.0
    assert float(jnp.mean(expert_logit > 0)) > 0.95 and float(jnp.mean(policy_logit < 0)) > 0.95
    assert int(state.steps) == 100


def test_reward_transforms_at_chosen_logits():
    logits = jnp.array([0.0, 2.0, -2.0, 10.0, 15.0, -15.0])
    clipped = np.clip(np.asarray(logits, np.float64), -10, 10)  # 15 behaves as 10, -15 as -10
    sigmoid = 1.0 / (1.0 + np.exp(-clipped))
    expected = {
        "gail": np.log(sigmoid),
        "gail_paper": -np.log(1.0 - sigmoid),
        "f_max_rkl": clipped,
        "airl": clipped,
    }
    for name, value in expected.items():
        np.testing.assert_allclose(reward_from_logit(logits, name), value, rtol=1e-5, atol=1e-6, err_msg=name)
        np.testing.assert_allclose(reward_from_logit(logits, name, 0.2), 0.2 * value, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(reward_from_logit(jnp.array([0.0]), "gail"), [np.log(0.5)], rtol=1e-6)
    with pytest.raises(ValueError, match="unknown reward transform"):
        reward_from_logit(logits, "nope")


def test_logit_clip_bounds_the_reward_and_its_action_gradient():
    # A linear discriminator l(obs, a) = w.x + b with the pair's logit at -15: beyond the default
    # clip the reward is -10 and flat in the action; with logit_clip=20 it is l and moves with a.
    net = MLPDiscriminator(hidden=())
    w = jnp.array([[0.0], [2.0]])  # the logit's slope in the action is 2
    for clip, value, slope in ((10.0, -10.0, 0.0), (20.0, -15.0, 2.0)):
        disc = Discriminator(net, logit_clip=clip)
        state = disc.init(jax.random.PRNGKey(0), 2)
        params = jax.tree_util.tree_map(lambda x: x, state.params)
        params["MLP_0"]["Dense_0"]["kernel"] = w
        params["MLP_0"]["Dense_0"]["bias"] = jnp.array([-15.0])
        reward_fn = disc.reward_fn(state.replace(params=params), "f_max_rkl", 1.0)
        obs, action = jnp.zeros((1, 1)), jnp.zeros((1, 1))
        r, grad = jax.value_and_grad(lambda a, f=reward_fn, o=obs: jnp.sum(f(o, a)))(action)
        np.testing.assert_allclose(r, value, rtol=1e-6)
        np.testing.assert_allclose(grad, [[slope]], rtol=1e-6)
        # the loss clips at the same bound: a policy logit of -15 costs softplus(-clip) or softplus(-15)
        _, (_, metrics) = disc.loss(params, state.batch_stats, jnp.zeros((1, 2)) + 20.0, jnp.zeros((1, 2)),
                                    jax.random.PRNGKey(1))
        np.testing.assert_allclose(metrics["policy_logit"], value, rtol=1e-6)
    np.testing.assert_allclose(reward_from_logit(jnp.array([15.0]), "airl", clip=20.0), [15.0])
    with pytest.raises(ValueError, match="logit_clip must be positive"):
        Discriminator(net, logit_clip=0.0)


def test_gradient_penalty_of_a_linear_discriminator():
    # hidden=() makes the MLP discriminator one Dense layer: l(x) = w.x + b, so ||grad_x l|| = ||w||.
    disc = Discriminator(MLPDiscriminator(hidden=()), gp_weight=4.0)
    expert, policy = _fixed_batches(dim=4)
    state = disc.init(jax.random.PRNGKey(0), 4)
    for scale in (0.1, 1.0, 3.0):
        w = jnp.linspace(-1.0, 1.0, 4)[:, None] * scale
        params = jax.tree_util.tree_map(lambda x: x, state.params)
        params["MLP_0"]["Dense_0"]["kernel"] = w
        total, (_, metrics) = disc.loss(params, state.batch_stats, expert, policy, jax.random.PRNGKey(1))
        b = params["MLP_0"]["Dense_0"]["bias"]
        le, lp = np.clip(expert @ w + b, -10, 10)[:, 0], np.clip(policy @ w + b, -10, 10)[:, 0]
        bce = 0.5 * (np.mean(np.logaddexp(0.0, -le)) + np.mean(np.logaddexp(0.0, lp)))
        penalty = (float(jnp.linalg.norm(w)) - 1.0) ** 2  # the same for every interpolate
        np.testing.assert_allclose(metrics["disc_penalty"], penalty, rtol=1e-4, atol=1e-7)
        np.testing.assert_allclose(total, bce + 4.0 * penalty, rtol=1e-5)


def _mean_policy(params, obs):
    return params["mean"], jnp.full_like(params["mean"], LOG_STD_MIN)


def test_arc_actor_gradient_goes_through_the_discriminator():
    disc = Discriminator(make_discriminator("resnet", (16, 16)))
    disc_state = disc.init(jax.random.PRNGKey(0), 2)
    reward_fn = disc.reward_fn(disc_state, "gail", 1.0)
    agent = make_agent(AgentConfig(obs_size=1, action_size=1, critic="c", hidden=(16, 16)))
    critic_params = agent.init(jax.random.PRNGKey(1)).critic_params
    obs = jnp.linspace(-1.0, 1.0, 16)[:, None]
    params = {"mean": jnp.linspace(-0.5, 0.5, 16)[:, None]}
    key = jax.random.PRNGKey(2)
    grad = jax.grad(
        lambda p: losses.actor_loss(p, _mean_policy, obs, key, 0.0, critic_params, agent.critic_fn, reward_fn)[0]
    )(params)["mean"]
    action = jnp.tanh(params["mean"])
    grad_r = jax.grad(lambda a: jnp.sum(reward_fn(obs, a)))(action)
    grad_c = jax.grad(lambda a: jnp.sum(jnp.min(agent.critic_fn(critic_params, obs, a), axis=0)))(action)
    assert float(jnp.max(jnp.abs(grad_r))) > 1e-3
    np.testing.assert_allclose(grad, -(grad_r + grad_c) * (1 - action**2) / 16, rtol=1e-3, atol=1e-7)


def _sgd_agent(critic: str):
    """An agent whose actor moves by exactly its gradient: Adam's first step is ~lr * sign(grad), which
    would hide how large a difference in the gradient is."""
    agent = make_agent(AgentConfig(obs_size=1, action_size=1, critic=critic, hidden=(16, 16)))
    return dataclasses.replace(agent, actor_opt=optax.sgd(1.0))


@pytest.mark.parametrize(
    "algo, critic, differentiates",
    [("gail", "q", False), ("f_max_rkl", "q", False), ("arc_gail", "c", True), ("arc_f_max_rkl", "c", True),
     ("naive_diff_gail", "none", True), ("naive_diff_f_max_rkl", "none", True)],
)
def test_algorithm_table_decides_reward_differentiation(algo, critic, differentiates, driving_spec, toy_demos):
    trainer = Trainer(driving_spec, TrainConfig(algo, **TOY_SETTINGS), toy_demos)
    assert trainer.agent.config.critic == critic
    assert trainer.agent.config.differentiates_reward is differentiates
    assert trainer.transform == get_algorithm(algo).transform
    # SARC and Naive-Diff: the actor update with two different discriminators differs. SAC: the
    # reward enters as a constant at the stored pairs, the update equal to one on that stored reward.
    disc_a = trainer.disc.init(jax.random.PRNGKey(0), 2)
    disc_b = trainer.disc.init(jax.random.PRNGKey(1), 2)
    agent = _sgd_agent(critic)
    state = agent.init(jax.random.PRNGKey(0))
    obs = jnp.linspace(0.0, 1.0, 16)[:, None]
    batch = Transition(obs, jnp.full((16, 1), 0.1), jnp.zeros(16), obs, jnp.zeros(16))
    reward_a, reward_b = (trainer.disc.reward_fn(d, trainer.transform, 1.0) for d in (disc_a, disc_b))
    if differentiates:
        inputs = [(batch, reward_a), (batch, reward_b)]
    else:
        inputs = [(batch, reward_a), (batch.replace(reward=reward_a(batch.obs, batch.action)), None)]
    after = [agent.update(state, b, r, jax.random.PRNGKey(3))[0] for b, r in inputs]
    diff = max(float(jnp.max(jnp.abs(x - y))) for x, y in
               zip(jax.tree.leaves(after[0].actor_params), jax.tree.leaves(after[1].actor_params), strict=True))
    assert (diff > 1e-4) if differentiates else (diff == 0.0), diff
    if critic == "none":
        for x, y in zip(jax.tree.leaves(state.critic_params), jax.tree.leaves(after[0].critic_params), strict=True):
            np.testing.assert_array_equal(x, y)


def test_batch_norm_modes():
    disc = Discriminator(make_discriminator("resnet", (16, 16)), bn_mode="batch")
    state = disc.init(jax.random.PRNGKey(0), 2)
    # Make the running statistics differ from the init (as after training) so that 'running' is a real mode.
    _, stats = disc.logits(state.params, state.batch_stats, 3.0 + jax.random.normal(jax.random.PRNGKey(1), (64, 2)),
                           train=True)
    state = state.replace(batch_stats=stats)
    obs_a, obs_b = jnp.array([[0.1], [0.2], [0.3]]), jnp.array([[0.1], [5.0], [-4.0]])
    action = jnp.array([[0.1], [0.5], [-0.5]])
    batch_reward = disc.reward_fn(state, "f_max_rkl", 1.0)
    assert abs(float(batch_reward(obs_a, action)[0] - batch_reward(obs_b, action)[0])) > 1e-3
    running = Discriminator(disc.net, bn_mode="running").reward_fn(state, "f_max_rkl", 1.0)
    np.testing.assert_allclose(running(obs_a, action)[0], running(obs_b, action)[0], rtol=1e-6)
    np.testing.assert_allclose(running(obs_a[:1], action[:1]), running(obs_a, action)[:1], rtol=1e-6)


def test_discriminator_without_batch_norm(driving_spec, toy_demos):
    """disc_bn='none': the ResNet keeps its residual blocks but has no batch statistics, so a pair's
    reward does not depend on the batch it is scored in, and training updates no statistics."""
    trainer = Trainer(driving_spec, TrainConfig("arc_gail", **dict(TOY_SETTINGS, disc_bn="none")), toy_demos)
    state = trainer.disc.init(jax.random.PRNGKey(0), 2)
    assert state.batch_stats == {}
    kernels = [k for k in state.params if k.startswith("Dense")]
    assert len(kernels) == 2 + len(trainer.cfg.disc_hidden), kernels
    reward = trainer.disc.reward_fn(state, "f_max_rkl", 1.0)
    obs_a, obs_b = jnp.array([[0.1], [0.2], [0.3]]), jnp.array([[0.1], [5.0], [-4.0]])
    action = jnp.array([[0.1], [0.5], [-0.5]])
    np.testing.assert_allclose(reward(obs_a, action)[0], reward(obs_b, action)[0], rtol=1e-6)
    expert_x, policy_x = jnp.ones((8, 2)), jnp.zeros((8, 2))
    new_state, _ = trainer.disc.update(state, expert_x, policy_x, jax.random.PRNGKey(1))
    assert new_state.batch_stats == {}
    with pytest.raises(ValueError, match="none"):
        Discriminator(make_discriminator("resnet"), bn_mode="off")
    with pytest.raises(ValueError, match="without batch norm"):  # the mode and the network must agree
        Discriminator(make_discriminator("resnet"), bn_mode="none").init(jax.random.PRNGKey(0), 2)


# -- every algorithm on the driving toy, through one entry point -----------------------------------------

TINY = dict(TOY_SETTINGS, total_steps=3000, eval_every=3000, disc_pretrain_steps=20)


@pytest.fixture(scope="module")
def toy_algorithm_runs(driving_spec, toy_demos):
    runs = {}
    for algo in ALGOS:
        cfg = TrainConfig(algo, **TINY)
        if algo == "bc":
            cfg = cfg.replace(total_steps=1000, eval_every=1000)
        trainer = Trainer(driving_spec, cfg, toy_demos)
        state = trainer.init([0])
        initial_critic = jax.device_get(state.agent.critic_params)  # the chunk donates its input
        state, metrics = train(trainer, state)
        evaluation = trainer.evaluate(state, jax.random.PRNGKey(11))
        runs[algo] = dict(state=jax.device_get(state), metrics=metrics, evaluation=evaluation,
                          initial_critic=initial_critic, error=action_error(evaluation))
        print(f"{algo}: return {evaluation['returns'].mean():.3f}, action error {runs[algo]['error']}")
    return runs


@pytest.mark.parametrize("algo", ALGOS)
def test_every_algorithm_trains_without_nan(algo, toy_algorithm_runs):
    run = toy_algorithm_runs[algo]
    assert bool(np.all(run["metrics"]["finite"]))
    assert np.all(np.isfinite(run["evaluation"]["returns"]))
    assert int(run["state"].iterations[0]) > 0
    if algo == "bc":
        assert float(np.mean(run["metrics"]["bc_loss"])) < 1e-3
    elif algo.startswith("naive_diff"):
        # No critic at all: the critic parameters and their targets never move.
        initial, final = jax.tree.leaves(run["initial_critic"]), jax.tree.leaves(run["state"].agent.critic_params)
        for x, y in zip(initial, final, strict=True):
            np.testing.assert_array_equal(x, y)
        assert "critic_loss" not in run["metrics"]
    else:
        assert "critic_loss" in run["metrics"]
        initial, final = jax.tree.leaves(run["initial_critic"]), jax.tree.leaves(run["state"].agent.critic_params)
        moved = [not np.array_equal(x, y) for x, y in zip(initial, final, strict=True)]
        assert all(moved)


@pytest.fixture(scope="module")
def fixed_horizon_runs(tmp_path_factory):
    """arc_gail and gail on driving1d_fixed (no termination at the goal: on driving1d, log D < 0 at every
    step pays every GAIL variant to rush the goal; envs/driving1d.py), seeds 0 and 1, 5000 env steps."""
    spec = make_env("driving1d_fixed")
    demos = driving_demos(spec, str(tmp_path_factory.mktemp("fixed_demos")))
    errors = {}
    for algo in ("arc_gail", "gail"):
        cfg = TrainConfig(algo, **dict(FIXED_TOY_SETTINGS, total_steps=5000, eval_every=5000))
        trainer = Trainer(spec, cfg, demos)
        state, metrics = train(trainer, trainer.init([0, 1]))
        evaluation = trainer.evaluate(state, jax.random.PRNGKey(11))
        assert bool(np.all(metrics["finite"])) and np.all(np.isfinite(evaluation["returns"]))
        errors[algo] = action_error(evaluation)
    return errors


def test_arc_gail_learns_the_expert_action_profile(fixed_horizon_runs):
    # Measured (seeds 0-3): arc_gail 0.006 - 0.029, gail 0.51 - 0.83 (it drives a ~ 1 to the goal).
    # An ARC actor that stopped differentiating the reward is a GAIL actor and fails the bound.
    arc, gail = fixed_horizon_runs["arc_gail"], fixed_horizon_runs["gail"]
    print(f"mean |a - expert(x)| before the goal on driving1d_fixed: arc_gail {arc}, gail {gail}")
    assert np.all(arc < 0.05), (arc, gail)
