"""Every algorithm on the 1D driving toy from its demos: final true return and action error vs the expert.

    python -m experiments.analyses.driving_report      # all algorithms on driving1d_fixed, 5000 env steps, seeds 0 1
    python -m experiments.analyses.driving_report --algos arc_gail gail --steps 3000 --seeds 0
    python -m experiments.analyses.driving_report --env driving1d   # the SPEC's terminating toy (GAIL variants rush)

The imitation report runs on `driving1d_fixed` (no termination at the goal, 12 steps; envs/driving1d.py
says why) with FIXED_TOY_SETTINGS. The action error is the mean |a - expert(x)| along the deterministic
evaluation trajectory over the steps until the goal (x < 1), so it measures whether the learned speed
profile (fast far from the goal, slow near it) is the expert's. The helpers here are shared with the
tests (tests/conftest.py, tests/test_ail.py).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import jax
import numpy as np

from arc_jax.config import TrainConfig
from arc_jax.demos import Demos, load_demos, save_demos
from arc_jax.loop import Trainer, TrainState
from envs import driving1d
from envs.registry import make_env
from envs.spec import EnvSpec

ALGOS = ("gail", "f_max_rkl", "arc_gail", "arc_f_max_rkl", "naive_diff_gail", "naive_diff_f_max_rkl", "bc")

# Small-budget settings for the toy (the SPEC's Fetch-like schedule, scaled to 10 vectorised envs).
# alpha is small because the expert is deterministic and the action range [-1, 1] is wide compared
# with the expert's speeds (0.1 - 0.2): a large entropy bonus would dominate a 0-to-200 reward scale.
TOY_SETTINGS = dict(
    hidden=(64, 64),
    disc_hidden=(64, 64),
    num_envs=10,
    train_every=50,
    loops=10,
    min_steps=500,
    batch_size=128,
    alpha=0.01,
    expert_episodes=4,
    eval_episodes=2,
)
# On driving1d_fixed, the discriminator's reward uses its running batch-norm statistics: in 'batch' mode
# the reward of a policy batch is normalised by that batch's own statistics, so shifting every action
# of the batch towards the expert barely changes it. Measured, ARC-GAIL, 5000 env steps, seeds 0 and 1,
# action error on the approach: 0.20 / 0.17 in 'batch' mode, 0.014 / 0.029 in 'running' mode
# (horizon 50: 0.48 / 0.45 and 0.13 / 0.22). Fetch push measured the same (docs/RESULTS.md), and
# 'running' is now TrainConfig's default; it stays named here so the report does not depend on it.
FIXED_TOY_SETTINGS = dict(TOY_SETTINGS, disc_bn="running")


def make_expert_demos(path: str, episodes: int = 4, terminate_at_goal: bool = True) -> None:
    """Roll out driving1d's expert (deterministic start x = 0) and write a demo file to `path`.

    terminate_at_goal: True for `driving1d` (episodes end at the goal, done = 1), False for
    `driving1d_fixed` (the car stays at the goal until the horizon, never done).
    """
    horizon = driving1d.HORIZON if terminate_at_goal else driving1d.FIXED_HORIZON
    obs = np.zeros((episodes, horizon, 1), np.float32)
    actions, next_obs = np.zeros_like(obs), np.zeros_like(obs)
    dones = np.zeros((episodes, horizon), np.float32)
    lengths = np.full((episodes,), horizon, np.int32)
    returns = np.zeros((episodes,), np.float32)
    for i in range(episodes):
        x = np.float32(0.0)
        for t in range(horizon):
            a = np.float32(driving1d.expert_action(x))
            x_next = np.float32(min(x + a, driving1d.GOAL))
            obs[i, t, 0], actions[i, t, 0], next_obs[i, t, 0] = x, a, x_next
            returns[i] += float(driving1d.reward_fn(obs[i, t], actions[i, t]))
            x = x_next
            if terminate_at_goal and x_next >= driving1d.GOAL:
                dones[i, t], lengths[i] = 1.0, t + 1
                break
    env = "driving1d" if terminate_at_goal else "driving1d_fixed"
    save_demos(path, obs=obs, actions=actions, next_obs=next_obs, dones=dones, returns=returns,
               lengths=lengths, env=env, source="envs.driving1d.expert_action rollout")


def driving_demos(spec: EnvSpec, folder: str | None = None) -> Demos:
    """The repo's demo file if it exists, else freshly rolled-out expert demos in `folder` (or a temp dir)."""
    path = spec.demo_path
    if not os.path.exists(path):
        path = os.path.join(folder or tempfile.mkdtemp(), f"{spec.name}.npz")
        make_expert_demos(path, terminate_at_goal=spec.name == "driving1d")
    return load_demos(path, spec.obs_size, spec.action_size, env=spec.name)


