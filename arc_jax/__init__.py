"""ARC in JAX: the library (training loop, losses, networks, checkpoints, run directories).

Importing the package installs one import hook, here so that it comes before any other import of
the library and loads no other module (arc_jax.bridge must run without jax): it silences mujoco-mjx's
report that its optional Warp backend is not installed, and nothing else.

`mujoco/mjx/warp/__init__.py` (mujoco-mjx 3.17) `print`s "Failed to import warp: No module named
'warp'" and "Failed to import mujoco_warp: No module named 'warp'" to stdout whenever Warp is absent,
which it is here: the MJX (JAX) backend needs no Warp. The lines are prints, not log records, so a
logging filter cannot catch them. Instead, the hook runs that one module with stdout captured and
writes back every line except those two, and only when the reason is Warp's absence: a Warp that is
installed but broken, or any other output, still shows. Import errors are raised as before. The hook
does nothing until something imports mujoco.mjx.
"""

from __future__ import annotations

import contextlib
import importlib.abc
import importlib.machinery
import io
import re
import sys

_WARP_MODULE = "mujoco.mjx.warp"
_WARP_ABSENT = re.compile(r"^Failed to import (warp|mujoco_warp): No module named 'warp'$")


class _QuietLoader(importlib.abc.Loader):
    def __init__(self, loader):
        self.loader = loader

    def create_module(self, spec):
        return self.loader.create_module(spec)

    def exec_module(self, module) -> None:
        captured = io.StringIO()
        try:
            with contextlib.redirect_stdout(captured):
                self.loader.exec_module(module)
        finally:
            lines = captured.getvalue().splitlines(keepends=True)
            sys.stdout.write("".join(line for line in lines if not _WARP_ABSENT.match(line.rstrip("\n"))))


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name != _WARP_MODULE:
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is not None and spec.loader is not None:
            spec.loader = _QuietLoader(spec.loader)
        return spec


def install_quiet_imports() -> None:
    """Put the hook in front of the import system (once); a no-op if mujoco.mjx is already imported."""
    if _WARP_MODULE not in sys.modules and not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.insert(0, _Finder())


install_quiet_imports()
