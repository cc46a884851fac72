"""Adversarial imitation: discriminator state, its loss (BCE + gradient penalty), and AIL rewards.

The discriminator sees x = [normalised obs, action] and outputs a logit l, clipped to [-10, 10]
(`logit_clip`, the SPEC's and the reference's 10) in its loss and in the reward; D = sigmoid(l).
Beyond the clip the reward is flat in the action: such pairs give the ARC actor no reward
gradient. Expert pairs are labelled 1, policy (replay) pairs 0. The two-sided gradient
penalty 4.0 * mean (||grad_x l(x_hat)|| - 1)^2 is taken on random interpolates x_hat, of the raw
logit (`gp_logit="raw"`) or of the clipped one (`"clipped"`, the reference's: its discriminator
clamps inside `forward`, baselines/discrim.py:110-111, and the penalty differentiates that output,
baselines/adv_smm.py:394-401). With the clipped logit an interpolate beyond the clip has a zero
input gradient: its penalty term is the constant (0 - 1)^2 = 1, with no gradient in the parameters.

Rewards from the logit (times `reward_scale`):

| transform    | r(s, a)                        |
| ------------ | ------------------------------ |
| `gail`       | log D = -softplus(-l)          |  (the reference code's GAIL reward)
| `gail_paper` | -log(1 - D) = softplus(l)      |  (the paper's table)
| `f_max_rkl`  | l = log D - log(1 - D)         |
| `airl`       | l                              |
"""

from __future__ import annotations

from collections.abc import Callable

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

LOGIT_CLIP = 10.0
REWARD_TRANSFORMS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "gail": lambda logit: -jax.nn.softplus(-logit),
    "gail_paper": lambda logit: jax.nn.softplus(logit),
    "f_max_rkl": lambda logit: logit,
    "airl": lambda logit: logit,
}
BN_MODES = ("batch", "running", "none")  # "none": a discriminator without batch norm
GP_LOGITS = ("raw", "clipped")  # the logit the gradient penalty differentiates


def reward_from_logit(
    logit: jax.Array,
    transform: str | tuple[str, ...],
    reward_scale: float = 1.0,
    clip: float = LOGIT_CLIP,
    index: jax.Array | None = None,
) -> jax.Array:
    """The AIL reward of a (raw) logit: the logit is clipped to [-clip, clip] first.

    transform: a name, or a tuple of names with `index` (an int32 scalar, data: per vmapped member)
    choosing one, so algorithms that differ only in their reward share one program.
    """
    names = (transform,) if isinstance(transform, str) else tuple(transform)
    unknown = [t for t in names if t not in REWARD_TRANSFORMS]
    if unknown:
        raise ValueError(f"unknown reward transform {unknown[0]!r}; choose one of {sorted(REWARD_TRANSFORMS)}")
    clipped = jnp.clip(logit, -clip, clip)
    if len(names) == 1:
        return reward_scale * REWARD_TRANSFORMS[names[0]](clipped)
    return reward_scale * jax.lax.switch(index, [REWARD_TRANSFORMS[t] for t in names], clipped)


@struct.dataclass
class DiscState:
    params: dict
    batch_stats: dict  # running batch-norm statistics ({} for the MLP discriminator)
    opt_state: optax.OptState
    steps: jax.Array


