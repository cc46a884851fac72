"""A run directory: what `experiments.run` writes, and how to load a trained state back from it.

    run_dir/run.json          env, algo, seeds, backend, physics, demo path, config (TrainConfig), config_hash
    run_dir/checkpoints/      orbax checkpoints of the whole TrainState (see arc_jax.checkpoint)
    run_dir/metrics.jsonl     one JSON line per evaluation
    run_dir/results.json      the final summary
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the file names below import without jax (experiments.report reads runs back)
    from arc_jax.demos import Demos
    from arc_jax.loop import Trainer, TrainState

RUN_FILE = "run.json"
RESULTS_FILE = "results.json"
METRICS_FILE = "metrics.jsonl"


@dataclass
class LoadedRun:
    info: dict
    trainer: Trainer
    state: TrainState  # leading [seeds] axis
    meta: dict  # the checkpoint's sidecar
    demos: Demos | None = None  # the run's demo file, as the trainer was built with it


def read_run_info(run_dir: str) -> dict:
    path = os.path.join(run_dir, RUN_FILE)
    if not os.path.exists(path):
        raise FileNotFoundError(f"{run_dir} is not a run directory (no {RUN_FILE})")
    with open(path) as f:
        return json.load(f)


def build_trainer(info: dict) -> tuple[Trainer, Demos | None]:
    """The Trainer a run.json describes (env, algo, config, demos)."""
    from arc_jax.config import TrainConfig
    from arc_jax.demos import load_demos
    from arc_jax.loop import Trainer
    from envs.registry import make_env

    cfg = TrainConfig.from_dict(info["config"])
    # A run.json without `physics` is of a run that stepped with Brax's own solver options.
    physics = info.get("physics")
    if physics is not None:
        physics = {k: physics[k] for k in ("solver", "iterations", "ls_iterations")}
    spec = make_env(info["env"], backend=info.get("backend"), episode_length=cfg.episode_length, physics=physics)
    demos = None
    if info.get("demo"):
        demos = load_demos(info["demo"], spec.obs_size, spec.action_size, env=spec.name)
    return Trainer(spec, cfg, demos), demos


def load_run(run_dir: str, step: int | None = None) -> LoadedRun:
    """Rebuild the trainer of a run and restore its latest (or given) checkpoint."""
    from arc_jax import checkpoint

    info = read_run_info(run_dir)
    trainer, demos = build_trainer(info)
    target = trainer.init(info["seeds"])
    state, meta = checkpoint.restore(run_dir, target, step)
    return LoadedRun(info=info, trainer=trainer, state=state, meta=meta, demos=demos)
