"""ARC in JAX: the library (training loop, losses, networks, checkpoints, run directories)."""

from arc_jax import quiet_imports as _quiet_imports

_quiet_imports.install()  # mujoco-mjx's "Failed to import warp" lines (see the module)
