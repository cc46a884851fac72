"""SAC experts for the Mujoco tasks, trained with our own SAC learner on the true reward.

    python -m experiments.expert env=hopper [total_steps=N] [episodes=16] [key=value ...]

Trains `algo=sac` through `experiments.run` (so the run directory, checkpoints and metrics are
the usual ones) with an expert schedule suited to an accelerator (many envs, one update per
`train_every / loops` env steps), then:
- scores the deterministic policy over 20 fresh episodes (mean, std),
- records `episodes` demonstrations and writes them to envs/demos/<env>.npz,
- exports the policy (numpy-runnable, see arc_jax/bridge) to envs/experts/<env>.npz.
"""

from __future__ import annotations

import os

import jax
import numpy as np

from arc_jax.demos import save_demos
from arc_jax.evaluate import record, rollout
from arc_jax.export import export_actor
from envs.registry import DEMO_DIR

EXPERT_DIR = os.path.join(os.path.dirname(DEMO_DIR), "experts")
# An accelerator schedule: 128 envs, 32 updates per 128 env steps (update-to-data 1/4).
EXPERT_SCHEDULE = {
    "seeds": 1,
    "num_envs": 128,
    "train_every": 128,
    "loops": 32,
    "min_steps": 12_800,
    "replay_size": 1_000_000,
    "batch_size": 256,
    "eval_every": 128_000,
    "eval_episodes": 10,
    "actor_lr": 3e-4,
    "critic_lr": 3e-4,
    "learn_alpha": True,
}


def train_mujoco_expert(
    env: str,
    overrides: dict | None = None,
    episodes: int = 16,
    demo_out: str | None = None,
    policy_out: str | None = None,
    stochastic_demos: bool = True,
) -> dict:
    """Train, score, record and export. Returns a summary (returns, paths, wall clock)."""
    from experiments.run import compose, train

    settings = {**EXPERT_SCHEDULE, **(overrides or {})}
    settings.setdefault("run_dir", os.path.join("runs", f"expert-{env}"))
    argv = [f"env={env}", "algo=sac", *[f"{k}={_fmt(v)}" for k, v in settings.items()]]
    run = compose(argv)
    results = train(run)

    from arc_jax.runs import load_run

    loaded = load_run(run.run_dir)
    trainer, state = loaded.trainer, loaded.state
    best = int(np.argmax(results["eval_returns_per_seed"]))
    one = jax.tree_util.tree_map(lambda x: x[best], state)
    actor = one.agent.actor_params
    norm = lambda obs: (obs - one.obs_mean) / one.obs_std
    det = lambda obs: trainer.agent.act_deterministic(actor, norm(obs))
    T = trainer.episode_length
    score = jax.jit(lambda k: rollout(trainer.env, det, k, 20, T)["returns"])(jax.random.PRNGKey(2024))
    score = np.asarray(score)

    if stochastic_demos:  # the paper imitates trajectories of the expert's stochastic policy
        policy = lambda obs, k: trainer.agent.act(actor, norm(obs), k)
    else:
        policy = lambda obs, k: det(obs)
    demos = jax.device_get(jax.jit(lambda k: record(trainer.env, policy, k, episodes, T))(jax.random.PRNGKey(7)))
    demo_out = demo_out or os.path.join(DEMO_DIR, f"{env}.npz")
    save_demos(
        demo_out,
        obs=demos["obs"], actions=demos["actions"], next_obs=demos["next_obs"], dones=demos["dones"],
        returns=demos["returns"], lengths=demos["lengths"], env=env,
        source=(
            f"SAC expert (experiments.expert, our learner), {results['total_env_steps']} env steps, "
            f"{'stochastic' if stochastic_demos else 'deterministic'} policy rollouts, seed {run.seeds[best]}"
        ),
        expert_deterministic_return_mean=float(score.mean()),
        expert_deterministic_return_std=float(score.std()),
        config_hash=run.config.hash(),
        device=results["device"],
    )
    policy_out = policy_out or os.path.join(EXPERT_DIR, f"{env}.npz")
    export_actor(
        policy_out, jax.device_get(actor), np.asarray(one.obs_mean), np.asarray(one.obs_std),
        run.config.activation, env=env, algo="sac", config_hash=run.config.hash(), seed=run.seeds[best],
        episode_length=T, deterministic_return_mean=float(score.mean()),
        deterministic_return_std=float(score.std()),
    )
    summary = {
        "env": env,
        "deterministic_return_mean": float(score.mean()),
        "deterministic_return_std": float(score.std()),
        "demo_return_mean": float(np.mean(demos["returns"])),
        "demo_return_std": float(np.std(demos["returns"])),
        "total_env_steps": results["total_env_steps"],
        "wall_clock_s": results["wall_clock_s"],
        "device": results["device"],
        "demo_file": demo_out,
        "policy_file": policy_out,
    }
    print(
        f"{env} expert: deterministic return {summary['deterministic_return_mean']:.1f} ± "
        f"{summary['deterministic_return_std']:.1f} (20 episodes); demos {summary['demo_return_mean']:.1f} ± "
        f"{summary['demo_return_std']:.1f}; {summary['total_env_steps']} env steps in {summary['wall_clock_s']:.0f} s "
        f"on {summary['device']}"
    )
    return summary


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(str(x) for x in v) + "]"
    return str(v)
