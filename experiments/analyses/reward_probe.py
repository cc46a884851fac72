"""What the agent's reward sees: the discriminator of a saved run, probed three ways.

    python -m experiments.analyses.reward_probe RUN_DIR [step=N] [batches=4] [out=FILE.json]

The discriminator is trained on mixed batches (256 expert + 256 replay pairs, one batch-norm call);
the ARC actor and critic compute r(s, a~) on batches of the current policy's actions alone. With
batch norm in `batch` mode (the reference's) each feature is normalised over that batch, so a
direction in which every policy sample differs from the expert is subtracted out. For each seed
the probe prints the mean logit of

- `disc`: replay pairs and expert pairs in one mixed batch, as the discriminator's step sees them;
- `policy_alone` / `expert_alone`: a batch of fresh policy actions at replay states, or of expert
  pairs, on its own with batch statistics: the reward the agent learns from in `batch` mode;
- `policy_mixed`: the same policy pairs inside a mixed batch with expert pairs;
- `policy_running`: the running statistics (the reward in `running` mode);
- `expert_running`, `expert_states_policy_sampled`, `expert_states_policy_deterministic`: the
  expert's pairs, and the expert's states with the policy's actions there (sampled, and tanh of the
  mean), with the running statistics: what tells the policy's pairs apart, its states or its actions;

- `own_states_deterministic`, `own_states_uniform`, `own_states_uniform_best`: at the replay's states
  (the policy's own), with the running statistics, the logit of the policy's deterministic action, of
  uniform random actions (the mean over `UNIFORM_DRAWS` draws), and of the best of those draws; and
  `uniform_above_deterministic`, the fraction of draws that score above the deterministic action.
  Near 0: the policy sits on a peak of the reward's action landscape at its states; near 0.5 or
  above: what its actor follows there is not the reward;

and the action gradient of the logit in each mode: the mean per-sample norm and the norm of the
batch-mean gradient (the part that moves the whole policy), and the fraction of policy pairs whose
logit lies beyond the reward's clip (|l| >= `logit_clip`, 10 by default: their reward is flat in
the action, so they give the ARC actor no gradient); and

- `actor_*`: what the actor's step follows, its loss split into its terms at one learner batch (the
  batch and reward of training, the actor's own a~ ~ pi(.|s)): the reward r(s, a~) (SARC and
  Naive-Diff), the critic min C or min Q (SARC and SAC), and the entropy bonus -alpha log pi. For each
  term, `actor_<term>_norm` is the norm of its gradient in the actor's parameters and
  `actor_<term>_share` its projection on the whole gradient over the whole gradient's squared norm
  (the shares sum to 1; a term with share near 1 is what the step follows, one near 0 or below is
  outweighed or opposed); `action_cos_reward_critic` is the cosine, per sample, of the reward's and
  the critic's gradients in the action (their mean): whether the two terms pull the action the same
  way; `actor_loss_grad_norm` is the norm of the learner's own actor loss's gradient there (the
  terms' sum is minus that gradient: the same norm); `objective_uniform_above_deterministic` is
  `uniform_above_deterministic` for the actor's objective without the entropy (r + min C for SARC,
  min Q for SAC) at the batch's states: near 0, the deterministic action sits on that objective's
  peak, so the actor has climbed what it follows. The MLP discriminator of standard AIL has no
batch norm: its three policy modes agree. Writes the rows to `out` (default
RUN_DIR/reward_probe.json).
"""

from __future__ import annotations

import json
import os
import sys

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from arc_jax import losses
from experiments.args import parse_overrides

UNIFORM_DRAWS = 32  # uniform random actions per replay state, for the action landscape


