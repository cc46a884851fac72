"""Checkpoints of the whole training state (orbax), written atomically, with a JSON sidecar.

Layout under `run_dir/checkpoints/`: orbax step folders `<iteration>/` (orbax writes each into a
temporary folder and renames it when complete, so a killed run never leaves a half checkpoint
that looks whole), and `<iteration>/../meta-<iteration>.json` holding the config, its hash, the
env, the seeds and the host-side history needed to resume (metrics so far).

The state saved is everything that changes: all parameters and target parameters, optimizer
states, discriminator and its batch-norm statistics, the replay buffer, env states, rng,
normaliser and counters, for every seed.
"""

from __future__ import annotations

import json
import os
import tempfile
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

CHECKPOINT_DIR = "checkpoints"


class CheckpointError(ValueError):
    """A checkpoint that cannot be restored into the requested run."""


def _manager(run_dir: str, max_to_keep: int = 2) -> ocp.CheckpointManager:
    directory = os.path.abspath(os.path.join(run_dir, CHECKPOINT_DIR))
    options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True, enable_async_checkpointing=False)
    return ocp.CheckpointManager(directory, options=options)


def write_json_atomic(path: str, payload: Any) -> None:
    """Write JSON to `path` through a temporary file and a rename."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(payload, f, indent=2, default=str)
    os.chmod(tmp, 0o644)  # mkstemp makes it private; results are for everyone to read
    os.replace(tmp, path)


def _flat(tree) -> tuple[dict, list, object, list[str]]:
    """The non-empty leaves by index (orbax refuses zero-size arrays, e.g. MJX's empty `act`),
    all leaves, the treedef, and the leaf paths (a process-independent description of the tree)."""
    with_path, treedef = jax.tree_util.tree_flatten_with_path(tree)
    paths = [jax.tree_util.keystr(p) for p, _ in with_path]
    leaves = [x for _, x in with_path]
    return {str(i): x for i, x in enumerate(leaves) if np.size(x) > 0}, leaves, treedef, paths


def save(run_dir: str, step: int, state, meta: dict, max_to_keep: int = 2) -> None:
    """Save `state` (any pytree of arrays) as checkpoint `step`, then its sidecar."""
    payload, _, _, paths = _flat(state)
    meta = {**meta, "leaf_paths": paths}
    with _manager(run_dir, max_to_keep) as manager:
        manager.save(step, args=ocp.args.StandardSave(payload))
        manager.wait_until_finished()
        kept = set(manager.all_steps())
    folder = os.path.join(run_dir, CHECKPOINT_DIR)
    write_json_atomic(os.path.join(folder, f"meta-{step}.json"), {"step": step, **meta})
    for name in os.listdir(folder):  # drop sidecars of checkpoints orbax has rotated out
        if name.startswith("meta-") and int(name[5:-5]) not in kept:
            os.remove(os.path.join(folder, name))


def all_steps(run_dir: str) -> list[int]:
    """The complete checkpoints (those with their sidecar), oldest first."""
    folder = os.path.join(run_dir, CHECKPOINT_DIR)
    if not os.path.isdir(folder):
        return []
    with _manager(run_dir) as manager:
        steps = sorted(manager.all_steps())
    return [s for s in steps if os.path.exists(os.path.join(folder, f"meta-{s}.json"))]


def latest_step(run_dir: str) -> int | None:
    """The newest complete checkpoint, or None."""
    steps = all_steps(run_dir)
    return steps[-1] if steps else None


def read_meta(run_dir: str, step: int) -> dict:
    with open(os.path.join(run_dir, CHECKPOINT_DIR, f"meta-{step}.json")) as f:
        return json.load(f)


def restore(run_dir: str, target, step: int | None = None):
    """Restore checkpoint `step` (default: latest) into the structure and shapes of `target`.

    Returns (state, meta). Raises CheckpointError if there is none or its shapes differ.
    """
    steps = all_steps(run_dir)
    if not steps:
        raise CheckpointError(f"no checkpoint in {os.path.join(run_dir, CHECKPOINT_DIR)}")
    step = steps[-1] if step is None else step
    if step not in steps:
        raise CheckpointError(f"no checkpoint {step} in {run_dir}; it holds {steps}")
    meta = read_meta(run_dir, step)
    payload, leaves, treedef, paths = _flat(target)
    stored_paths = meta.get("leaf_paths", paths)
    mismatch = None
    if stored_paths != paths:
        extra = sorted(set(stored_paths) - set(paths))[:3]
        missing = sorted(set(paths) - set(stored_paths))[:3]
        mismatch = f"its state has a different structure (only in the checkpoint: {extra}; only here: {missing})"
    if mismatch is None:
        abstract = jax.tree_util.tree_map(ocp.utils.to_shape_dtype_struct, payload)
        try:
            with _manager(run_dir) as manager:
                restored = manager.restore(step, args=ocp.args.StandardRestore(abstract))
        except Exception as e:  # orbax raises several types for mismatched shapes
            mismatch = f"{type(e).__name__}: {str(e).splitlines()[0]}"
    if mismatch is not None:
        raise CheckpointError(
            f"checkpoint {step} in {run_dir} does not match this run's state "
            f"(a different env, algorithm, network size or seed count?): {mismatch}"
        )
    full = [restored[str(i)] if str(i) in payload else np.zeros(np.shape(x), np.asarray(x).dtype)
            for i, x in enumerate(leaves)]
    return jax.tree_util.tree_unflatten(treedef, full), meta
