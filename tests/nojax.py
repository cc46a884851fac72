"""Run a Python snippet in a fresh process where jax, and what is built on it, cannot be imported:
the check that the numpy bridge and the MuJoCo replay need nothing of the training stack."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TRAINING_STACK = ("jax", "jaxlib", "flax", "optax", "orbax", "brax")


def run_without(blocked: tuple[str, ...], body: str, timeout: float) -> subprocess.CompletedProcess:
    """`body` (dedented) in `python -c` from the repo root, after every module of `blocked` is made
    unimportable (and that checked for jax); returns the finished process."""
    preamble = textwrap.dedent(
        f"""
        import sys
        for name in {tuple(blocked)!r}:
            sys.modules[name] = None  # any `import name` now raises ImportError
        try:
            import jax
            raise SystemExit("jax was importable")
        except ImportError:
            pass
        """
    )
    script = preamble + textwrap.dedent(body)
    env = {**os.environ, "PYTHONPATH": ROOT}
    return subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=timeout)
