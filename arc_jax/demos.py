"""Expert demonstrations: the `.npz` file format, a strict loader, and the observation normaliser.

File format (one `.npz`, numpy arrays, N trajectories padded to T steps):

| key        | shape               | dtype   | meaning                                              |
| ---------- | ------------------- | ------- | ---------------------------------------------------- |
| `obs`      | [N, T, obs_dim]     | float32 | observation before the action                        |
| `actions`  | [N, T, act_dim]     | float32 | expert action, in the env's action space [-1, 1]     |
| `next_obs` | [N, T, obs_dim]     | float32 | observation after the action                         |
| `dones`    | [N, T]              | float32 | 1 where the step ended the episode by termination    |
| `returns`  | [N]                 | float32 | undiscounted true return of each trajectory          |
| `lengths`  | [N]                 | int32   | optional: valid steps per trajectory (default T)     |
| `metadata` | []                  | str     | JSON: env, obs_dim, act_dim, source (how it was made)|

Steps at or past `lengths[i]` are padding and never used. A time-limit end is not a termination:
its `dones` entry is 0.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from typing import Any

import numpy as np

REQUIRED_KEYS = ("obs", "actions", "next_obs", "dones", "returns", "metadata")


class DemoError(ValueError):
    """A demonstration file that does not match the format or the environment."""


@dataclass(frozen=True)
class Demos:
    """Expert trajectories, checked. Arrays are numpy, shapes as in the module docstring."""

    obs: np.ndarray
    actions: np.ndarray
    next_obs: np.ndarray
    dones: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray
    metadata: dict[str, Any]

    @property
    def num_episodes(self) -> int:
        return int(self.obs.shape[0])

    def transitions(self, episodes: int | None = None) -> dict[str, np.ndarray]:
        """Flatten the first `episodes` trajectories to valid transitions: dict of [M, ...] arrays."""
        n = self.num_episodes if episodes is None else int(episodes)
        if not 1 <= n <= self.num_episodes:
            raise DemoError(f"asked for {n} expert episodes, the file has {self.num_episodes}")
        t = self.obs.shape[1]
        valid = np.arange(t)[None, :] < self.lengths[:n, None]
        return {
            "obs": self.obs[:n][valid],
            "actions": self.actions[:n][valid],
            "next_obs": self.next_obs[:n][valid],
            "dones": self.dones[:n][valid],
        }


def save_demos(
    path: str,
    *,
    obs: np.ndarray,
    actions: np.ndarray,
    next_obs: np.ndarray,
    dones: np.ndarray,
    returns: np.ndarray,
    env: str,
    source: str,
    lengths: np.ndarray | None = None,
    **extra_metadata: Any,
) -> None:
    """Write a demo file atomically (temp file + rename). Checks the arrays on the way out."""
    obs = np.asarray(obs, np.float32)
    actions = np.asarray(actions, np.float32)
    n, t = obs.shape[:2]
    lengths = np.full((n,), t, np.int32) if lengths is None else np.asarray(lengths, np.int32)
    metadata = {
        "env": env,
        "obs_dim": int(obs.shape[-1]),
        "act_dim": int(actions.shape[-1]),
        "num_episodes": int(n),
        "horizon": int(t),
        "return_mean": float(np.mean(returns)),
        "return_std": float(np.std(returns)),
        "source": source,
        **extra_metadata,
    }
    arrays = {
        "obs": obs,
        "actions": actions,
        "next_obs": np.asarray(next_obs, np.float32),
        "dones": np.asarray(dones, np.float32),
        "returns": np.asarray(returns, np.float32),
        "lengths": lengths,
        "metadata": np.asarray(json.dumps(metadata)),
    }
    _check(arrays, metadata["obs_dim"], metadata["act_dim"], env, path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, suffix=".npz.tmp")
    os.close(fd)
    try:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def load_demos(path: str, obs_dim: int, act_dim: int, env: str | None = None) -> Demos:
    """Load and check a demo file against the env's sizes; raises DemoError naming what is wrong."""
    if not os.path.exists(path):
        raise DemoError(f"demo file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except Exception as e:  # a truncated or foreign file
        raise DemoError(f"{path}: not a readable .npz demo file ({type(e).__name__}: {e})") from e
    missing = [k for k in REQUIRED_KEYS if k not in arrays]
    if missing:
        raise DemoError(f"{path}: missing key(s) {missing}; a demo file needs {list(REQUIRED_KEYS)}")
    try:
        metadata = json.loads(str(arrays["metadata"]))
    except json.JSONDecodeError as e:
        raise DemoError(f"{path}: 'metadata' is not JSON ({e})") from e
    if "lengths" not in arrays:
        arrays["lengths"] = np.full(arrays["obs"].shape[:1], arrays["obs"].shape[1], np.int32)
    _check(arrays, obs_dim, act_dim, env, path, metadata.get("env"))
    return Demos(
        obs=arrays["obs"].astype(np.float32),
        actions=arrays["actions"].astype(np.float32),
        next_obs=arrays["next_obs"].astype(np.float32),
        dones=arrays["dones"].astype(np.float32),
        returns=arrays["returns"].astype(np.float32),
        lengths=arrays["lengths"].astype(np.int32),
        metadata=metadata,
    )


def _check(
    arrays: dict[str, np.ndarray],
    obs_dim: int,
    act_dim: int,
    env: str | None,
    path: str,
    file_env: str | None = None,
) -> None:
    if env is not None and file_env is not None and file_env != env:
        raise DemoError(f"{path}: demos were recorded on env '{file_env}', not '{env}'")
    obs = arrays["obs"]
    if obs.ndim != 3:
        raise DemoError(f"{path}: 'obs' must have shape [N, T, {obs_dim}], got {list(obs.shape)}")
    n, t = obs.shape[:2]
    expected = {
        "obs": (n, t, obs_dim),
        "actions": (n, t, act_dim),
        "next_obs": (n, t, obs_dim),
        "dones": (n, t),
        "returns": (n,),
        "lengths": (n,),
    }
    for key, shape in expected.items():
        arr = arrays[key]
        if tuple(arr.shape) != shape:
            raise DemoError(
                f"{path}: '{key}' must have shape {list(shape)} (N={n}, T={t}, obs_dim={obs_dim}, "
                f"act_dim={act_dim}), got {list(arr.shape)}"
            )
        if key == "lengths":
            if not np.issubdtype(arr.dtype, np.integer):
                raise DemoError(f"{path}: 'lengths' must be integer, got {arr.dtype}")
            if np.any(arr < 1) or np.any(arr > t):
                raise DemoError(f"{path}: 'lengths' must lie in [1, {t}]")
            continue
        if not np.issubdtype(arr.dtype, np.floating):
            raise DemoError(f"{path}: '{key}' must be a float array, got dtype {arr.dtype}")
        if not np.all(np.isfinite(arr)):
            raise DemoError(f"{path}: '{key}' contains NaN or inf")
    if np.any(np.abs(arrays["actions"]) > 1.0 + 1e-6):
        raise DemoError(f"{path}: 'actions' must lie in [-1, 1] (the env's action space)")


def normaliser(demos_obs: np.ndarray, std_floor: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension mean and std of expert observations [M, obs_dim].

    The std is raised to at least `std_floor`; one that is still 0 (a constant dimension) becomes 1.
    """
    mean = np.mean(demos_obs, axis=0).astype(np.float32)
    std = np.maximum(np.std(demos_obs, axis=0), std_floor)
    std = np.where(std < 1e-8, 1.0, std).astype(np.float32)
    return mean, std
