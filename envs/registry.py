"""One registry: an env name -> an `EnvSpec` (envs/spec.py) with a Brax `Env` and what the trainers need to know."""

from __future__ import annotations

from envs.spec import BRAX_TASKS, FETCH_TASKS, EnvSpec

KNOWN_ENVS = BRAX_TASKS + FETCH_TASKS + ("driving1d", "driving1d_fixed")


class UnknownEnvError(ValueError):
    pass


def make_env(
    name: str, backend: str | None = None, episode_length: int | None = None, physics: dict | None = None
) -> EnvSpec:
    """Resolve an env name. backend: the Brax physics backend for the Mujoco tasks (default 'mjx');
    physics: the MJX solver options of the Mujoco tasks (None: Brax's own; see `envs.brax_tasks`)."""
    if physics is not None and name not in BRAX_TASKS:
        raise ValueError(f"physics settings apply to the Mujoco tasks ({', '.join(BRAX_TASKS)}) only, not '{name}'")
    if name in ("driving1d", "driving1d_fixed"):
        from envs import driving1d

        # driving1d_fixed: the same toy without termination at the goal, for imitation (envs/driving1d.py).
        return EnvSpec(
            name=name,
            env=driving1d.Driving1D(terminate_at_goal=name == "driving1d"),
            episode_length=episode_length or (driving1d.HORIZON if name == "driving1d" else driving1d.FIXED_HORIZON),
            family="toy",
            reward_fn=driving1d.reward_fn,
            expert=lambda obs: driving1d.expert_action(obs),
        )
    if name in BRAX_TASKS:
        from envs import brax_tasks

        return brax_tasks.make(name, backend=backend or "mjx", episode_length=episode_length or 1000, physics=physics)
    if name in FETCH_TASKS:
        from envs import fetch

        return fetch.make(name, episode_length=episode_length)
    raise UnknownEnvError(f"unknown env '{name}'; known envs: {', '.join(KNOWN_ENVS)}")
