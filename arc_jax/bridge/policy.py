"""The numpy policy runtime: read an exported deterministic actor and run it, with no JAX.

This module imports numpy and the standard library only, so it can be copied into a ROS node
(or any Python control loop) on its own. `arc_jax.export` writes the files from a trained run.

File format, version 1: one NumPy `.npz` archive, read with `allow_pickle=False` (no code runs
on load), holding

| key         | shape                       | meaning                                           |
| ----------- | --------------------------- | ------------------------------------------------- |
| `meta`      | uint8 [n]                   | UTF-8 JSON, the description below                 |
| `kernel_i`  | float32 [sizes[i], sizes[i+1]] | dense layer i, i = 0 .. L-1; the last is the mean head |
| `bias_i`    | float32 [sizes[i+1]]        |                                                   |
| `obs_mean`  | float32 [obs_size]          | observation normaliser                            |
| `obs_std`   | float32 [obs_size]          | (all > 0)                                         |

`meta` holds format = "arc-jax-policy", version, sizes = [obs_size, h_1, ..., action_size],
activation (one of ACTIVATIONS), action_low and action_high [action_size], sha256 (one digest
per array), and the provenance written by the exporter (env, algo, config_hash, seed, step,
episode_length, ...). The policy is

    h_0 = (obs - obs_mean) / obs_std
    h_i = activation(h_{i-1} @ kernel_{i-1} + bias_{i-1})          i = 1 .. L-1
    action = centre + half_range * tanh(h_{L-1} @ kernel_{L-1} + bias_{L-1})

with centre = (high + low) / 2 and half_range = (high - low) / 2 (for [-1, 1]: tanh exactly).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

FORMAT = "arc-jax-policy"
VERSION = 1
REQUIRED_META = ("format", "version", "sizes", "activation", "action_low", "action_high", "sha256")

# The same functions as flax's nn.relu / tanh / elu / leaky_relu (default slopes 1 and 0.01).
ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "relu": lambda x: np.maximum(x, 0.0),
    "tanh": np.tanh,
    "elu": lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0.0))),
    "leaky_relu": lambda x: np.where(x >= 0, x, 0.01 * x),
    "swish": lambda x: x * (0.5 + 0.5 * np.tanh(0.5 * x)),  # x * sigmoid(x), without exp's overflow
}


class PolicyFileError(ValueError):
    """A policy file that is unreadable, truncated, altered, or not in this format."""


def array_digest(x: np.ndarray) -> str:
    """sha256 of an array's dtype, shape and bytes (so a reshaped or retyped array does not match)."""
    x = np.ascontiguousarray(x)
    h = hashlib.sha256(f"{x.dtype.str}{x.shape}".encode())
    h.update(x.tobytes())
    return h.hexdigest()


def _check(meta: dict[str, Any], arrays: dict[str, np.ndarray], where: str) -> None:
    """Raise PolicyFileError naming the first thing wrong with (meta, arrays); checksums last."""

    def fail(problem: str) -> None:
        raise PolicyFileError(f"{where}: {problem}")

    if meta.get("format") != FORMAT:
        fail(f"not an arc-jax policy file (format {meta.get('format')!r}, expected {FORMAT!r})")
    if not isinstance(meta.get("version"), int) or meta["version"] > VERSION:
        fail(f"format version {meta.get('version')!r}; this runtime reads versions up to {VERSION}")
    missing = [k for k in REQUIRED_META if k not in meta]
    if missing:
        fail(f"metadata lacks {missing}")
    sizes = meta["sizes"]
    if not (isinstance(sizes, list) and len(sizes) >= 2 and all(isinstance(s, int) and s > 0 for s in sizes)):
        fail(f"sizes must be a list of at least two positive ints, got {sizes!r}")
    if meta["activation"] not in ACTIVATIONS:
        fail(f"unknown activation {meta['activation']!r}; this runtime knows {sorted(ACTIVATIONS)}")
    expected = {"obs_mean": (sizes[0],), "obs_std": (sizes[0],)}
    for i in range(len(sizes) - 1):
        expected[f"kernel_{i}"] = (sizes[i], sizes[i + 1])
        expected[f"bias_{i}"] = (sizes[i + 1],)
    for name, shape in expected.items():
        if name not in arrays:
            fail(f"array '{name}' is missing (sizes {sizes} need {sorted(expected)})")
        x = arrays[name]
        if x.shape != shape or not np.issubdtype(x.dtype, np.floating):
            fail(f"array '{name}' is {x.dtype}{list(x.shape)}; sizes {sizes} declare float{list(shape)}")
        if not np.all(np.isfinite(x)):
            fail(f"array '{name}' holds non-finite values (NaN or inf): was the run diverged?")
    if not np.all(arrays["obs_std"] > 0):
        fail("obs_std must be positive")
    low, high = np.asarray(meta["action_low"], float), np.asarray(meta["action_high"], float)
    if low.shape != (sizes[-1],) or high.shape != (sizes[-1],) or not np.all(low < high):
        fail(f"action_low, action_high must be [{sizes[-1]}] each with low < high: {low.tolist()}, {high.tolist()}")
    digests = meta["sha256"]
    for name in expected:
        if not isinstance(digests, dict) or digests.get(name) != array_digest(arrays[name]):
            fail(f"array '{name}' does not match its checksum: the file was altered or corrupted")


