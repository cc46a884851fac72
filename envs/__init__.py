"""Environments: the registry, the Brax tasks, Fetch, the driving toy."""

import arc_jax  # noqa: F401  (installs the hook that silences mujoco-mjx's optional-Warp import lines)
