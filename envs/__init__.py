"""Environments: the registry, the Brax tasks, Fetch, the driving toy."""

from arc_jax import quiet_imports as _quiet_imports

_quiet_imports.install()  # mujoco-mjx's "Failed to import warp" lines (see the module)
