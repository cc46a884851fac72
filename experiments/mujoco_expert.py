"""SAC experts for the Mujoco tasks, trained with our own SAC learner on the true reward.

    python -m experiments.expert env=hopper [total_steps=N] [episodes=16] [key=value ...]

Trains `algo=sac` through `experiments.run` (so the run directory, checkpoints and metrics are
the usual ones) with the expert schedule below (one update per env step), then:
- scores the deterministic policy over 20 fresh episodes (mean, std),
- records `episodes` demonstrations and writes them to envs/demos/<env>.npz,
- exports the policy (numpy-runnable, see arc_jax/bridge) to envs/experts/<env>.npz.
"""

from __future__ import annotations

import json
import os

import jax
import numpy as np

from arc_jax.demos import save_demos
from arc_jax.evaluate import record, rollout
from arc_jax.export import export_state
from arc_jax.runs import RESULTS_FILE
from envs.spec import DEMO_DIR

EXPERT_DIR = os.path.join(os.path.dirname(DEMO_DIR), "experts")
# One SAC update per env step (update-to-data 1) from 8 envs. Measured on hopper (docs/EXPERTS.md):
# this schedule reached a deterministic return of ~3000 at 150k-250k env steps on a 2-core CPU, where
# the earlier accelerator schedule (128 envs, 32 updates per 128 env steps) was at 710 after 512k
# env steps and 125k updates on an H200.
EXPERT_SCHEDULE = {
    "seeds": 1,
    "num_envs": 8,
    "train_every": 8,
    "loops": 8,
    "min_steps": 10_000,
    "replay_size": 1_000_000,
    "batch_size": 256,
    "eval_every": 50_000,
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
    """Train, then score, record and export (`export_expert`). Returns its summary."""
    from experiments.run import compose, train

    settings = {**EXPERT_SCHEDULE, **(overrides or {})}
    settings.setdefault("run_dir", os.path.join("runs", f"expert-{env}"))
    argv = [f"env={env}", "algo=sac", *[f"{k}={_fmt(v)}" for k, v in settings.items()]]
    run = compose(argv)
    train(run)
    return export_expert(run.run_dir, None, episodes, demo_out, policy_out, stochastic_demos)


def export_expert(
    run_dir: str,
    step: int | None = None,
    episodes: int = 16,
    demo_out: str | None = None,
    policy_out: str | None = None,
    stochastic_demos: bool = True,
) -> dict:
    """Score, record and export the SAC policy of a run's checkpoint (the latest, or `step`).

    Every seed of the checkpoint is scored over 20 fresh deterministic episodes and the best kept;
    its demonstrations go to `demo_out` (default envs/demos/<env>.npz) and its numpy-runnable policy
    to `policy_out` (default envs/experts/<env>.npz).
    """
    from arc_jax.runs import load_run

    loaded = load_run(run_dir, step)
    trainer, info = loaded.trainer, loaded.info
    env = info["env"]
    if info["algo"] != "sac":
        raise ValueError(f"{run_dir} is a {info['algo']!r} run; experts are exported from 'sac' runs")
    T = trainer.episode_length

    # The actor and the normaliser are all the policies read: the replay, envs and discriminator stay behind.
    state = loaded.state.replace(buffer=None, env_state=None, disc=None)
    score_fn = jax.jit(jax.vmap(lambda s, k: rollout(trainer.env, trainer.deterministic_policy(s), k, 20, T)["returns"],
                                in_axes=(0, None)))
    scores = np.asarray(score_fn(state, jax.random.PRNGKey(2024)))  # [seeds, 20]
    best = int(np.argmax(scores.mean(axis=1)))
    score = scores[best]
    chosen = jax.tree_util.tree_map(lambda x: x[best], state)

    if stochastic_demos:  # the paper imitates trajectories of the expert's stochastic policy
        policy = lambda obs, k: trainer.agent.act(chosen.agent.actor_params, trainer.normalise(chosen, obs), k)
    else:
        deterministic = trainer.deterministic_policy(chosen)
        policy = lambda obs, k: deterministic(obs)
    demos = record_best_first(trainer.env, policy, episodes, T)
    history = loaded.meta["history"]
    env_steps = history[-1]["env_steps"] if history else 0
    device = _device_of(run_dir)
    seed = info["seeds"][best]
    demo_out = demo_out or os.path.join(DEMO_DIR, f"{env}.npz")
    save_demos(
        demo_out,
        obs=demos["obs"], actions=demos["actions"], next_obs=demos["next_obs"], dones=demos["dones"],
        returns=demos["returns"], lengths=demos["lengths"], env=env,
        source=(
            f"SAC expert (experiments.expert, our learner), {env_steps} env steps, "
            f"{'stochastic' if stochastic_demos else 'deterministic'} policy rollouts, seed {seed}, "
            "ordered by return, best first"
        ),
        expert_deterministic_return_mean=float(score.mean()),
        expert_deterministic_return_std=float(score.std()),
        config_hash=info["config_hash"],
        device=device,
    )
    policy_out = policy_out or os.path.join(EXPERT_DIR, f"{env}.npz")
    per_seed = [round(float(x.mean()), 1) for x in scores]
    export_state(
        policy_out, trainer, state, best, info, loaded.meta["step"],
        deterministic_return_mean=float(score.mean()), deterministic_return_std=float(score.std()),
        chosen_because=f"best deterministic return over 20 episodes, per seed {per_seed}",
    )
    summary = {
        "env": env,
        "seed": seed,
        "deterministic_return_mean": float(score.mean()),
        "deterministic_return_std": float(score.std()),
        "deterministic_return_per_seed": per_seed,
        "demo_return_mean": float(np.mean(demos["returns"])),
        "demo_return_std": float(np.std(demos["returns"])),
        "demo_lengths": np.asarray(demos["lengths"]).tolist(),
        "total_env_steps": int(env_steps),
        "wall_clock_s": float(loaded.meta["wall_clock_s"]),
        "device": device,
        "demo_file": demo_out,
        "policy_file": policy_out,
    }
    print(
        f"{env} expert: deterministic return {summary['deterministic_return_mean']:.1f} ± "
        f"{summary['deterministic_return_std']:.1f} (20 episodes, seed {seed}); "
        f"demos {summary['demo_return_mean']:.1f} ± "
        f"{summary['demo_return_std']:.1f}, lengths {min(summary['demo_lengths'])}-{max(summary['demo_lengths'])}; "
        f"{env_steps} env steps, {summary['wall_clock_s']:.0f} s of training on {device}"
    )
    return summary


def record_best_first(env, policy, episodes: int, episode_length: int) -> dict[str, np.ndarray]:
    """`episodes` demonstrations of policy (obs, key) -> action (`arc_jax.evaluate.record`, key 7),
    highest true return first: the imitation runs take the file's first `expert_episodes` (1 on the
    Mujoco tasks), and a stochastic expert that stands on most episodes may still fall on the first one
    recorded."""
    demos = jax.device_get(jax.jit(lambda k: record(env, policy, k, episodes, episode_length))(jax.random.PRNGKey(7)))
    order = np.argsort(-np.asarray(demos["returns"]), kind="stable")
    return {k: np.asarray(v)[order] for k, v in demos.items()}


def _device_of(run_dir: str) -> str:
    """The device the run trained on (its results.json), else the one exporting."""
    path = os.path.join(run_dir, RESULTS_FILE)
    if os.path.exists(path):
        with open(path) as f:
            return json.load(f).get("device", "unknown")
    from experiments.run import device_description

    return device_description()


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(str(x) for x in v) + "]"
    return str(v)
