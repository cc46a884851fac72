"""How a Brax task's episodes end: open-loop periodic actions, or a trained policy.

    python -m experiments.fall_probe env=ant [steps=300] [out=PATH]
    python -m experiments.fall_probe env=ant policy=POLICY.npz [episodes=20] [steps=1000] [out=PATH]
    python -m experiments.fall_probe env=ant policy=random [episodes=20] [steps=1000] [out=PATH]

Open loop (no `policy`): from one start (seed 1), action a_j(t) = amplitude * sin(t + 1.3 j) for
amplitudes 0, 0.1, 0.3, 0.5 and 1, under Brax's own physics and the env file's (`physics:`). Per row:
the step at which the episode ended (Brax's termination; -1: it did not within `steps`), and the
torso's height range up to then and at the end. Shows why exploration is hard on a task: Brax's ant
collides with the floor through its four feet only (assets/ant.xml: geoms default to contype 0, the
feet set 1), so when the legs fold the torso sinks through the floor below the healthy height 0.2, and
a forceful action throws it above 1.0.

With `policy` (an exported policy file, `python -m experiments.export`): its deterministic actions over
`episodes` episodes from the reset keys of seed 0 (benchmarks/physics.py's starts), under both physics.
Per episode the step it ended at and the torso's height there; counted by how they ended: below the
task's healthy torso height (a fold), above it (a jump), otherwise (another termination, e.g. hopper's
angle) or not within `steps`; and how many turned the torso over (its up axis below the horizon at
some step: a halfcheetah on its back, which no termination ends), how far the torso travelled, and each
action dimension's mean and spread over an episode (a policy that holds one posture: spread near 0).
Shows which way out of an episode a policy has learned. `policy=random`: actions uniform in [-1, 1]
instead (seed 0), the same starts: how easily the task is left at all.
"""

from __future__ import annotations

import json
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np
from omegaconf import OmegaConf

from envs.registry import make_env
from envs.spec import BRAX_TASKS
from experiments.replay_mujoco import env_physics

AMPLITUDES = (0.0, 0.1, 0.3, 0.5, 1.0)
RANDOM = "random"  # policy=random: uniform actions, step t's from fold_in(ACTION_KEY, t)
ACTION_KEY = jax.random.PRNGKey(1)
START_KEY = jax.random.PRNGKey(1)  # the open loop's one start


def open_loop(env, amplitude, steps: int, key: jax.Array = START_KEY):
    """The torso's height and done, [steps] each, after every step of the periodic action
    a_j(t) = amplitude * sin(t + 1.3 j) from the reset of `key`."""

    def step(state, t):
        state = env.step(state, amplitude * jnp.sin(t + 1.3 * jnp.arange(env.action_size)))
        return state, (state.pipeline_state.x.pos[0, 2], state.done)

    return jax.lax.scan(step, env.reset(key), jnp.arange(steps, dtype=jnp.float32))[1]


def probe(env_name: str, physics: dict | None, steps: int) -> list[dict]:
    """One row per amplitude (see the module's docstring) under `physics` (None: Brax's own)."""
    env = make_env(env_name, physics=physics).env
    heights, dones = jax.device_get(
        jax.jit(jax.vmap(lambda a: open_loop(env, a, steps)))(jnp.asarray(AMPLITUDES, jnp.float32)))
    rows = []
    for amplitude, z, done in zip(AMPLITUDES, heights, dones, strict=True):
        end = int(np.argmax(done > 0)) if (done > 0).any() else -1
        lived = z[: end + 1] if end >= 0 else z
        rows.append({"amplitude": amplitude, "ended_at_step": end, "torso_z_min": round(float(lived.min()), 3),
                     "torso_z_max": round(float(lived.max()), 3), "torso_z_last": round(float(lived[-1]), 3)})
    return rows