def probe_seed(trainer, state, key: jax.Array) -> dict:
    """One seed's row. state: that seed's TrainState (no seed axis)."""
    k_replay, k_expert, k_action, k_uniform = jax.random.split(key, 4)
    replay = trainer._sample(state, k_replay)
    expert_x = trainer._expert_x(state, k_expert)
    action, _ = losses.sample_policy(trainer.agent.policy_fn, state.agent.actor_params, replay.obs, k_action)
    replay_x = jnp.concatenate([replay.obs, replay.action], -1)
    n = expert_x.shape[0]
    disc, params, stats = trainer.disc, state.disc.params, state.disc.batch_stats

    def logits(x, train):
        return disc.logits(params, stats, x, train)[0]

    def running(obs, act):  # the logit of the pairs (obs [B, o], act [B, a]) under the running statistics
        return logits(jnp.concatenate([obs, act], -1), False)

    modes = {  # logit of the policy pairs x_policy [B, o + a] -> [B], one per mode
        "alone": lambda x: logits(x, True),
        "mixed": lambda x: logits(jnp.concatenate([expert_x, x]), True)[n:],
        "running": lambda x: logits(x, False),
    }
    mixed_disc = logits(jnp.concatenate([expert_x, replay_x]), True)
    # What tells the policy apart: the expert's own states with the policy's actions there, sampled
    # and deterministic (running statistics). Near the expert's logit: the states tell; far below it:
    # the actions do.
    expert_obs = expert_x[:, : replay.obs.shape[-1]]
    sampled, _ = losses.sample_policy(trainer.agent.policy_fn, state.agent.actor_params, expert_obs, k_action)
    deterministic = trainer.agent.act_deterministic(state.agent.actor_params, expert_obs)
    row = {
        "disc_replay": float(jnp.mean(mixed_disc[n:])),
        "disc_expert": float(jnp.mean(mixed_disc[:n])),
        "expert_alone": float(jnp.mean(logits(expert_x, True))),
        "expert_running": float(jnp.mean(logits(expert_x, False))),
        "expert_states_policy_sampled": float(jnp.mean(running(expert_obs, sampled))),
        "expert_states_policy_deterministic": float(jnp.mean(running(expert_obs, deterministic))),
    }
    # The reward's action landscape at the policy's own states: [B] logits, [draws, B] for uniform actions.
    own = trainer.agent.act_deterministic(state.agent.actor_params, replay.obs)
    own_logit = running(replay.obs, own)
    uniform = jax.random.uniform(k_uniform, (UNIFORM_DRAWS, *own.shape), minval=-1.0, maxval=1.0)
    uniform_logits = jax.vmap(lambda a: running(replay.obs, a))(uniform)
    row.update(
        own_states_deterministic=float(jnp.mean(own_logit)),
        own_states_uniform=float(jnp.mean(uniform_logits)),
        own_states_uniform_best=float(jnp.mean(jnp.max(uniform_logits, axis=0))),
        uniform_above_deterministic=float(jnp.mean(uniform_logits > own_logit[None])),
    )
    for name, fn in modes.items():
        policy_logits, vjp = jax.vjp(lambda a, fn=fn: fn(jnp.concatenate([replay.obs, a], -1)), action)
        (grad,) = vjp(jnp.ones_like(policy_logits))
        row[f"policy_{name}"] = float(jnp.mean(policy_logits))
        row[f"clipped_{name}"] = float(jnp.mean(jnp.abs(policy_logits) >= disc.logit_clip))
        row[f"grad_{name}_per_sample"] = float(jnp.mean(jnp.linalg.norm(grad, axis=-1)))
        row[f"grad_{name}_batch_mean"] = float(jnp.linalg.norm(jnp.mean(grad, axis=0)))
    return row


ACTOR_TERMS = ("reward", "critic", "entropy")


def actor_terms(trainer, state, key: jax.Array) -> dict:
    """The actor step's gradient split into its terms (see the module's `actor_*`). state: one seed's.

    Each term's gradient is the learner's own actor loss (`losses.actor_loss`) with that term alone,
    at the same batch and noise, its sign turned to what the actor maximises."""
    k_batch, k_action = jax.random.split(key)
    k_uniform = jax.random.fold_in(key, 2)
    batch, reward = trainer.learner_batch(state, k_batch)
    agent, actor_params = trainer.agent, state.agent.actor_params
    reward = reward if agent.config.differentiates_reward else None  # SAC's actor has no reward term
    critic_fn = None if agent.config.critic == "none" else agent.critic_fn
    critic_params, alpha = state.agent.critic_params, jnp.exp(state.agent.log_alpha)

    def loss_grad(alpha_, critic_fn_, reward_fn_):  # the actor loss's gradient, flat, with these terms
        grads = jax.grad(lambda p: losses.actor_loss(p, agent.policy_fn, batch.obs, k_action, alpha_, critic_params,
                                                     critic_fn_, reward_fn_)[0])(actor_params)
        return ravel_pytree(grads)[0]

    def critic(obs, act):
        return jnp.min(critic_fn(critic_params, obs, act), axis=0)

    alone = {"entropy": (alpha, None, None)}  # each term present: the loss's arguments with it alone
    if reward is not None:
        alone["reward"] = (0.0, None, reward)
    if critic_fn is not None:
        alone["critic"] = (0.0, critic_fn, None)
    grads = {name: -loss_grad(*args) for name, args in alone.items()}
    total = sum(grads.values())
    row = {}
    for name in ACTOR_TERMS:
        g = grads.get(name, jnp.zeros_like(total))
        row[f"actor_{name}_norm"] = float(jnp.linalg.norm(g))
        row[f"actor_{name}_share"] = float(jnp.vdot(g, total) / jnp.vdot(total, total))
    row["actor_total_norm"] = float(jnp.linalg.norm(total))
    # The whole loss at once: its gradient is minus the terms' sum.
    row["actor_loss_grad_norm"] = float(jnp.linalg.norm(loss_grad(alpha, critic_fn, reward)))
    if critic_fn is not None:  # the actor's objective (r + min C, or min Q) over the action
        def objective(act):
            return critic(batch.obs, act) + (0.0 if reward is None else reward(batch.obs, act))

        own = objective(agent.act_deterministic(actor_params, batch.obs))
        uniform = jax.random.uniform(k_uniform, (UNIFORM_DRAWS, *batch.action.shape), minval=-1.0, maxval=1.0)
        row["objective_uniform_above_deterministic"] = float(jnp.mean(jax.vmap(objective)(uniform) > own[None]))
    if reward is not None and critic_fn is not None:
        act, _ = losses.sample_policy(agent.policy_fn, actor_params, batch.obs, k_action)
        g_reward = jax.grad(lambda a: jnp.sum(reward(batch.obs, a)))(act)
        g_critic = jax.grad(lambda a: jnp.sum(critic(batch.obs, a)))(act)
        norms = jnp.linalg.norm(g_reward, axis=-1) * jnp.linalg.norm(g_critic, axis=-1)
        row["action_cos_reward_critic"] = float(jnp.mean(jnp.sum(g_reward * g_critic, -1) / jnp.maximum(norms, 1e-12)))
    return row


