"""How much action a Brax task takes before its episode ends: open-loop periodic actions.

    python -m experiments.fall_probe env=ant [steps=300] [out=PATH]

From one start (seed 1), action a_j(t) = amplitude * sin(t + 1.3 j) for amplitudes 0, 0.1, 0.3, 0.5 and
1, under Brax's own physics and the env file's (`physics:`). Per row: the step at which the episode ended
(Brax's termination; -1: it did not within `steps`), and the torso's height range up to then and at the
end. Shows why exploration is hard on a task: Brax's ant collides with the floor through its four feet
only (assets/ant.xml: geoms default to contype 0, the feet set 1), so when the legs fold the torso sinks
through the floor below the healthy height 0.2, and a forceful action throws it above 1.0.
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

AMPLITUDES = (0.0, 0.1, 0.3, 0.5, 1.0)
ENV_FILES = os.path.join(os.path.dirname(__file__), "conf", "env")


def probe(env_name: str, physics: dict | None, steps: int) -> list[dict]:
    """One row per amplitude (see the module's docstring) under `physics` (None: Brax's own)."""
    env = make_env(env_name, physics=physics).env
    size = env.action_size

    def rollout(amplitude):
        def step(carry, t):
            state, alive, ended_at = carry
            nxt = env.step(state, amplitude * jnp.sin(t + 1.3 * jnp.arange(size)))
            ended_at = jnp.where((alive > 0) & (nxt.done > 0), t.astype(jnp.int32), ended_at)
            return (nxt, alive * (1.0 - nxt.done), ended_at), nxt.pipeline_state.x.pos[0, 2]

        carry = (env.reset(jax.random.PRNGKey(1)), 1.0, jnp.int32(-1))
        (_, _, ended_at), heights = jax.lax.scan(step, carry, jnp.arange(steps, dtype=jnp.float32))
        return ended_at, heights

    ended, heights = jax.jit(jax.vmap(rollout))(jnp.asarray(AMPLITUDES, jnp.float32))
    rows = []
    for amplitude, end, z in zip(AMPLITUDES, np.asarray(ended), np.asarray(heights), strict=True):
        lived = z[: end + 1] if end >= 0 else z
        rows.append({"amplitude": amplitude, "ended_at_step": int(end), "torso_z_min": round(float(lived.min()), 3),
                     "torso_z_max": round(float(lived.max()), 3), "torso_z_last": round(float(lived[-1]), 3)})
    return rows


def main(argv: list[str]) -> dict:
    given = OmegaConf.to_container(OmegaConf.from_dotlist(argv))
    env_name = given.get("env")
    if env_name not in BRAX_TASKS:
        raise SystemExit(f"fall_probe: env= takes one of {', '.join(BRAX_TASKS)}, not {env_name!r}")
    unknown = sorted(set(given) - {"env", "steps", "out"})
    if unknown:
        raise SystemExit(f"fall_probe takes env, steps, out; not {unknown}")
    file_physics = OmegaConf.to_container(OmegaConf.load(os.path.join(ENV_FILES, f"{env_name}.yaml"))).get("physics")
    steps = int(given.get("steps", 300))
    out = {"env": env_name, "steps": steps, "physics": {}}
    for name, physics in (("brax", None), ("env", file_physics)):
        rows = probe(env_name, physics, steps)
        out["physics"][name] = {"options": physics, "rows": rows}
        for r in rows:
            print(f"{env_name} physics={name} amplitude {r['amplitude']}: ended at step {r['ended_at_step']}, "
                  f"torso z {r['torso_z_min']}-{r['torso_z_max']}, last {r['torso_z_last']}")
    if given.get("out"):
        with open(given["out"], "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
