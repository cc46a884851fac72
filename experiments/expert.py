"""Expert demonstrations: `python -m experiments.expert env=<name> [episodes=64] [seed=0] [out=PATH]`.

fetch_reach, fetch_push, driving1d: roll the env's hand-coded controller (`EnvSpec.expert`,
deterministic) out for `episodes` episodes of the env's horizon, jitted and vmapped, and save them
with `arc_jax.demos.save_demos` (default `envs/demos/<env>.npz`). driving1d ends at the goal
(done = 1): `lengths` counts the steps up to and including it; later steps are padding.
Mujoco tasks: experts are SAC policies trained on the true reward (`experiments.mujoco_expert`):
`python -m experiments.expert env=hopper [total_steps=N] [episodes=16] [key=value ...]`; or, with
`trainer=ppo`, Brax's PPO (`experiments.ppo_expert`; the ant's, where our SAC stands still).
An expert from a run that already trained (a SAC run's latest checkpoint, or `step=`; e.g. a run whose
process was stopped, or a better evaluation than the last; a PPO run's newest saved networks):
`python -m experiments.expert from_run=runs/expert-hopper [step=N] [episodes=16] [out=PATH] [policy_out=PATH]`.
"""

from __future__ import annotations

import os
import sys

import jax
import numpy as np
from omegaconf import OmegaConf

from arc_jax.checkpoint import CheckpointError
from arc_jax.demos import save_demos
from arc_jax.evaluate import record
from envs.registry import make_env
from envs.spec import BRAX_TASKS, EnvSpec

# How a Mujoco expert is trained: our SAC (the paper's; experiments.mujoco_expert) or Brax's PPO
# (experiments.ppo_expert, for the ant, where our SAC stands still).
TRAINERS = ("sac", "ppo")
CONTROLLERS = {
    "fetch_reach": "envs.fetch.reach_expert",
    "fetch_push": "envs.fetch.push_expert",
    "driving1d": "envs.driving1d.expert_action",
    "driving1d_fixed": "envs.driving1d.expert_action",
}


def rollout_expert(spec: EnvSpec, key: jax.Array, episodes: int) -> dict[str, np.ndarray]:
    """Roll `spec.expert` out for `episodes` episodes of `spec.episode_length` steps.

    Returns numpy arrays in the demo layout (see `arc_jax.evaluate.record`): steps after a done
    are padding, `lengths` counts the steps up to and including the first done.
    """
    policy = lambda obs, _key: spec.expert(obs)
    out = jax.jit(lambda k: record(spec.env, policy, k, episodes, spec.episode_length))(key)
    return jax.tree_util.tree_map(np.asarray, out)


def main(argv: list[str]) -> None:
    given = OmegaConf.to_container(OmegaConf.from_dotlist(argv))
    env = given.get("env")
    if given.get("from_run") is not None:
        from experiments.mujoco_expert import export_expert
        from experiments.ppo_expert import RUN_FILE as PPO_RUN_FILE
        from experiments.ppo_expert import export_ppo_expert

        unknown = sorted(set(given) - {"from_run", "step", "episodes", "out", "policy_out"})
        if unknown:
            raise SystemExit(f"from_run= takes step, episodes, out, policy_out; not {unknown}")
        step = given.get("step")
        ppo_run = os.path.exists(os.path.join(given["from_run"], PPO_RUN_FILE))
        if ppo_run and step is not None:
            raise SystemExit("experiments.expert: a PPO run exports its newest saved networks; step= is for SAC runs")
        try:
            if ppo_run:
                export_ppo_expert(given["from_run"], int(given.get("episodes", 16)), given.get("out"),
                                  given.get("policy_out"))
            else:
                export_expert(given["from_run"], None if step is None else int(step), int(given.get("episodes", 16)),
                              given.get("out"), given.get("policy_out"))
        except (ValueError, FileNotFoundError, CheckpointError) as e:
            raise SystemExit(f"experiments.expert: {e}") from None
        return
    if env is None:
        raise SystemExit("usage: python -m experiments.expert env=<name> [episodes=N] [seed=0] [out=PATH] [key=value]")
    trainer = given.get("trainer", "sac")
    if trainer not in TRAINERS:
        raise SystemExit(f"experiments.expert: unknown trainer '{trainer}'; valid: {', '.join(TRAINERS)}")
    if env in BRAX_TASKS:
        # An expert trained on the true reward; other key=value pairs are training settings.
        settings = {k: v for k, v in given.items() if k not in ("env", "trainer", "episodes", "out", "policy_out")}
        if trainer == "ppo":
            from experiments.ppo_expert import train_ppo_expert as train_expert
        else:
            from experiments.mujoco_expert import train_mujoco_expert as train_expert
        train_expert(env, settings, episodes=int(given.get("episodes", 16)), demo_out=given.get("out"),
                     policy_out=given.get("policy_out"))
        return
    if "trainer" in given:
        raise SystemExit(f"experiments.expert: trainer= is for the Mujoco tasks ({', '.join(BRAX_TASKS)}); "
                         f"{env}'s expert is its hand-coded controller")
    cfg = OmegaConf.merge(OmegaConf.create({"env": None, "episodes": 64, "seed": 0, "out": None}), given)
    spec = make_env(cfg.env)
    data = rollout_expert(spec, jax.random.PRNGKey(int(cfg.seed)), int(cfg.episodes))
    out = cfg.out or spec.demo_path
    save_demos(
        out,
        obs=data["obs"],
        actions=data["actions"],
        next_obs=data["next_obs"],
        dones=data["dones"],
        returns=data["returns"],
        lengths=data["lengths"],
        env=spec.name,
        source=f"controller {CONTROLLERS[spec.name]}, seed {int(cfg.seed)}",
        seed=int(cfg.seed),
    )
    returns = data["returns"]
    print(
        f"{spec.name}: {len(returns)} episodes, return {returns.mean():.4f} +- {returns.std():.4f}, "
        f"mean length {data['lengths'].mean():.1f} -> {out}"
    )
    if spec.name == "fetch_push":
        final = np.linalg.norm(data["next_obs"][:, -1, 2:] - data["next_obs"][:, -1, :2], axis=-1)
        print(f"  final block-goal distance: mean {final.mean():.4f} m, max {final.max():.4f} m")
    if spec.name == "fetch_reach":
        final = np.linalg.norm(data["next_obs"][:, -1], axis=-1)
        print(f"  final gripper-goal distance: mean {final.mean():.5f} m, max {final.max():.5f} m")


if __name__ == "__main__":
    main(sys.argv[1:])