def end_causes(ended_at: np.ndarray, z_end: np.ndarray, z_range: tuple[float, float] | None) -> dict:
    """Counts of how episodes ended: `ended_at` [E] (-1: not ended), the torso height where each ended
    [E], the task's healthy torso range (None: the task has none)."""
    ended = ended_at >= 0
    if z_range is None:
        below = above = np.zeros_like(ended)
    else:
        below, above = ended & (z_end < z_range[0]), ended & (z_end > z_range[1])
    return {"not_ended": int((~ended).sum()), "below_healthy_z": int(below.sum()),
            "above_healthy_z": int(above.sum()), "other": int((ended & ~below & ~above).sum())}


def up_z(rot: jax.Array) -> jax.Array:
    """The z component of a body's up axis from its orientation quaternion(s) [..., 4] (w, x, y, z):
    1 upright, 0 on its side, -1 upside down."""
    return 1.0 - 2.0 * (rot[..., 1] ** 2 + rot[..., 2] ** 2)


def episode_ends(env, policy, key: jax.Array, episodes: int, length: int, keep: int = 0) -> dict:
    """`episodes` episodes of `policy` (obs [E, o], key -> action [E, a]; step t's key is
    fold_in(ACTION_KEY, t)) from the reset keys split from `key`, up to `length` steps. Returns
    returns [E] (the true reward until termination), lengths [E] (steps taken, the ending one
    included), ended_at [E] (the step of the termination, -1: none within `length`), torso_z_end [E]
    (the torso's height there), torso_up_min [E] (the lowest `up_z` of the torso while the episode
    lived: below 0, it was turned over), travelled [E] (the torso's x at the episode's end less its
    start), action_mean [E, a] and action_std [E, a] (each action dimension's mean and spread over
    the episode's steps: a policy holding one posture has a spread near 0), obs [keep, E, o] (the
    observations acted on at steps 0 .. keep-1) and alive [keep, E]. benchmarks/physics.py scores
    the experts with it."""

    def step(carry, t):
        states, alive, ended_at, z_end, total, up_min, x_end, a_sum, a_sq = carry
        obs = states.obs
        action = policy(obs, jax.random.fold_in(ACTION_KEY, t))
        states = jax.vmap(env.step)(states, action)
        now = (alive > 0) & (states.done > 0)
        total = total + alive * states.reward
        up_min = jnp.where(alive > 0, jnp.minimum(up_min, up_z(states.pipeline_state.x.rot[:, 0])), up_min)
        x_end = jnp.where(alive > 0, states.pipeline_state.x.pos[:, 0, 0], x_end)
        a_sum, a_sq = a_sum + alive[:, None] * action, a_sq + alive[:, None] * action**2
        carry = (states, alive * (1.0 - states.done), jnp.where(now, t, ended_at),
                 jnp.where(now, states.pipeline_state.x.pos[:, 0, 2], z_end), total, up_min, x_end, a_sum, a_sq)
        return carry, (obs, alive)

    zeros = jnp.zeros((episodes,))
    starts = jax.vmap(env.reset)(jax.random.split(key, episodes))
    x_start, a_zeros = starts.pipeline_state.x.pos[:, 0, 0], jnp.zeros((episodes, env.action_size))
    carry = (starts, zeros + 1.0, jnp.full((episodes,), -1, jnp.int32), zeros, zeros, zeros + 1.0, x_start, a_zeros,
             a_zeros)
    (_, _, ended_at, z_end, total, up_min, x_end, a_sum, a_sq), (obs, alive) = jax.lax.scan(
        step, carry, jnp.arange(length, dtype=jnp.int32))
    lengths = jnp.sum(alive, axis=0)
    a_mean = a_sum / jnp.maximum(lengths, 1.0)[:, None]
    a_std = jnp.sqrt(jnp.maximum(a_sq / jnp.maximum(lengths, 1.0)[:, None] - a_mean**2, 0.0))
    return {"returns": total, "lengths": lengths, "ended_at": ended_at, "torso_z_end": z_end,
            "torso_up_min": up_min, "travelled": x_end - x_start, "action_mean": a_mean, "action_std": a_std,
            "obs": obs[:keep], "alive": alive[:keep]}


