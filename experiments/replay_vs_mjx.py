"""A shipped (or exported) policy in MJX against MuJoCo's C simulator, from the same starts (uses JAX).

    python -m experiments.replay_vs_mjx env=hopper [policy=envs/experts/<env>.npz] [episodes=100] [seed=0]

Prints, for the env file's physics (experiments/conf/env/<env>.yaml):
- the MJX evaluation: `arc_jax.evaluate.rollout` over `episodes` episodes from jax.random.PRNGKey(seed);
- the same starts (Brax's reset draws for those keys) rolled out for up to 1000 steps in MJX (float32,
  one jitted scan) and in C MuJoCo (float64, `arc_jax.bridge.mujoco_sim`): both returns, the
  episodes that end early in each, the first step at which the observations differ by 1e-2, and
  how far apart they are after one step.
The numbers of docs/EXPORT.md section 6 come from this command on the CPU.
"""

from __future__ import annotations

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from arc_jax.bridge import load_policy
from arc_jax.bridge.mujoco_sim import TASKS, MujocoTask
from arc_jax.evaluate import rollout
from arc_jax.export import jax_policy
from envs.brax_tasks import make_brax_env
from experiments.replay_mujoco import UsageError, env_physics


def main(argv: list[str]) -> int:
    args = {"env": None, "policy": None, "episodes": 100, "seed": 0}
    try:
        for item in argv:
            key, _, value = item.partition("=")
            if key not in args:
                raise UsageError(f"unknown argument {item!r}; valid: {', '.join(k + '=...' for k in args)}")
            args[key] = int(value) if key in ("episodes", "seed") else value
        if args["env"] not in TASKS:
            raise UsageError(f"env must be one of {', '.join(TASKS)}, got {args['env']!r}")
        name, n = args["env"], args["episodes"]
        path = args["policy"] or f"envs/experts/{name}.npz"
        numpy_policy, (policy, _) = load_policy(path), jax_policy(path)
    except (UsageError, ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    physics = env_physics(name)
    env = make_brax_env(name, "mjx", physics)
    key = jax.random.PRNGKey(args["seed"])

    start = time.time()
    evaluation = np.asarray(jax.jit(lambda k: rollout(env, policy, k, n, 1000)["returns"])(key))
    print(f"{name}, physics {physics}: MJX evaluation {evaluation.mean():.1f} ± {evaluation.std():.1f} "
          f"over {n} episodes ({time.time() - start:.0f} s)")

    starts = jax.jit(jax.vmap(env.reset))(jax.random.split(key, n))

    def roll(state):
        def step(carry, _):
            state, alive = carry
            state = env.step(state, policy(state.obs))
            return (state, alive * (1 - state.done)), (state.obs, state.reward * alive, alive)

        return jax.lax.scan(step, (state, jnp.float32(1)), None, 1000)[1]

    obs_mjx, rewards, alive = map(np.asarray, jax.jit(jax.vmap(roll))(starts))
    sim = MujocoTask(name, physics)
    mjx_returns, c_returns, mjx_short, c_short, both, first, step1 = rewards.sum(1), np.zeros(n), 0, 0, 0, [], []
    for i in range(n):
        sim.set_state(np.asarray(starts.pipeline_state.qpos[i], np.float64),
                      np.asarray(starts.pipeline_state.qvel[i], np.float64))
        obs_c = []
        for _ in range(1000):
            o, r, done = sim.step(numpy_policy(sim.observation()))
            obs_c.append(o)
            c_returns[i] += r
            if done:
                break
        length, mjx_length = len(obs_c), int(alive[i].sum())
        mjx_short, c_short = mjx_short + (mjx_length < 1000), c_short + (length < 1000)
        both += mjx_length < 1000 and length < 1000
        steps = min(length, mjx_length)
        difference = np.max(np.abs(np.array(obs_c[:steps]) - obs_mjx[i, :steps]), axis=1)
        step1.append(difference[0])
        apart = difference > 1e-2
        first.append(int(np.argmax(apart)) + 1 if apart.any() else None)
    apart_at = [f for f in first if f is not None]
    print(f"same {n} starts: MJX {mjx_returns.mean():.1f} ± {mjx_returns.std():.1f}, "
          f"C {c_returns.mean():.1f} ± {c_returns.std():.1f}; ended early: MJX {mjx_short}, C {c_short}, both {both}; "
          f"observations 1e-2 apart from step {np.median(apart_at) if apart_at else '-'} (median; "
          f"{n - len(apart_at)} episodes never); after one step max |obs difference| median {np.median(step1):.1e}, "
          f"largest {np.max(step1):.1e}, {int(np.sum(np.array(step1) > 1e-3))} above 1e-3 "
          f"({time.time() - start:.0f} s in all)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
