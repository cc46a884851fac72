"""Sim-to-sim check: run an exported policy in MuJoCo's own C simulator, with no JAX.

    python -m experiments.replay_mujoco policy=FILE env=hopper [episodes=10] [seed=0] [max_steps=1000] [physics=env]
        [starts=reset]

policy: a file of `experiments.export` (or a shipped expert, envs/experts/<env>.npz), run through the
numpy bridge (`arc_jax.bridge.load_policy`). env: hopper, walker2d, halfcheetah or ant; default the
policy's own. physics: `env` (default: the `physics:` of experiments/conf/env/<env>.yaml, what the
runs train with), `brax` (Brax's own solver options) or a mapping such as
`{solver: newton, iterations: 4, ls_iterations: 4}`. The env's observation, reward, termination,
frame skip and reset noise are Brax's (arc_jax/bridge/mujoco_sim.py). starts: `reset` (default: Brax's
reset distribution, drawn with `seed`) or `demo`: episode e starts from the state at step 100 of the
shipped demos' episode e (mod their number; envs/demos/<env>.npz), a gait under way, for the tasks whose
observation holds the state (halfcheetah, ant). A policy that runs from the demo's states and stands
from a reset has lost the start, not the gait. Prints each episode's return and length and their
mean ± std. Bad input: one line, exit code 2.

Imports numpy, yaml, mujoco and arc_jax.bridge only (tests/test_replay.py runs it where jax cannot be
imported).
"""

from __future__ import annotations

import os
import sys
import time

import mujoco
import numpy as np
import yaml

from arc_jax.bridge import PolicyFileError, load_policy
from arc_jax.bridge.mujoco_sim import TASKS, UNOBSERVED_QPOS, MujocoTask, check_physics, run_episodes

CONF = os.path.join(os.path.dirname(os.path.abspath(__file__)), "conf", "env")
DEMOS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "envs", "demos")
DEFAULTS = {"policy": None, "env": None, "episodes": 10, "seed": 0, "max_steps": 1000, "physics": "env",
            "starts": "reset"}
STARTS = ("reset", "demo")
DEMO_STEP = 100  # starts=demo: each demo episode's state at this step


class UsageError(ValueError):
    """Bad input: printed as one line, exit code 2."""


def parse(argv: list[str]) -> dict:
    args = dict(DEFAULTS)
    for item in argv:
        key, eq, value = item.partition("=")
        if not eq or key not in DEFAULTS:
            raise UsageError(f"unknown argument {item!r}; valid: {', '.join(k + '=...' for k in DEFAULTS)}")
        if key in ("episodes", "seed", "max_steps"):
            try:
                args[key] = int(value)
            except ValueError:
                raise UsageError(f"{key} must be an integer, got {value!r}") from None
            if args[key] < (0 if key == "seed" else 1):
                raise UsageError(f"{key} must be {'>= 0' if key == 'seed' else 'positive'}, got {args[key]}")
        elif key == "physics" and value not in ("env", "brax"):
            try:
                args[key] = yaml.safe_load(value)
            except yaml.YAMLError:
                args[key] = value
        else:
            args[key] = value
    if args["policy"] is None:
        raise UsageError("policy=FILE is required (an exported policy, e.g. envs/experts/hopper.npz)")
    if args["starts"] not in STARTS:
        raise UsageError(f"unknown starts {args['starts']!r}; valid: {', '.join(STARTS)}")
    return args


def demo_starts(sim: MujocoTask, episodes: int) -> np.ndarray:
    """starts=demo: [episodes, obs_size] observations, episode e's the state at step DEMO_STEP of demo
    episode e mod N (N: the demo episodes longer than DEMO_STEP steps). Raises UsageError for a task
    whose observation does not hold its state, or without such demos."""
    if sim.name not in UNOBSERVED_QPOS:
        raise UsageError(f"starts=demo: {sim.name}'s observation does not hold its state; valid: "
                         f"{', '.join(UNOBSERVED_QPOS)}")
    with np.load(os.path.join(DEMOS, f"{sim.name}.npz")) as demos:
        obs, lengths = demos["obs"], demos["lengths"]
    long = np.flatnonzero(lengths > DEMO_STEP)
    if long.size == 0:
        raise UsageError(f"starts=demo: no demo episode of {sim.name} is longer than {DEMO_STEP} steps")
    return obs[long[np.arange(episodes) % long.size], DEMO_STEP]


def env_physics(env: str) -> dict | None:
    """The `physics:` of experiments/conf/env/<env>.yaml (None where the file has none)."""
    with open(os.path.join(CONF, f"{env}.yaml")) as f:
        return yaml.safe_load(f).get("physics")


def main(argv: list[str]) -> int:
    try:
        args = parse(argv)
        try:
            policy = load_policy(args["policy"])
        except (FileNotFoundError, PolicyFileError) as e:
            raise UsageError(str(e)) from None
        trained_on = policy.meta.get("env")
        env = args["env"] or trained_on
        if env is None:
            raise UsageError(f"env=... is required (the policy file names none); valid: {', '.join(TASKS)}")
        if env not in TASKS:
            raise UsageError(f"unknown env {env!r}; valid: {', '.join(TASKS)}")
        task = TASKS[env]
        sizes = (policy.obs_size, policy.action_size)
        if sizes != (task.obs_size, task.action_size):
            raise UsageError(
                f"policy {args['policy']} maps {sizes[0]} observations to {sizes[1]} actions; "
                f"{env} has {task.obs_size} and {task.action_size}"
            )
        if trained_on is not None and trained_on != env:
            raise UsageError(f"policy {args['policy']} was trained on {trained_on!r}, not {env!r}")
        choice = args["physics"]
        if choice == "env":
            physics = env_physics(env)
        elif choice == "brax":
            physics = None
        elif isinstance(choice, dict):
            physics = choice
        else:
            example = "{solver: newton, iterations: 4}"
            raise UsageError(f"physics must be env, brax or a mapping like {example}, got {choice!r}")
        try:
            physics = check_physics(physics)
        except ValueError as e:
            raise UsageError(str(e)) from None
        sim = MujocoTask(env, physics)
        starts = demo_starts(sim, args["episodes"]) if args["starts"] == "demo" else None
    except UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    source = args["physics"] if isinstance(args["physics"], str) else "given"
    print(f"{env}: {args['policy']} in MuJoCo {mujoco.__version__} (C, float64), physics {sim.physics} ({source}), "
          f"dt {sim.dt:g}, {args['episodes']} episodes, seed {args['seed']}, max_steps {args['max_steps']}, "
          f"starts {args['starts']}")
    start = time.time()
    returns, lengths = run_episodes(policy, sim, args["episodes"], args["seed"], args["max_steps"], starts)
    for e, (r, n) in enumerate(zip(returns, lengths, strict=True)):
        print(f"episode {e}: return {r:.1f}, length {n}")
    print(f"return {returns.mean():.1f} ± {returns.std():.1f}, length {lengths.mean():.1f} ± {lengths.std():.1f} "
          f"over {len(returns)} episodes ({time.time() - start:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