def write_policy_file(path: str, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """Write a policy file (atomically: a temporary file, then a rename). Returns the meta written.

    meta: the description without format, version and sha256 (filled in here); arrays: as in the
    module docstring. The file is checked exactly as `read_policy_file` checks it, before writing.
    """
    arrays = {k: np.asarray(v, np.float32) for k, v in arrays.items()}
    meta = {**meta, "format": FORMAT, "version": VERSION, "sha256": {k: array_digest(v) for k, v in arrays.items()}}
    _check(meta, arrays, path)
    blob = np.frombuffer(json.dumps(meta, indent=1, sort_keys=True).encode(), np.uint8)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:  # a file object: numpy does not append ".npz" to the name
            np.savez(f, meta=blob, **arrays)
        os.replace(tmp, path)
    except BaseException:
        os.remove(tmp)
        raise
    return meta


def read_policy_file(path: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read and check a policy file. Returns (meta, arrays); raises PolicyFileError if it is bad."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no policy file at {path}")
    try:
        with np.load(path, allow_pickle=False) as archive:
            arrays = {name: archive[name] for name in archive.files}  # reading checks each member's CRC
    except Exception as e:  # zipfile, numpy and OS errors: all mean the bytes are not a whole archive
        problem = f"{type(e).__name__}: {e}"
        raise PolicyFileError(f"{path}: cannot read the archive (truncated or corrupted?): {problem}") from e
    if "meta" not in arrays:
        raise PolicyFileError(f"{path}: not an arc-jax policy file (no 'meta' entry)")
    try:
        meta = json.loads(arrays.pop("meta").tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PolicyFileError(f"{path}: the 'meta' entry is not valid JSON: {e}") from e
    if not isinstance(meta, dict):
        raise PolicyFileError(f"{path}: the 'meta' entry is not a JSON object")
    _check(meta, arrays, path)
    return meta, arrays


@dataclass(frozen=True)
class NumpyPolicy:
    """The deterministic actor in numpy. Call it with obs [obs_size] or [..., obs_size] -> action [..., action_size].

    dtype: the arithmetic (float32, as trained, by default); actions come back in that dtype.
    """

    meta: dict[str, Any]
    kernels: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    obs_mean: np.ndarray
    obs_std: np.ndarray
    centre: np.ndarray
    half_range: np.ndarray
    dtype: type = np.float32

    @property
    def obs_size(self) -> int:
        return int(self.meta["sizes"][0])

    @property
    def action_size(self) -> int:
        return int(self.meta["sizes"][-1])

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, self.dtype)
        if x.ndim == 0 or x.shape[-1] != self.obs_size:
            raise ValueError(f"observation of shape {x.shape}; this policy expects [..., {self.obs_size}]")
        act = ACTIVATIONS[self.meta["activation"]]
        h = (x - self.obs_mean) / self.obs_std
        for kernel, bias in zip(self.kernels[:-1], self.biases[:-1], strict=True):
            h = act(h @ kernel + bias)
        return self.centre + self.half_range * np.tanh(h @ self.kernels[-1] + self.biases[-1])


def load_policy(path: str, dtype: type = np.float32) -> NumpyPolicy:
    """Load an exported policy: a callable obs [..., obs_size] -> action [..., action_size]."""
    meta, arrays = read_policy_file(path)
    n = len(meta["sizes"]) - 1
    cast = lambda x: np.asarray(x, dtype)
    low, high = cast(meta["action_low"]), cast(meta["action_high"])
    return NumpyPolicy(
        meta=meta,
        kernels=tuple(cast(arrays[f"kernel_{i}"]) for i in range(n)),
        biases=tuple(cast(arrays[f"bias_{i}"]) for i in range(n)),
        obs_mean=cast(arrays["obs_mean"]),
        obs_std=cast(arrays["obs_std"]),
        centre=(high + low) / 2,
        half_range=(high - low) / 2,
        dtype=dtype,
    )
