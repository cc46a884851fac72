"""Networks: tanh-squashed Gaussian actor, twin critics (Q or C), and the two discriminators.

All are flax.linen modules. Inputs are already normalised observations; actions lie in [-1, 1].
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "relu": nn.relu,
    "tanh": nn.tanh,
    "elu": nn.elu,
    "leaky_relu": nn.leaky_relu,
    "swish": nn.swish,  # x * sigmoid(x): Brax's PPO networks (experiments.ppo_expert)
}


def activation(name: str) -> Callable[[jax.Array], jax.Array]:
    if name not in ACTIVATIONS:
        raise ValueError(f"unknown activation '{name}'; choose one of {sorted(ACTIVATIONS)}")
    return ACTIVATIONS[name]


class MLP(nn.Module):
    """Dense layers with `act` between them; the last layer of size `out` is linear (if given)."""

    hidden: Sequence[int]
    act: str = "relu"
    out: int | None = None

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        f = activation(self.act)
        for width in self.hidden:
            x = f(nn.Dense(width)(x))
        if self.out is not None:
            x = nn.Dense(self.out)(x)
        return x


class Actor(nn.Module):
    """Gaussian policy with two heads. obs [B, o] -> (mean [B, a], log_std [B, a] in [-20, 2])."""

    action_size: int
    hidden: Sequence[int] = (256, 256)
    act: str = "relu"

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        h = MLP(self.hidden, self.act)(obs)
        mean = nn.Dense(self.action_size, name="mean")(h)
        log_std = nn.Dense(self.action_size, name="log_std")(h)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


def squashed_sample(mean: jax.Array, log_std: jax.Array, key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Reparameterised a = tanh(u), u ~ N(mean, std). Returns (action [B, a], log_prob [B]).

    log pi(a) = log N(u) - sum log(1 - tanh(u)^2), with the correction written as
    2 (log 2 - u - softplus(-2u)), which is exact and stable for large |u|.
    """
    std = jnp.exp(log_std)
    noise = jax.random.normal(key, mean.shape, mean.dtype)
    u = mean + std * noise
    log_normal = -0.5 * jnp.square(noise) - log_std - 0.5 * jnp.log(2.0 * jnp.pi)
    correction = 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))
    return jnp.tanh(u), jnp.sum(log_normal - correction, axis=-1)


def deterministic_action(mean: jax.Array) -> jax.Array:
    """The deterministic policy used for evaluation and export: tanh(mean)."""
    return jnp.tanh(mean)


class TwinCritic(nn.Module):
    """Two independent critics. (obs [B, o], action [B, a]) -> values [2, B]."""

    hidden: Sequence[int] = (256, 256)
    act: str = "relu"

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        x = jnp.concatenate([obs, action], axis=-1)
        twins = nn.vmap(
            MLP,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=None,
            out_axes=0,
            axis_size=2,
        )(self.hidden, self.act, 1)
        return twins(x)[..., 0]


class MLPDiscriminator(nn.Module):
    """The standard-AIL discriminator: MLP (128, 128) tanh -> logit [B]."""

    hidden: Sequence[int] = (128, 128)
    act: str = "tanh"

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = True) -> jax.Array:
        del train  # no batch statistics in this architecture
        return MLP(self.hidden, self.act, 1)(x)[..., 0]


class ResNetDiscriminator(nn.Module):
    """ARC's discriminator: Linear(in, w), `blocks` times h <- h + LeakyReLU(BatchNorm(Linear(h))), Linear(w, 1).

    train=True normalises with the batch's own statistics (and updates the running ones when the
    `batch_stats` collection is mutable); train=False uses the running statistics. With
    batch_norm=False the blocks are h <- h + LeakyReLU(Linear(h)).

    The reference's `ResNetAIRLDisc(num_layer_blocks=N)` (baselines/discrim.py:92-102) builds N - 1
    blocks: its configs' `num_layer_blocks: 2` is one block. Its LeakyReLU is PyTorch's default,
    slope 0.01 (discrim.py:84, `nn.LeakyReLU()`).
    """

    width: int = 128
    blocks: int = 2
    batch_norm: bool = True
    leaky_slope: float = 0.2

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = True) -> jax.Array:
        h = nn.Dense(self.width)(x)
        for _ in range(self.blocks):
            z = nn.Dense(self.width)(h)
            if self.batch_norm:
                z = nn.BatchNorm(use_running_average=not train, momentum=0.9, epsilon=1e-5)(z)
            h = h + nn.leaky_relu(z, negative_slope=self.leaky_slope)
        return nn.Dense(1)(h)[..., 0]


def make_discriminator(
    kind: str,
    hidden: Sequence[int] = (128, 128),
    act: str = "tanh",
    batch_norm: bool = True,
    blocks: int | None = None,
    leaky_slope: float = 0.2,
) -> nn.Module:
    """`batch_norm`, `blocks` and `leaky_slope` concern the ResNet only (the MLP has none of them).

    The ResNet's width is hidden[0]; its number of residual blocks is `blocks`, or len(hidden) when
    None (one block per entry: hidden=(128, 128) is two blocks of 128).
    """
    if kind == "mlp":
        return MLPDiscriminator(tuple(hidden), act)
    if kind == "resnet":
        if not hidden:
            raise ValueError("the ResNet discriminator needs a width: disc_hidden must have an entry, e.g. [128]")
        n_blocks = len(hidden) if blocks is None else blocks
        if isinstance(n_blocks, bool) or not isinstance(n_blocks, int) or n_blocks < 0:
            raise ValueError(
                f"disc_blocks must be an integer >= 0 or null (one block per disc_hidden entry), got {blocks!r}"
            )
        if isinstance(leaky_slope, bool) or not isinstance(leaky_slope, (int, float)) or not 0.0 <= leaky_slope < 1.0:
            raise ValueError(f"disc_leaky_slope must be a number in [0, 1), got {leaky_slope!r}")
        return ResNetDiscriminator(
            width=int(hidden[0]), blocks=n_blocks, batch_norm=batch_norm, leaky_slope=float(leaky_slope)
        )
    raise ValueError(f"unknown discriminator '{kind}'; choose 'mlp' or 'resnet'")