def probe(run_dir: str, step: int | None = None, batches: int = 4) -> list[dict]:
    """Rows per seed, each the mean over `batches` independent batches."""
    from arc_jax.runs import load_run

    loaded = load_run(run_dir, step)
    if loaded.trainer.disc is None:
        raise ValueError(f"{run_dir}: algo '{loaded.info['algo']}' has no discriminator to probe")
    rows = []
    key = jax.random.PRNGKey(0)
    trainer = loaded.trainer
    for i, seed in enumerate(loaded.info["seeds"]):
        state = jax.tree_util.tree_map(lambda x, i=i: x[i], loaded.state)
        keys = jax.random.split(jax.random.fold_in(key, i), batches)
        samples = [{**probe_seed(trainer, state, k), **actor_terms(trainer, state, jax.random.fold_in(k, 1))}
                   for k in keys]
        row = {k: sum(s[k] for s in samples) / batches for k in samples[0]}
        rows.append({"seed": seed, "env_steps": int(state.env_steps), **row})
    return rows


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    dirs = [a for a in argv if "=" not in a]
    if len(dirs) != 1:
        print("usage: python -m experiments.analyses.reward_probe RUN_DIR [step=N] [batches=4] [out=FILE.json]",
              file=sys.stderr)
        return 2
    opts = parse_overrides([a for a in argv if "=" in a], {"step": None, "batches": 4, "out": None})
    run_dir = dirs[0]
    try:
        rows = probe(run_dir, opts["step"], int(opts["batches"]))
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    keys = ["disc_expert", "disc_replay", "expert_alone", "policy_alone", "policy_mixed", "policy_running",
            "expert_running", "expert_states_policy_sampled", "expert_states_policy_deterministic",
            "own_states_deterministic", "own_states_uniform", "own_states_uniform_best", "uniform_above_deterministic"]
    print("| seed | env steps | " + " | ".join(keys) + " | grad alone (sample / mean) | grad mixed | grad running"
          " | clipped alone / mixed / running |")
    print("| --- " * (len(keys) + 6) + "|")
    for r in rows:
        grads = [f"{r[f'grad_{m}_per_sample']:.3g} / {r[f'grad_{m}_batch_mean']:.3g}"
                 for m in ("alone", "mixed", "running")]
        clipped = " / ".join(f"{r[f'clipped_{m}']:.3f}" for m in ("alone", "mixed", "running"))
        print(f"| {r['seed']} | {r['env_steps']} | " + " | ".join(f"{r[k]:.2f}" for k in keys) + " | "
              + " | ".join(grads) + f" | {clipped} |")
    print("\n| seed | actor gradient norm | " + " | ".join(f"{t}: norm, share" for t in ACTOR_TERMS)
          + " | cos(reward, critic) in the action |")
    print("| --- " * (len(ACTOR_TERMS) + 3) + "|")
    for r in rows:
        terms = " | ".join(f"{r[f'actor_{t}_norm']:.3g}, {r[f'actor_{t}_share']:.2f}" for t in ACTOR_TERMS)
        cos = f"{r['action_cos_reward_critic']:.2f}" if "action_cos_reward_critic" in r else ""
        print(f"| {r['seed']} | {r['actor_total_norm']:.3g} | {terms} | {cos} |")
    out = opts["out"] or os.path.join(run_dir, "reward_probe.json")
    with open(out, "w") as f:
        json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
