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
the action, so they give the ARC actor no gradient). The MLP discriminator of standard AIL has no
batch norm: its three policy modes agree. Writes the rows to `out` (default
RUN_DIR/reward_probe.json).
"""

from __future__ import annotations

import json
import os
import sys

import jax
import jax.numpy as jnp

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


def probe(run_dir: str, step: int | None = None, batches: int = 4) -> list[dict]:
    """Rows per seed, each the mean over `batches` independent batches."""
    from arc_jax.runs import load_run

    loaded = load_run(run_dir, step)
    if loaded.trainer.disc is None:
        raise ValueError(f"{run_dir}: algo '{loaded.info['algo']}' has no discriminator to probe")
    rows = []
    key = jax.random.PRNGKey(0)
    for i, seed in enumerate(loaded.info["seeds"]):
        state = jax.tree_util.tree_map(lambda x, i=i: x[i], loaded.state)
        keys = jax.random.split(jax.random.fold_in(key, i), batches)
        samples = [probe_seed(loaded.trainer, state, k) for k in keys]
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
    out = opts["out"] or os.path.join(run_dir, "reward_probe.json")
    with open(out, "w") as f:
        json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
