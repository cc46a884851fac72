"""Behaviour cloning: which expert rows a gradient step sees, and the regression loss.

Two styles (`bc_style`); both regress the expert's actions (tanh'd, in [-1, 1]) with Adam
(`actor_lr`), `bc_batch_size` rows a step, `total_steps` gradient steps, on the observations the
run's normaliser gives (`normalise_obs`):

- `mean` (ours): each step draws its rows uniformly at random; the loss is the mean over the batch
  and the action dimensions of (tanh(mean(s)) - a)^2, the deterministic policy's error.
- `reference` (the authors' `mse_bc`, Ankur-Deka/Actor-Residual-Critic baselines/bc.py:70-87):
  passes over the M expert rows in their stored order, batch k of a pass being rows [kB, (k+1)B),
  no shuffle, the last M mod B rows never used (bc.py:75-77); the loss is the mean over the batch of
  the squared error summed over action dimensions (bc.py:78-79) of a reparameterised tanh-squashed
  sample, tanh(u) with u ~ N(mean, std): `sac_agent.ac.pi(obs)[0]` is the actor's forward pass with
  its default `deterministic=False` (common/sac_agent.py:50-79). The reference runs
  `bc.epochs // bc.eval_freq` = 10000 // 100 = 100 single passes (bc.py:166-168, the `bc:` block of
  configs/samples/agents/*.yml) with batch 256 (bc.py:72), on raw observations (bc.py:133, 141-143:
  no `obs_mean` / `obs_std`, unlike the AIL runs, baselines/main_samples.py:88-94).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from arc_jax.networks import squashed_sample

BC_STYLES = ("mean", "reference")


def check(style: str, num_rows: int, batch_size: int) -> None:
    """Raise ValueError (one line) for a style or batch size that cannot run on `num_rows` expert rows."""
    if style not in BC_STYLES:
        raise ValueError(f"unknown bc_style '{style}'; choose one of {BC_STYLES}")
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"bc_batch_size must be a positive integer, got {batch_size!r}")
    if style == "reference" and num_rows < batch_size:
        raise ValueError(
            f"bc_style=reference takes whole batches in order: bc_batch_size ({batch_size}) exceeds the "
            f"{num_rows} expert rows (use more expert_episodes or a smaller bc_batch_size)"
        )


def batch_rows(style: str, step: jax.Array, key: jax.Array, num_rows: int, batch_size: int) -> jax.Array:
    """Row indices [batch_size] into the expert's flattened transitions for gradient step `step`."""
    if style == "reference":
        k = jnp.mod(step, num_rows // batch_size)
        return k * batch_size + jnp.arange(batch_size)
    return jax.random.randint(key, (batch_size,), 0, num_rows)


def loss(style: str, policy_fn, params, obs: jax.Array, target: jax.Array, key: jax.Array) -> jax.Array:
    """The BC loss of actor `params`. policy_fn(params, obs [B, o]) -> (mean, log_std) [B, a]; target [B, a]."""
    mean, log_std = policy_fn(params, obs)
    if style == "reference":
        action = squashed_sample(mean, log_std, key)[0]
        return jnp.mean(jnp.sum(jnp.square(action - target), axis=-1))
    return jnp.mean(jnp.square(jnp.tanh(mean) - target))
