"""Checkpoints of the whole training state (orbax), written atomically, with a JSON sidecar.

Layout under `run_dir/checkpoints/`: orbax step folders `<iteration>/` (orbax writes each into a
temporary folder and renames it when complete), and `meta-<iteration>.json` beside them, written
after the folder: the host-side history needed to resume (metrics so far), the state's leaf paths,
and the size and CRC-32 of every file in the step folder. A step counts as complete only once its
sidecar exists, so a run killed while writing leaves at worst an incomplete step that is ignored.

The newest `KEEP` complete checkpoints are kept. On restore, each file is checked against its
recorded size and checksum before orbax reads it; a checkpoint that fails (a truncated, missing or
changed file, an unreadable sidecar, a state of another shape) is reported in one line and the
previous one is tried.

The state saved is everything that changes: all parameters and target parameters, optimizer
states, discriminator and its batch-norm statistics, the replay buffer, env states, rng,
normaliser and counters, for every seed.

Over several processes (`arc_jax.distributed`) the state's leaves are global arrays: orbax's
CheckpointManager, created and called by every process, writes each process's shards and restores
them into the target's shardings (the same process and device count). Process 0 alone writes the
sidecars (the manifest covers every process's files: orbax finishes a step only once all have
written) and removes old or damaged steps; every process then waits for it. On restore every process
checks the files and takes the same decisions. The run directory must be on a file system every
process sees.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import sys
import tempfile
import zlib
from collections.abc import Callable
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

CHECKPOINT_DIR = "checkpoints"
KEEP = 2  # complete checkpoints kept: the newest and the one before it, in case the newest is damaged


class CheckpointError(ValueError):
    """A checkpoint that cannot be restored into the requested run."""


def _folder(run_dir: str) -> str:
    return os.path.join(run_dir, CHECKPOINT_DIR)


def _meta_path(run_dir: str, step: int) -> str:
    return os.path.join(_folder(run_dir), f"meta-{step}.json")


def _manager(run_dir: str) -> ocp.CheckpointManager:
    directory = os.path.abspath(_folder(run_dir))
    options = ocp.CheckpointManagerOptions(max_to_keep=None, create=True, enable_async_checkpointing=False)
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


def _crc32(path: str) -> int:
    crc = 0
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            crc = zlib.crc32(block, crc)
    return crc


def _file_manifest(step_dir: str) -> dict[str, list[int]]:
    """relative path -> [size, CRC-32] of every file orbax wrote for one step."""
    out = {}
    for root, _, files in os.walk(step_dir):
        for name in files:
            path = os.path.join(root, name)
            out[os.path.relpath(path, step_dir)] = [os.path.getsize(path), _crc32(path)]
    return out


def step_folders(run_dir: str) -> list[int]:
    """Every finished orbax step folder, complete (with sidecar) or not."""
    folder = _folder(run_dir)
    if not os.path.isdir(folder):
        return []
    return sorted(int(n) for n in os.listdir(folder) if n.isdigit() and os.path.isdir(os.path.join(folder, n)))


def _remove(run_dir: str, step: int) -> None:
    """Sidecar first: a step interrupted half-way through removal is incomplete, never half-complete."""
    if os.path.exists(_meta_path(run_dir, step)):
        os.remove(_meta_path(run_dir, step))
    shutil.rmtree(os.path.join(_folder(run_dir), str(step)), ignore_errors=True)


def _global(tree) -> bool:
    """Whether `tree` holds arrays spread over several processes (then every process saves its part)."""
    return any(isinstance(x, jax.Array) and not x.is_fully_addressable for x in jax.tree_util.tree_leaves(tree))


def _writer() -> bool:
    """The process that writes sidecars and removes steps: process 0 (or the only one)."""
    return jax.process_index() == 0


def save(run_dir: str, step: int, state, meta: dict, keep: int = KEEP) -> None:
    """Save `state` (any pytree of arrays) as checkpoint `step`, then its sidecar; keep the newest `keep`.

    Over several processes every process calls this with the same global `state`."""
    from arc_jax.distributed import barrier

    if not _global(state):
        state = jax.device_get(state)
    payload, _, _, paths = _flat(state)
    if _writer() and os.path.isdir(os.path.join(_folder(run_dir), str(step))):
        _remove(run_dir, step)  # an incomplete folder of a killed run at this step
    barrier("checkpoint-cleared")
    with _manager(run_dir) as manager:
        manager.save(step, args=ocp.args.StandardSave(payload))
        manager.wait_until_finished()
    if _writer():
        files = _file_manifest(os.path.join(_folder(run_dir), str(step)))
        write_json_atomic(_meta_path(run_dir, step), {"step": step, **meta, "leaf_paths": paths, "files": files})
        complete = all_steps(run_dir)
        for s in step_folders(run_dir):
            if len(complete) > keep and s < complete[-keep]:
                _remove(run_dir, s)
    barrier("checkpoint-saved")  # every process sees the sidecar and the rotation


def discard_after(run_dir: str, step: int | None) -> None:
    """Remove every checkpoint newer than `step` (None: all) and orbax's unfinished temporary folders:
    a resumed run writes those steps again. Over several processes, process 0 removes and every
    process waits for it."""
    from arc_jax.distributed import barrier

    folder = _folder(run_dir)
    if _writer() and os.path.isdir(folder):
        _discard_after(run_dir, step)
    barrier("checkpoints-discarded")


def _discard_after(run_dir: str, step: int | None) -> None:
    folder = _folder(run_dir)
    for s in step_folders(run_dir):
        if step is None or s > step:
            _remove(run_dir, s)
    for name in os.listdir(folder):
        path = os.path.join(folder, name)
        if ocp.utils.TMP_DIR_SUFFIX in name:
            shutil.rmtree(path, ignore_errors=True)
        elif name.startswith("meta-") and not os.path.isdir(os.path.join(folder, name[5:-5])):
            os.remove(path)  # a sidecar whose step folder is gone


def all_steps(run_dir: str) -> list[int]:
    """The complete checkpoints (those with their sidecar), oldest first."""
    return [s for s in step_folders(run_dir) if os.path.exists(_meta_path(run_dir, s))]


def latest_step(run_dir: str) -> int | None:
    """The newest complete checkpoint, or None."""
    steps = all_steps(run_dir)
    return steps[-1] if steps else None


def read_meta(run_dir: str, step: int) -> dict:
    with open(_meta_path(run_dir, step)) as f:
        return json.load(f)


def _check_files(step_dir: str, files: dict) -> None:
    for rel, (size, crc) in sorted(files.items()):
        path = os.path.join(step_dir, rel)
        if not os.path.isfile(path):
            raise CheckpointError(f"{path} is missing")
        actual = os.path.getsize(path)
        if actual != size:
            raise CheckpointError(f"{path} has {actual} bytes, {size} were written (truncated or changed)")
        if _crc32(path) != crc:
            raise CheckpointError(f"{path} fails its checksum (changed since it was written)")


def _restore_one(run_dir: str, step: int, target):
    """Restore one checkpoint or raise CheckpointError with the reason (one line)."""
    try:
        meta = read_meta(run_dir, step)
    except (OSError, ValueError) as e:
        raise CheckpointError(f"its sidecar {_meta_path(run_dir, step)} is unreadable: {e}") from e
    step_dir = os.path.join(_folder(run_dir), str(step))
    if "files" in meta:  # sidecars written before checksums were recorded have none
        _check_files(step_dir, meta["files"])
    payload, leaves, treedef, paths = _flat(target)
    stored_paths = meta.get("leaf_paths", paths)
    if stored_paths != paths:
        extra = sorted(set(stored_paths) - set(paths))[:3]
        missing = sorted(set(paths) - set(stored_paths))[:3]
        raise CheckpointError(
            f"its state has a different structure (a different env, algorithm, network size or seed count?): "
            f"only in the checkpoint: {extra}; only here: {missing}"
        )
    abstract = jax.tree_util.tree_map(ocp.utils.to_shape_dtype_struct, payload)
    absl_logger = logging.getLogger("absl")
    level = absl_logger.level
    # orbax logs (as errors) every other step's damaged metadata while it lists the steps; a failure
    # of this step is raised below, once, so its log lines are not needed
    absl_logger.setLevel(logging.CRITICAL)
    try:
        with _manager(run_dir) as manager:
            restored = manager.restore(step, args=ocp.args.StandardRestore(abstract))
    except Exception as e:  # orbax raises several types for unreadable data and mismatched shapes
        reason = f"{type(e).__name__}: {str(e).splitlines()[0][:300]}"
        raise CheckpointError(f"orbax cannot read {step_dir}: {reason}") from e
    finally:
        absl_logger.setLevel(level)
    # Zero-size leaves were not saved; a global one is taken from the target as it is (it holds no values).
    full = [restored[str(i)] if str(i) in payload
            else x if isinstance(x, jax.Array) and not x.is_fully_addressable
            else np.zeros(np.shape(x), np.asarray(x).dtype)
            for i, x in enumerate(leaves)]
    return jax.tree_util.tree_unflatten(treedef, full), meta


def _warn(line: str) -> None:
    print(f"warning: {line}", file=sys.stderr)


def restore(run_dir: str, target, step: int | None = None, report: Callable[[str], None] = _warn):
    """Restore checkpoint `step` into the structure and shapes of `target`; returns (state, meta).

    With `step=None` the newest checkpoint that restores is used: each one that fails is reported
    through `report` (one line: the file or folder, the step, why) and the one before it is tried.
    Raises CheckpointError (one line) if there is none, or none restores.
    """
    steps = all_steps(run_dir)
    if not steps:
        raise CheckpointError(f"no checkpoint in {_folder(run_dir)}")
    if step is not None:
        if step not in steps:
            raise CheckpointError(f"no checkpoint {step} in {run_dir}; it holds {steps}")
        try:
            return _restore_one(run_dir, step, target)
        except CheckpointError as e:
            raise CheckpointError(f"checkpoint {step} in {run_dir} does not restore: {e}") from e
    failures = []
    for s in reversed(steps):
        try:
            restored = _restore_one(run_dir, s, target)
        except CheckpointError as e:
            failures.append((s, e))
            continue
        for bad, why in failures:
            report(f"checkpoint step {bad} does not restore: {why}; using step {s}")
        return restored
    raise CheckpointError(
        f"no checkpoint in {_folder(run_dir)} restores ({'; '.join(f'step {s}: {e}' for s, e in failures)})"
    )
