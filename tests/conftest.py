"""Shared fixtures: the driving toy, its demos, and a CPU-friendly XLA setting.

The suites are dominated by XLA compile time on CPU, not by the (tiny) training runs, so the
backend's optimisation level is lowered before jax starts: compiles get about 2-3x faster and the
compiled code a few times slower, which is the right trade for test-sized runs. And many tests
compile the same programs (the CLI tests' subprocesses: a run, the same run killed, its resume; the
same tiny configs in several files), so the session shares one persistent compilation cache, a fresh
directory per session (nothing carries over between sessions), removed at exit.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()

if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="arc-jax-test-xla-cache-")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache  # read by jax here and by the tests' subprocesses
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")

import pytest  # noqa: E402

from experiments.analyses.driving_report import driving_demos  # noqa: E402


@pytest.fixture(scope="session")
def driving_spec():
    from envs.registry import make_env

    return make_env("driving1d")


@pytest.fixture(scope="session")
def toy_demos(driving_spec, tmp_path_factory):
    """envs/demos/driving1d.npz when it exists, else expert rollouts saved to a temp dir."""
    return driving_demos(driving_spec, str(tmp_path_factory.mktemp("demos")))