class Discriminator:
    """A discriminator network with its optimiser and loss; all methods are pure."""

    def __init__(
        self,
        net: nn.Module,
        lr: float = 3e-4,
        beta1: float = 0.0,
        gp_weight: float = 4.0,
        bn_mode: str = "running",
        logit_clip: float = LOGIT_CLIP,
        gp_logit: str = "raw",
    ):
        if bn_mode not in BN_MODES:
            raise ValueError(f"unknown disc batch-norm mode '{bn_mode}'; choose one of {BN_MODES}")
        if gp_logit not in GP_LOGITS:
            raise ValueError(f"unknown gp_logit '{gp_logit}'; choose one of {GP_LOGITS}")
        if not logit_clip > 0:
            raise ValueError(f"logit_clip must be positive, got {logit_clip}")
        self.net = net
        self.logit_clip = float(logit_clip)
        self.opt = optax.adam(lr, b1=beta1)
        self.gp_weight = gp_weight
        self.bn_mode = bn_mode
        self.gp_logit = gp_logit

    def init(self, key: jax.Array, input_size: int) -> DiscState:
        variables = self.net.init(key, jnp.zeros((2, input_size)), train=False)
        if self.bn_mode == "none" and variables.get("batch_stats"):
            raise ValueError("disc batch-norm mode 'none' needs a discriminator built without batch norm")
        params = variables["params"]
        return DiscState(
            params=params,
            batch_stats=variables.get("batch_stats", {}),
            opt_state=self.opt.init(params),
            steps=jnp.zeros((), jnp.int32),
        )

    def logits(self, params, batch_stats, x: jax.Array, train: bool) -> tuple[jax.Array, dict]:
        """Raw (unclipped) logits [B] and the updated running statistics (unchanged if not train)."""
        variables = {"params": params, "batch_stats": batch_stats}
        if train and batch_stats:
            logit, updates = self.net.apply(variables, x, train=True, mutable=["batch_stats"])
            return logit, updates["batch_stats"]
        return self.net.apply(variables, x, train=train), batch_stats

    def reward_fn(self, state: DiscState, transform: str | tuple[str, ...], reward_scale: float, index=None):
        """r(obs_n [B, o], action [B, a]) -> [B], differentiable in the action (`reward_from_logit`).

        In 'batch' mode batch norm uses the statistics of the batch it is given (as the reference
        does, also inside the actor and critic losses); in 'running' mode the running ones.
        Running statistics are never updated here.
        """
        train = self.bn_mode == "batch"

        def reward(obs: jax.Array, action: jax.Array) -> jax.Array:
            x = jnp.concatenate([obs, action], axis=-1)
            logit, _ = self.logits(state.params, state.batch_stats, x, train=train)
            return reward_from_logit(logit, transform, reward_scale, self.logit_clip, index)

        return reward

    def loss(self, params, batch_stats, expert_x, policy_x, key) -> tuple[jax.Array, tuple[dict, dict]]:
        """BCE (expert 1, policy 0) + gradient penalty. expert_x, policy_x: [B, o + a]."""
        x = jnp.concatenate([expert_x, policy_x], axis=0)
        logit, new_stats = self.logits(params, batch_stats, x, train=True)
        logit = jnp.clip(logit, -self.logit_clip, self.logit_clip)
        n = expert_x.shape[0]
        expert_logit, policy_logit = logit[:n], logit[n:]
        bce = 0.5 * (jnp.mean(jax.nn.softplus(-expert_logit)) + jnp.mean(jax.nn.softplus(policy_logit)))

        eps = jax.random.uniform(key, (n, 1))
        x_hat = eps * expert_x + (1.0 - eps) * policy_x

        def summed_logit(xh):
            logit = self.logits(params, batch_stats, xh, train=True)[0]
            if self.gp_logit == "clipped":
                logit = jnp.clip(logit, -self.logit_clip, self.logit_clip)
            return jnp.sum(logit)

        grad = jax.grad(summed_logit)(x_hat)
        grad_norm = jnp.sqrt(jnp.sum(jnp.square(grad), axis=-1) + 1e-12)
        penalty = jnp.mean(jnp.square(grad_norm - 1.0))
        total = bce + self.gp_weight * penalty
        metrics = {
            "disc_loss": bce,
            "disc_penalty": penalty,
            "expert_logit": jnp.mean(expert_logit),
            "policy_logit": jnp.mean(policy_logit),
            "disc_accuracy": 0.5 * (jnp.mean(expert_logit > 0) + jnp.mean(policy_logit < 0)),
        }
        return total, (new_stats, metrics)

    def update(self, state: DiscState, expert_x, policy_x, key) -> tuple[DiscState, dict]:
        grads, (new_stats, metrics) = jax.grad(self.loss, has_aux=True)(
            state.params, state.batch_stats, expert_x, policy_x, key
        )
        updates, opt_state = self.opt.update(grads, state.opt_state, state.params)
        return (
            DiscState(
                params=optax.apply_updates(state.params, updates),
                batch_stats=new_stats,
                opt_state=opt_state,
                steps=state.steps + 1,
            ),
            metrics,
        )