def policy_ends(env_name: str, physics: dict | None, policy_file: str, episodes: int, steps: int) -> dict:
    """How the deterministic episodes of an exported policy (or, `policy_file` "random", of uniform
    actions) end under `physics` (the module's docstring)."""
    from arc_jax.export import jax_policy

    env = make_env(env_name, physics=physics).env
    if policy_file == RANDOM:
        def policy(obs, key):
            return jax.random.uniform(key, (obs.shape[0], env.action_size), minval=-1.0, maxval=1.0)
    else:
        deterministic, _ = jax_policy(policy_file)

        def policy(obs, key):
            return deterministic(obs)

    out = jax.device_get(jax.jit(lambda k: episode_ends(env, policy, k, episodes, steps))(jax.random.PRNGKey(0)))
    ended_at, z_end, returns, up_min = (np.asarray(out[k]) for k in ("ended_at", "torso_z_end", "returns",
                                                                        "torso_up_min"))
    z_range = getattr(env.unwrapped, "_healthy_z_range", None)
    return {"returns": [round(float(r), 1) for r in returns], "ended_at_step": ended_at.tolist(),
            "torso_up_min": [round(float(u), 3) for u in up_min], "turned_over": int((up_min < 0).sum()),
            "travelled": [round(float(x), 2) for x in np.asarray(out["travelled"])],
            "action_mean": [round(float(v), 3) for v in np.asarray(out["action_mean"]).mean(axis=0)],
            "action_std": [round(float(v), 3) for v in np.asarray(out["action_std"]).mean(axis=0)],
            "torso_z_at_end": [round(float(z), 3) if e >= 0 else None for e, z in zip(ended_at, z_end, strict=True)],
            "healthy_z_range": None if z_range is None else list(z_range),
            "ends": end_causes(ended_at, z_end, z_range)}


def main(argv: list[str]) -> dict:
    given = OmegaConf.to_container(OmegaConf.from_dotlist(argv))
    env_name = given.get("env")
    if env_name not in BRAX_TASKS:
        raise SystemExit(f"fall_probe: env= takes one of {', '.join(BRAX_TASKS)}, not {env_name!r}")
    unknown = sorted(set(given) - {"env", "steps", "out", "policy", "episodes"})
    if unknown:
        raise SystemExit(f"fall_probe takes env, steps, out, policy, episodes; not {unknown}")
    policy_file = given.get("policy")
    if policy_file is not None and policy_file != RANDOM and not os.path.isfile(str(policy_file)):
        raise SystemExit(
            f"fall_probe: policy= must be an exported policy file (.npz) or {RANDOM!r}, not {policy_file!r}")
    file_physics = env_physics(env_name)
    steps = int(given.get("steps", 300 if policy_file is None else 1000))
    out = {"env": env_name, "steps": steps, "physics": {}}
    settings = (("brax", None), ("env", file_physics))
    if policy_file is not None:
        episodes = int(given.get("episodes", 20))
        out.update(policy=RANDOM if policy_file == RANDOM else os.path.abspath(policy_file), episodes=episodes)
        for name, physics in settings:
            got = policy_ends(env_name, physics, policy_file, episodes, steps)
            out["physics"][name] = {"options": physics, **got}
            print(f"{env_name} physics={name} {os.path.basename(policy_file)}: return {np.mean(got['returns']):.1f}; "
                  f"episodes {got['ends']}; turned over {got['turned_over']} of {episodes}; torso travelled "
                  f"{np.mean(got['travelled']):.1f}; action mean {got['action_mean']}, spread {got['action_std']}")
        return _write(out, given.get("out"))
    for name, physics in settings:
        rows = probe(env_name, physics, steps)
        out["physics"][name] = {"options": physics, "rows": rows}
        for r in rows:
            print(f"{env_name} physics={name} amplitude {r['amplitude']}: ended at step {r['ended_at_step']}, "
                  f"torso z {r['torso_z_min']}-{r['torso_z_max']}, last {r['torso_z_last']}")
    return _write(out, given.get("out"))


def _write(out: dict, path: str | None) -> dict:
    if path:
        with open(path, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