def train(trainer: Trainer, state: TrainState) -> tuple[TrainState, dict]:
    """Run the trainer's whole schedule; returns the final state and the last chunk's metrics."""
    state, metrics = trainer.train(state)
    return state, jax.device_get(metrics)


def action_error(evaluation: dict) -> np.ndarray:
    """Mean |a - expert(x)| over the alive steps before the goal (x < 1) of each seed's first evaluation
    episode: [S]. On driving1d these are all the alive steps; on driving1d_fixed the steps spent at the
    goal afterwards are left out, so a policy that rushes the goal in one step scores |1 - 0.2| = 0.8."""
    x = np.asarray(evaluation["observations"])[..., 0]
    a = np.asarray(evaluation["actions"])[..., 0]
    counted = np.asarray(evaluation["alive"]) * (x < driving1d.GOAL)
    err = np.abs(a - np.asarray(driving1d.expert_action(x))) * counted
    return err.sum(-1) / np.maximum(counted.sum(-1), 1.0)


def run_algo(algo: str, steps: int, seeds: list[int], demos: Demos, spec: EnvSpec, **overrides) -> dict:
    settings = TOY_SETTINGS if spec.name == "driving1d" else FIXED_TOY_SETTINGS
    cfg = TrainConfig(algo, total_steps=steps, eval_every=steps, **{**settings, **overrides})
    if algo == "bc":  # total_steps counts gradient steps for BC
        cfg = cfg.replace(total_steps=1000, eval_every=1000)
    trainer = Trainer(spec, cfg, demos)
    start = time.time()
    state, metrics = train(trainer, trainer.init(seeds))
    evaluation = trainer.evaluate(state, jax.random.PRNGKey(1234))
    returns = np.asarray(evaluation["returns"]).mean(-1)
    return {
        "algo": algo,
        "returns": returns,
        "action_error": action_error(evaluation),
        "finite": bool(np.all(metrics["finite"])),
        "seconds": time.time() - start,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=list(ALGOS))
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    parser.add_argument("--env", default="driving1d_fixed", choices=["driving1d_fixed", "driving1d"])
    args = parser.parse_args()
    spec = make_env(args.env)
    demos = driving_demos(spec)
    settings = TOY_SETTINGS if spec.name == "driving1d" else FIXED_TOY_SETTINGS
    print(f"env {spec.name} (horizon {spec.episode_length}), demos: {demos.num_episodes} episodes, "
          f"expert return {demos.returns.mean():.4f}")
    print(f"settings: {settings}, env steps {args.steps} (bc: 1000 gradient steps), seeds {args.seeds}")
    print("| algo | eval return (mean +- std over seeds) | action error vs expert | finite | seconds |")
    print("| --- | --- | --- | --- | --- |")
    for algo in args.algos:
        r = run_algo(algo, args.steps, args.seeds, demos, spec)
        print(
            f"| {algo} | {r['returns'].mean():.3f} +- {r['returns'].std():.3f} | "
            f"{r['action_error'].mean():.4f} +- {r['action_error'].std():.4f} | {r['finite']} | {r['seconds']:.0f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
