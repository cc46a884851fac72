"""The reference code's choices as settings: each one changes what it should, and only that.

disc_blocks (residual blocks apart from the width), disc_leaky_slope, gp_logit (penalty on the raw or
the clipped logit), random_warmup (random or policy warm-up) and bc_style (ours or the reference's BC).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from arc_jax import bc
from arc_jax.ail import Discriminator
from arc_jax.config import TrainConfig
from arc_jax.loop import Trainer
from arc_jax.networks import MLPDiscriminator, make_discriminator, squashed_sample
from experiments.analyses.driving_report import TOY_SETTINGS


def _dense_and_bn(params: dict) -> tuple[int, int]:
    return sum(k.startswith("Dense") for k in params), sum(k.startswith("BatchNorm") for k in params)


@pytest.mark.parametrize("blocks", [0, 1, 3])
def test_disc_blocks_sets_the_number_of_residual_blocks_apart_from_the_width(blocks):
    net = make_discriminator("resnet", (32,), blocks=blocks)
    params = net.init(jax.random.PRNGKey(0), jnp.zeros((2, 5)), train=False)["params"]
    assert _dense_and_bn(params) == (2 + blocks, blocks)  # Linear(in, w), one Linear per block, Linear(w, 1)
    assert params["Dense_0"]["kernel"].shape == (5, 32)
    # None keeps the old rule: one block per disc_hidden entry
    net = make_discriminator("resnet", (16, 16, 16))
    assert _dense_and_bn(net.init(jax.random.PRNGKey(0), jnp.zeros((2, 5)), train=False)["params"]) == (5, 3)


def test_disc_settings_reach_the_trainers_discriminator(driving_spec, toy_demos):
    cfg = TrainConfig("arc_gail", **dict(TOY_SETTINGS, disc_blocks=1, disc_leaky_slope=0.01, gp_logit="clipped"))
    trainer = Trainer(driving_spec, cfg, toy_demos)
    assert (trainer.disc.net.blocks, trainer.disc.net.width, trainer.disc.net.leaky_slope) == (1, 64, 0.01)
    assert trainer.disc.gp_logit == "clipped"
    default = Trainer(driving_spec, TrainConfig("arc_gail", **TOY_SETTINGS), toy_demos)
    assert (default.disc.net.blocks, default.disc.net.leaky_slope, default.disc.gp_logit) == (2, 0.2, "raw")


def test_leaky_slope_is_the_blocks_negative_slope():
    x = jax.random.normal(jax.random.PRNGKey(1), (64, 3))
    nets = {s: make_discriminator("resnet", (8,), batch_norm=False, blocks=1, leaky_slope=s) for s in (0.01, 0.2)}
    params = nets[0.2].init(jax.random.PRNGKey(0), x, train=False)  # the slope has no parameters
    out = {s: np.asarray(net.apply(params, x, train=False)) for s, net in nets.items()}
    p = jax.tree_util.tree_map(np.asarray, params["params"])
    for s in (0.01, 0.2):  # by hand: h = W0 x + b0; h + leaky(W1 h + b1, s); W2 . + b2
        h = np.asarray(x) @ p["Dense_0"]["kernel"] + p["Dense_0"]["bias"]
        z = h @ p["Dense_1"]["kernel"] + p["Dense_1"]["bias"]
        h = h + np.where(z >= 0, z, s * z)
        by_hand = (h @ p["Dense_2"]["kernel"] + p["Dense_2"]["bias"])[:, 0]
        np.testing.assert_allclose(out[s], by_hand, rtol=1e-5, atol=1e-6)
    assert np.max(np.abs(out[0.01] - out[0.2])) > 1e-3


def test_bad_reference_settings_are_refused():
    with pytest.raises(ValueError, match="disc_blocks"):
        make_discriminator("resnet", (8,), blocks=-1)
    with pytest.raises(ValueError, match="disc_leaky_slope"):
        make_discriminator("resnet", (8,), leaky_slope=1.5)
    with pytest.raises(ValueError, match="gp_logit"):
        Discriminator(make_discriminator("mlp"), gp_logit="logit")
    with pytest.raises(ValueError, match="bc_style"):
        bc.check("median", 1000, 256)
    with pytest.raises(ValueError, match="exceeds the 100 expert rows"):
        bc.check("reference", 100, 256)


def _linear_disc_loss(gp_logit: str, bias: float):
    """A one-layer MLP discriminator l(x) = w.x + b (||grad_x l|| = ||w|| = 2 where unclipped)."""
    disc = Discriminator(MLPDiscriminator(hidden=()), gp_weight=4.0, gp_logit=gp_logit)
    state = disc.init(jax.random.PRNGKey(0), 4)
    params = {"MLP_0": {"Dense_0": {"kernel": jnp.full((4, 1), 1.0), "bias": jnp.full((1,), bias)}}}
    expert, policy = jnp.ones((16, 4)) * 0.5, -jnp.ones((16, 4)) * 0.5

    def penalty(p):
        return disc.loss(p, state.batch_stats, expert, policy, jax.random.PRNGKey(1))[1][1]["disc_penalty"]

    return float(penalty(params)), jax.grad(penalty)(params)


def test_penalty_on_the_clipped_logit():
    # |logit| <= 2 + 0: nothing clipped, both choices give (||w|| - 1)^2 = 1 and the same gradient
    raw, raw_grad = _linear_disc_loss("raw", 0.0)
    clipped, clipped_grad = _linear_disc_loss("clipped", 0.0)
    np.testing.assert_allclose([raw, clipped], [1.0, 1.0], rtol=1e-5)
    np.testing.assert_allclose(raw_grad["MLP_0"]["Dense_0"]["kernel"], clipped_grad["MLP_0"]["Dense_0"]["kernel"])
    # logit >= 48 everywhere (beyond the clip of 10): the clipped logit is flat in the input, so each
    # interpolate's term is (0 - 1)^2 = 1 with no gradient in the parameters; the raw one still sees ||w||
    raw, raw_grad = _linear_disc_loss("raw", 50.0)
    clipped, clipped_grad = _linear_disc_loss("clipped", 50.0)
    assert clipped == pytest.approx(1.0, rel=1e-5) and raw == pytest.approx(1.0, rel=1e-5)  # (0 - 1)^2, (2 - 1)^2
    assert float(jnp.max(jnp.abs(clipped_grad["MLP_0"]["Dense_0"]["kernel"]))) == 0.0
    assert float(jnp.max(jnp.abs(raw_grad["MLP_0"]["Dense_0"]["kernel"]))) > 0.1
    # with ||w|| = 4 the raw penalty is (4 - 1)^2 = 9, the clipped still 1
    disc = Discriminator(MLPDiscriminator(hidden=()), gp_logit="raw")
    state = disc.init(jax.random.PRNGKey(0), 4)
    params = {"MLP_0": {"Dense_0": {"kernel": jnp.full((4, 1), 2.0), "bias": jnp.full((1,), 50.0)}}}
    x = jnp.ones((8, 4))
    for mode, expected in (("raw", 9.0), ("clipped", 1.0)):
        disc = Discriminator(MLPDiscriminator(hidden=()), gp_logit=mode)
        metrics = disc.loss(params, state.batch_stats, x, -x, jax.random.PRNGKey(1))[1][1]
        assert float(metrics["disc_penalty"]) == pytest.approx(expected, rel=1e-5), mode


def _constant_policy(actor_params, value: float):
    """Actor params whose policy is tanh(u), u ~ N(atanh(value), e^-20): the action `value` for any obs."""

    def set_leaf(path, x):
        names = [getattr(k, "key", None) for k in path]
        if "mean" in names and names[-1] == "bias":
            return jnp.full_like(x, np.arctanh(value))
        if "log_std" in names and names[-1] == "bias":
            return jnp.full_like(x, -20.0)
        return jnp.zeros_like(x)

    return jax.tree_util.tree_map_with_path(set_leaf, actor_params)


@pytest.mark.parametrize("random_warmup", [False, True])
def test_policy_warmup_acts_with_the_policy(random_warmup, driving_spec, toy_demos):
    cfg = TrainConfig("arc_gail", **dict(TOY_SETTINGS, random_warmup=random_warmup))
    trainer = Trainer(driving_spec, cfg, toy_demos)
    state = trainer.init(seeds=[0])
    state = state.replace(agent=state.agent.replace(actor_params=_constant_policy(state.agent.actor_params, 0.3)))
    assert trainer.schedule.warmup_iterations >= 1
    state, _ = trainer.chunk(state, 0, 1)  # the first warm-up iteration
    actions = np.asarray(state.buffer.data.action[0, : cfg.train_every])
    assert int(state.buffer.size[0]) == cfg.train_every
    if random_warmup:  # uniform in [-1, 1]
        assert actions.std() > 0.3 and actions.min() < -0.5 < 0.5 < actions.max()
    else:  # the first transitions come from the policy
        np.testing.assert_allclose(actions, 0.3, atol=1e-5)


def test_bc_batches_in_order_or_at_random():
    key = jax.random.PRNGKey(0)
    starts = [int(bc.batch_rows("reference", jnp.asarray(t), key, 1000, 256)[0]) for t in range(5)]
    assert starts == [0, 256, 512, 0, 256]  # 1000 // 256 = 3 batches a pass; rows 768-999 never used
    np.testing.assert_array_equal(bc.batch_rows("reference", jnp.asarray(4), key, 1000, 256), np.arange(256, 512))
    rows = np.asarray(bc.batch_rows("mean", jnp.asarray(0), key, 1000, 256))
    assert rows.shape == (256,) and len(set(rows.tolist())) > 150 and rows.max() > 768


def test_bc_losses():
    obs = jnp.linspace(-1.0, 1.0, 32)[:, None]
    target = jnp.stack([jnp.full(32, 0.5), jnp.full(32, -0.2)], axis=-1)
    mean = jnp.stack([obs[:, 0], -obs[:, 0]], axis=-1)

    def policy(log_std):
        return lambda params, o: (mean * params, jnp.full_like(mean, log_std))

    key = jax.random.PRNGKey(3)
    ours = float(bc.loss("mean", policy(0.0), 1.0, obs, target, key))
    np.testing.assert_allclose(ours, np.mean((np.tanh(np.asarray(mean)) - np.asarray(target)) ** 2), rtol=1e-6)
    # reference: summed over the two action dims, of a sample; with std ~ 0 the sample is tanh(mean)
    np.testing.assert_allclose(float(bc.loss("reference", policy(-20.0), 1.0, obs, target, key)), 2 * ours, rtol=1e-5)
    sampled = squashed_sample(mean, jnp.zeros_like(mean), key)[0]
    expected = np.mean(np.sum((np.asarray(sampled) - np.asarray(target)) ** 2, axis=-1))
    np.testing.assert_allclose(float(bc.loss("reference", policy(0.0), 1.0, obs, target, key)), expected, rtol=1e-5)
    assert abs(expected - 2 * ours) > 1e-2
    # the sample is reparameterised: the loss has a gradient in the policy's parameters
    grad = jax.grad(lambda p: bc.loss("reference", policy(0.0), p, obs, target, key))(1.0)
    assert abs(float(grad)) > 1e-3


def test_reference_bc_trains_in_order(driving_spec, toy_demos):
    cfg = TrainConfig("bc", **dict(TOY_SETTINGS, bc_style="reference", bc_batch_size=8, total_steps=4, eval_every=4))
    trainer = Trainer(driving_spec, cfg, toy_demos)
    state = trainer.init(seeds=[0])
    state, metrics = trainer.chunk(state, 0, 4)
    assert int(state.iterations[0]) == 4 and np.isfinite(np.asarray(metrics["bc_loss"])).all()
    with pytest.raises(ValueError, match="bc_batch_size"):
        Trainer(driving_spec, cfg.replace(bc_batch_size=10**6), toy_demos)
