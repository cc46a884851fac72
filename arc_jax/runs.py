"""A run directory: the one module that writes it, resumes it and reads it back.

    run_dir/run.json          env, algo, seeds, backend, physics, demo path, eval seed, config (TrainConfig),
                              config_hash
    run_dir/checkpoints/      orbax checkpoints of the whole TrainState (see arc_jax.checkpoint)
    run_dir/metrics.jsonl     one JSON line per evaluation
    run_dir/results.json      the final summary

`train(run)` runs or resumes a `RunSpec` into its directory: it checks everything before writing
anything, then alternates compiled chunks with evaluations, logs each evaluation, checkpoints (the
policy is `should_checkpoint`) and writes the results. A resume takes every setting from run.json
(`resume_spec`); only `total_steps` may grow, which extends the run.

Over several processes (`distributed=true`, `arc_jax.distributed`) every process runs `train` on its
part of the global state; every check is made by every process, process 0 alone writes (run.json,
metrics, TensorBoard, results; checkpoints are written together through orbax), and every host-side
decision (finite, time budget) is taken on values gathered to every process.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the file names below import without jax (experiments.report reads runs back)
    from arc_jax.demos import Demos
    from arc_jax.loop import Trainer, TrainState

RUN_FILE = "run.json"
RESULTS_FILE = "results.json"
METRICS_FILE = "metrics.jsonl"
RUN_KEYS = ("env", "algo", "seeds", "backend", "physics", "demo", "eval_seed")  # what a run is, beside its config
POLICIES_DIR = "policies"  # keep_policies: step<env steps (BC: iteration)>_seed<seed>.npz, one per evaluation
DEFAULT_EVAL_SEED = 12345  # what run.json files written before eval_seed was stored used


class RunError(ValueError):
    """A run that cannot go as asked (bad settings, a run directory it cannot use): one line, exit 2."""


class NotFiniteError(Exception):
    """A NaN or inf in the losses or parameters: exit code 3, the last good checkpoint kept."""


@dataclass
class RunSpec:
    """Everything a run needs, resolved and checked."""

    env: str
    algo: str
    seeds: list[int]
    config: Any  # TrainConfig
    run_dir: str
    resume: bool = False
    demo: str | None = None
    backend: str | None = None
    devices: Any = 1
    checkpoint_every: int = 1
    progress: bool = False
    tensorboard: bool = False
    eval_seed: int = DEFAULT_EVAL_SEED
    time_budget_s: float | None = None
    # write each seed's evaluated policy at every evaluation (the numpy bridge's file, POLICIES_DIR)
    keep_policies: bool = False
    # MJX solver options of a Mujoco task (a dict of envs.brax_tasks.PHYSICS_KEYS), "brax" (Brax's
    # own) or None (not an MJX task; a run.json from before the setting: Brax's own too)
    physics: Any = None


@dataclass
class Finished:
    """What `train` returns: the results (as written to results.json) and what the figures need."""

    results: dict
    history: list[dict]
    last_eval: dict
    info: dict
    spec: Any  # EnvSpec
    demos: Demos | None = None


# -- reading a run directory -----------------------------------------------------------------------
def read_run_info(run_dir: str) -> dict:
    path = os.path.join(run_dir, RUN_FILE)
    if not os.path.exists(path):
        raise FileNotFoundError(f"{run_dir} is not a run directory (no {RUN_FILE})")
    with open(path) as f:
        return json.load(f)


def policy_file(run_dir: str, point: int, seed: int) -> str:
    """A seed's kept policy (keep_policies) at the evaluation at `point` (env steps; BC: iteration)."""
    return os.path.join(run_dir, POLICIES_DIR, f"step{point:09d}_seed{seed}.npz")


def read_metrics(run_dir: str) -> list[dict]:
    """metrics.jsonl: one dict per evaluation, oldest first."""
    with open(os.path.join(run_dir, METRICS_FILE)) as f:
        return [json.loads(line) for line in f if line.strip()]


def read_results(run_dir: str) -> dict:
    """results.json, with `run_dir` added; ValueError if the run has not finished."""
    path = os.path.join(run_dir, RESULTS_FILE)
    if not os.path.exists(path):
        raise ValueError(f"{run_dir} has no {RESULTS_FILE} (not a finished run)")
    with open(path) as f:
        return {**json.load(f), "run_dir": run_dir}


@dataclass
class LoadedRun:
    info: dict
    trainer: Trainer
    state: TrainState  # leading [seeds] axis
    meta: dict  # the checkpoint's sidecar
    demos: Demos | None = None  # the run's demo file, as the trainer was built with it


def build_trainer(info: dict) -> tuple[Trainer, Demos | None]:
    """The Trainer a run.json describes (env, algo, config, demos)."""
    from arc_jax.config import TrainConfig
    from arc_jax.demos import load_demos
    from arc_jax.loop import Trainer
    from envs.registry import make_env

    cfg = TrainConfig.from_dict(info["config"])
    spec = make_env(info["env"], backend=info.get("backend"), episode_length=cfg.episode_length,
                    physics=solver_options(info.get("physics")))
    demos = None
    if info.get("demo"):
        demos = load_demos(info["demo"], spec.obs_size, spec.action_size, env=spec.name)
    return Trainer(spec, cfg, demos), demos


def solver_options(physics) -> dict | None:
    """What `make_env(physics=...)` takes for a RunSpec's physics: None keeps Brax's own."""
    return physics if isinstance(physics, dict) else None


def load_run(run_dir: str, step: int | None = None) -> LoadedRun:
    """Rebuild the trainer of a run and restore its latest (or given) checkpoint."""
    from arc_jax import checkpoint

    info = read_run_info(run_dir)
    trainer, demos = build_trainer(info)
    target = trainer.init(info["seeds"])
    state, meta = checkpoint.restore(run_dir, target, step)
    return LoadedRun(info=info, trainer=trainer, state=state, meta=meta, demos=demos)


# -- resuming: the run comes from run.json ---------------------------------------------------------
def _stored_config(stored: dict, run_dir: str):
    from arc_jax.config import TrainConfig

    try:
        return TrainConfig.from_dict(dict(stored["config"]))  # lists back to tuples: no list/tuple "differences"
    except (TypeError, ValueError) as e:
        raise RunError(f"cannot resume {run_dir}: its {RUN_FILE} does not describe a run of this version ({e})") from e


def _info_of(run: RunSpec) -> dict:
    """What run.json would hold about `run`, for comparing (the demo path as given, made absolute)."""
    return {"env": run.env, "algo": run.algo, "seeds": list(run.seeds), "backend": run.backend,
            "physics": run.physics, "demo": None if run.demo is None else os.path.abspath(run.demo),
            "eval_seed": run.eval_seed,
            "config": run.config.to_dict()}


def differences(stored: dict, current: dict, run_dir: str, keys: Iterable[str] | None = None) -> list[str]:
    """`name (run.json: X, given: Y)` for every one of `keys` (default: all) where `current` (a
    run.json-like dict) differs from the stored run.json. `total_steps` may grow (that extends the
    run); it differs only when smaller."""
    stored_cfg, current_cfg = _stored_config(stored, run_dir), _stored_config(current, run_dir)
    config_keys = list(stored_cfg.to_dict())
    keys = list(RUN_KEYS) + config_keys if keys is None else list(keys)
    out = []
    for key in keys:
        if key in RUN_KEYS:
            if key == "eval_seed" and "eval_seed" not in stored:
                continue  # not recorded by older versions: the given one is used
            was, now = stored.get(key), current.get(key)
            if key == "physics" and "physics" not in stored and stored.get("backend") == "mjx":
                was = "brax"  # recorded since the setting exists; before it, every run stepped with Brax's own
        elif key in config_keys:
            was, now = getattr(stored_cfg, key), getattr(current_cfg, key)
            if key == "total_steps" and now >= was:
                continue
        else:
            continue
        if was != now:
            out.append(f"{key} (run.json: {was!r}, given: {now!r})")
    return out


def resume_spec(given: RunSpec, explicit: Iterable[str]) -> RunSpec:
    """The run to resume in `given.run_dir`: env, algo, seeds and every setting from its run.json.

    `explicit` names what the command line gave; each must agree with run.json, except
    `total_steps`, which may grow (the run is extended). How the run is driven (devices, progress,
    tensorboard, checkpoint_every, time budget) comes from `given`. Raises RunError naming the
    differences.
    """
    stored = read_run_info(given.run_dir)
    explicit = set(explicit)
    diff = differences(stored, _info_of(given), given.run_dir, explicit)
    if diff:
        raise RunError(
            f"cannot resume {given.run_dir}: the command line differs from its {RUN_FILE} in {', '.join(diff)}; "
            f"a resume takes every setting from {RUN_FILE}, and only total_steps may grow (that extends the run)"
        )
    config = _stored_config(stored, given.run_dir)
    if "total_steps" in explicit:
        config = config.replace(total_steps=given.config.total_steps)
    return RunSpec(
        env=stored["env"], algo=stored["algo"], seeds=list(stored["seeds"]), config=config,
        run_dir=given.run_dir, resume=True, demo=stored.get("demo"), backend=stored.get("backend"),
        physics=stored.get("physics", "brax" if stored.get("backend") == "mjx" else None),
        devices=given.devices, checkpoint_every=given.checkpoint_every, progress=given.progress,
        tensorboard=given.tensorboard, eval_seed=int(stored.get("eval_seed", given.eval_seed)),
        time_budget_s=given.time_budget_s, keep_policies=given.keep_policies,
    )


# -- building the run (all checks before anything is written) --------------------------------------
def _load_demos(run: RunSpec, spec, algo):
    from arc_jax.demos import DemoError, load_demos

    if not (algo.imitation or run.demo):
        return None, None
    demo_path = os.path.abspath(run.demo or spec.demo_path)
    if not os.path.exists(demo_path):
        raise RunError(
            f"demo file not found: {demo_path} (make it with `python -m experiments.expert env={run.env}` "
            f"or pass demo=PATH)"
        )
    try:
        demos = load_demos(demo_path, spec.obs_size, spec.action_size, env=spec.name)
        if algo.imitation:
            demos.transitions(run.config.expert_episodes)
    except DemoError as e:
        raise RunError(str(e)) from e
    return demo_path, demos


def prepare(run: RunSpec):
    """Env, demos, trainer and run.json contents; raises RunError for any impossible combination."""
    import numpy as np

    from arc_jax.algorithms import get_algorithm
    from arc_jax.config import ConfigError
    from arc_jax.loop import Trainer
    from envs.registry import make_env

    try:
        run.config.validate()
        spec = make_env(run.env, backend=run.backend, episode_length=run.config.episode_length,
                        physics=solver_options(run.physics))
    except (ConfigError, ValueError) as e:
        raise RunError(str(e)) from e
    algo = get_algorithm(run.algo)
    demo_path, demos = _load_demos(run, spec, algo)
    try:
        trainer = Trainer(spec, run.config, demos if algo.imitation else None)
    except (ConfigError, ValueError) as e:
        raise RunError(str(e)) from e
    imitated = demos.returns[: run.config.expert_episodes] if demos is not None and algo.imitation else None
    info = {
        "env": run.env,
        "algo": run.algo,
        "seeds": run.seeds,
        "backend": run.backend,
        "physics": run.physics,
        # the solver options the env steps with (MJX tasks; None elsewhere)
        "physics_options": spec.info.get("physics"),
        "demo": demo_path if algo.imitation else None,
        "eval_seed": run.eval_seed,
        "config": run.config.to_dict(),
        "config_hash": run.config.hash(),
        "expert_return_mean": None if demos is None else float(np.mean(demos.returns)),
        "expert_return_std": None if demos is None else float(np.std(demos.returns)),
        # The file's mean above; this one is of the first `expert_episodes`, the ones imitated.
        "imitated_return_mean": None if imitated is None else float(np.mean(imitated)),
    }
    return spec, demos, trainer, info


# -- creating or reopening the directory -----------------------------------------------------------
@dataclass
class Progress:
    """Where a run stands: iterations done, the evaluations logged so far, wall clock before this process."""

    iteration: int = 0
    history: list[dict] = field(default_factory=list)
    wall_before: float = 0.0
    # Where the evaluation rides along: the record of `iteration` without its evaluation, which the
    # next chunk (or an evaluation-only chunk at the end) completes; None when there is none to complete.
    pending: dict | None = None


def write_metrics(run_dir: str, history: list[dict]) -> None:
    with open(os.path.join(run_dir, METRICS_FILE), "w") as f:
        f.writelines(json.dumps(record) + "\n" for record in history)


def append_metrics(run_dir: str, record: dict) -> None:
    with open(os.path.join(run_dir, METRICS_FILE), "a") as f:
        f.write(json.dumps(record) + "\n")


def _create(run: RunSpec, info: dict) -> None:
    from arc_jax import checkpoint, distributed

    if os.path.exists(os.path.join(run.run_dir, RUN_FILE)):
        raise RunError(f"{run.run_dir} already holds a run; pass resume=true to continue it or another run_dir")
    distributed.barrier("run-dir-checked")  # every process has checked before process 0 writes
    if distributed.is_writer():
        os.makedirs(run.run_dir, exist_ok=True)
        checkpoint.write_json_atomic(os.path.join(run.run_dir, RUN_FILE), info)
        write_metrics(run.run_dir, [])


def _restore(run: RunSpec, state) -> tuple[Any, Progress]:
    """The newest checkpoint that restores (damaged ones are reported and skipped), or a fresh start
    when the run was stopped before its first checkpoint. RunError when nothing is left to resume."""
    from arc_jax import checkpoint

    if not checkpoint.all_steps(run.run_dir):
        logged = len(read_metrics(run.run_dir)) if os.path.exists(os.path.join(run.run_dir, METRICS_FILE)) else 0
        finished = os.path.exists(os.path.join(run.run_dir, RESULTS_FILE))
        # A run killed before its first checkpoint was complete starts over, which is resuming it; one
        # that has logged evaluations past its first checkpoint has lost its checkpoints.
        if finished or logged > run.checkpoint_every:
            raise RunError(
                f"cannot resume {run.run_dir}: it holds no complete checkpoint in {checkpoint.CHECKPOINT_DIR}/ "
                f"but has {logged} evaluation(s) logged{' and results' if finished else ''}; "
                f"start it again in a new run_dir"
            )
        checkpoint.discard_after(run.run_dir, None)
        return state, Progress()  # stopped before its first checkpoint: starting over is resuming
    try:
        state, meta = checkpoint.restore(run.run_dir, state)
    except checkpoint.CheckpointError as e:
        raise RunError(f"cannot resume {run.run_dir}: {e}") from e
    checkpoint.discard_after(run.run_dir, meta["step"])  # damaged or unfinished newer ones
    return state, Progress(meta["iteration"], meta["history"], meta["wall_clock_s"], meta.get("pending"))


def open_run(run: RunSpec, info: dict, trainer, transform: str | None = None) -> tuple[Any, Progress]:
    """Create the run directory, or reopen it to resume: the state to go on from and the progress.
    The directory is checked before the state is built (compiled). transform: this run's reward
    transform in a group's trainer (None: the trainer's own). Over several processes the state is
    global, each process holding its part (`arc_jax.distributed.init_state`)."""
    from arc_jax import checkpoint, distributed

    transforms = None if transform is None else [transform] * len(run.seeds)
    if not run.resume:
        _create(run, info)
        return distributed.init_state(trainer, run.seeds, run.devices, transforms), Progress()
    if not os.path.exists(os.path.join(run.run_dir, RUN_FILE)):
        raise RunError(f"resume=true but {run.run_dir} holds no run to resume (no {RUN_FILE})")
    stored = read_run_info(run.run_dir)
    diff = differences(stored, info, run.run_dir)
    if diff:
        raise RunError(f"cannot resume {run.run_dir}: its {RUN_FILE} differs from this run in {', '.join(diff)}")
    # _restore ends at a point every process passes (orbax's restore or checkpoint.discard_after):
    # every process has read run.json and metrics.jsonl before process 0 rewrites them below.
    state, progress = _restore(run, distributed.init_state(trainer, run.seeds, run.devices, transforms))
    if not distributed.is_writer():
        return state, progress
    if run.config.total_steps > stored["config"]["total_steps"]:  # extended: run.json says what the run now is
        checkpoint.write_json_atomic(os.path.join(run.run_dir, RUN_FILE), {**stored, **info})
        for stale in (RESULTS_FILE, "table.md"):
            if os.path.exists(os.path.join(run.run_dir, stale)):
                os.remove(os.path.join(run.run_dir, stale))
    # The metrics file restarts from the checkpoint's history: evaluations logged after the last
    # checkpoint by a killed process are redone, not duplicated.
    write_metrics(run.run_dir, progress.history)
    return state, progress


# -- the host loop ---------------------------------------------------------------------------------
def should_checkpoint(run: RunSpec, evaluations: int, iteration: int, total_iterations: int, out_of_time: bool) -> bool:
    """The checkpoint policy: every `checkpoint_every` evaluations, at the end, and when out of time."""
    return evaluations % run.checkpoint_every == 0 or iteration == total_iterations or out_of_time


def device_description() -> str:
    import jax

    d = jax.devices()[0]
    kind = getattr(d, "device_kind", d.platform)
    return f"{len(jax.devices())}x {kind} ({d.platform}), jax {jax.__version__}"


def _record(trainer, agent_steps, metrics: dict, ev: dict | None, iteration: int, wall: float) -> dict:
    """One evaluation point's metrics.jsonl line; ev None: without its evaluation (`_evaluated` adds it)."""
    import numpy as np

    from arc_jax import distributed

    record = {
        "iteration": iteration,
        "env_steps": int(iteration * trainer.steps_per_iteration) if trainer.algo.learner != "bc" else 0,
        "gradient_steps": int(np.asarray(distributed.fetch(agent_steps))[0]),
        "wall_clock_s": wall,
        **{k: float(np.mean(v)) for k, v in metrics.items() if k != "finite"},
        # the same per seed, in the run's order of seeds (a seed's train_return: its own episodes')
        "per_seed": {k: np.asarray(v, np.float64).reshape(-1).tolist() for k, v in metrics.items() if k != "finite"},
    }
    return record if ev is None else _evaluated(record, ev)


def _evaluated(record: dict, ev: dict) -> dict:
    evaluation = {**_return_stats(ev["returns"], "eval"), **_sampled(ev)}
    head = {k: record[k] for k in ("iteration", "env_steps", "gradient_steps")}
    return {**head, **evaluation, **{k: v for k, v in record.items() if k not in head}}


def _return_stats(returns, name: str) -> dict:
    """An evaluation's returns [seeds, episodes] as <name>_return_mean and <name>_return_std over the
    seeds' mean returns, and <name>_returns_per_seed."""
    import numpy as np

    per_seed = np.asarray(returns).mean(axis=1)
    return {f"{name}_return_mean": float(per_seed.mean()), f"{name}_return_std": float(per_seed.std()),
            f"{name}_returns_per_seed": per_seed.tolist()}


def _sampled(ev: dict) -> dict:
    """The sampled policy's evaluation (`eval_sampled`), as `_return_stats` "eval_sampled"; {} without it."""
    return _return_stats(ev["returns_sampled"], "eval_sampled") if "returns_sampled" in ev else {}


def _check_finite(metrics: dict, run: RunSpec, trainer, iteration: int) -> None:
    import numpy as np

    finite = np.asarray(metrics["finite"]).astype(bool)
    for k, v in metrics.items():
        if k != "finite":
            finite &= np.isfinite(np.asarray(v, np.float64))
    if not finite.all():
        bad = [run.seeds[i] for i in np.flatnonzero(~finite)]
        raise NotFiniteError(
            f"NaN or inf in the losses or parameters of seed(s) {bad} by env step "
            f"{iteration * trainer.steps_per_iteration} (iteration {iteration}); the last good checkpoint "
            f"in {run.run_dir} is kept"
        )


def _progress_bar(run: RunSpec, algos: list[str], trainer, start_iteration: int):
    from tqdm import tqdm

    from arc_jax import distributed

    return tqdm(
        total=trainer.total_iterations * trainer.steps_per_iteration,
        initial=start_iteration * trainer.steps_per_iteration,
        unit="grad step" if trainer.algo.learner == "bc" else "env step",
        unit_scale=True,
        desc=f"{run.env} {'+'.join(algos)} x{len(run.seeds)}",
        disable=not run.progress or not distributed.is_writer(),  # one bar: process 0's
        dynamic_ncols=True,
    )


class _Logger:
    """metrics.jsonl, and TensorBoard when asked for; over several processes, process 0's only."""

    def __init__(self, run: RunSpec):
        from arc_jax import distributed

        self.run_dir, self.writer, self.active = run.run_dir, None, distributed.is_writer()
        if run.tensorboard and self.active:
            from tensorboardX import SummaryWriter

            self.writer = SummaryWriter(os.path.join(run.run_dir, "tb"))

    def log(self, record: dict, step: int) -> None:
        if not self.active:
            return
        append_metrics(self.run_dir, record)
        if self.writer is not None:
            for k, v in record.items():
                if isinstance(v, float):
                    self.writer.add_scalar(k, v, step)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


@dataclass
class _Member:
    """One run of a group: its spec, run.json contents, rows of the group's state (None: a group of
    one, the whole state), and progress."""

    run: RunSpec
    info: dict
    rows: slice | None
    progress: Progress
    logger: _Logger | None = None

    def take(self, tree):
        """This run's rows of a pytree with a leading [members] axis."""
        import jax

        return tree if self.rows is None else jax.tree_util.tree_map(lambda x: x[self.rows], tree)


def _loop(members: list[_Member], trainer, state, started: float | None = None, deadline: float | None = None):
    """Chunks, evaluations, logs and checkpoints until the end of the schedule or the time budget,
    for every member of the group (one run: a group of one). Returns (state, iteration, the last
    evaluation of every member or None). started: the time the wall clocks count from (default now);
    deadline: the time past which it stops at the next evaluation (default: `time_budget_s` after
    `started`).

    Where the evaluation rides along (`Trainer.evaluates_along`), a chunk returns the evaluation of
    the state it started from: each point's record waits for the next chunk (`Progress.pending`, kept
    in the checkpoints), and one evaluation-only pass of the chunk program ends the run."""
    import jax

    from arc_jax import distributed

    lead, along = members[0].run, trainer.evaluates_along
    eval_key = jax.random.PRNGKey(lead.eval_seed)
    # The key depends on the iteration alone: a resumed run evaluates as an uninterrupted one.
    key_at = lambda it: jax.random.fold_in(eval_key, it)
    iteration, last_eval = members[0].progress.iteration, None
    bar = _progress_bar(lead, [m.run.algo for m in members], trainer, iteration)
    t_start = time.time() if started is None else started
    if deadline is None and lead.time_budget_s is not None:
        deadline = t_start + lead.time_budget_s
    for m in members:
        m.logger = _Logger(m.run)
    wall = lambda m: m.progress.wall_before + time.time() - t_start
    try:
        chunks = trainer.schedule.chunks(iteration)
        for index, (first, stop) in enumerate(chunks):
            state, metrics = trainer.chunk(state, first, stop, key_at(first))
            n, iteration = stop - first, stop
            metrics = distributed.fetch(metrics)  # every process gets every seed's metrics
            first_eval = trainer.split_evaluation(metrics.pop("eval_returns")) if along else None
            for m in members:
                _check_finite(m.take(metrics), m.run, trainer, iteration)
            if not along:
                last_eval = distributed.evaluate(trainer, state, key_at(iteration))
            policies = _evaluated_policies(members, trainer, state)
            # Stop at the first evaluation past the time budget; a later resume=true goes on.
            out_of_time = deadline is not None and time.time() > deadline
            out_of_time = distributed.any_process(out_of_time)  # one decision for every process
            last = index == len(chunks) - 1 or out_of_time
            for m in members:
                record = _record(trainer, m.take(state.agent.steps), m.take(metrics), m.take(last_eval), iteration,
                                 wall(m))
                if along:
                    _log_pending(m, trainer, first_eval, policies)
                    m.progress.pending = record
                else:
                    _log(m, trainer, record, policies)
            if not (along and last):  # along, the last state is saved once its evaluation is in
                _checkpoint(members, trainer, state, iteration, out_of_time)
            if members[0].progress.history:
                bar.set_postfix(ret=f"{members[0].progress.history[-1]['eval_return_mean']:.3g}", refresh=False)
            bar.update(n * trainer.steps_per_iteration)
            if out_of_time:
                print(f"time budget of {lead.time_budget_s:.0f} s reached at iteration {iteration}", file=sys.stderr)
                break
        if along and (members[0].progress.pending is not None or not chunks):
            state, last_eval = trainer.evaluate_along(state, iteration, key_at(iteration))
            last_eval = distributed.fetch(last_eval)
            policies = _evaluated_policies(members, trainer, state)
            for m in members:
                if m.progress.pending is not None:
                    m.progress.pending["wall_clock_s"] = wall(m)  # the run's end: its last evaluation included
                    _log_pending(m, trainer, last_eval, policies)
            if chunks:
                _checkpoint(members, trainer, state, iteration, True)
    finally:
        bar.close()
        for m in members:
            m.logger.close()
    if last_eval is None:  # resumed a finished run: evaluate once more
        last_eval = distributed.evaluate(trainer, state, key_at(iteration))
    return state, iteration, last_eval


def _log(m: _Member, trainer, record: dict, policies: tuple | None = None) -> None:
    """Append an evaluated record; with keep_policies, write the policies it evaluated too."""
    m.progress.history.append(record)
    point = record["env_steps"] if trainer.algo.learner != "bc" else record["iteration"]
    m.logger.log(record, point)
    if m.run.keep_policies and policies is not None and m.logger.active:
        from arc_jax.export import export_member

        actor, mean, std = m.take(policies)
        os.makedirs(os.path.join(m.run.run_dir, POLICIES_DIR), exist_ok=True)
        for i, seed in enumerate(m.run.seeds):
            export_member(policy_file(m.run.run_dir, point, seed), trainer, actor, mean, std, i, m.info, point,
                          iteration=record["iteration"], eval_return=record["eval_returns_per_seed"][i])


def _log_pending(m: _Member, trainer, ev: dict, policies: tuple | None = None) -> None:
    """The pending record, now that the evaluation of its state is in (none pending: the state a run
    starts from, or one whose record is logged already, is not logged again)."""
    if m.progress.pending is not None:
        _log(m, trainer, _evaluated(m.progress.pending, m.take(ev)), policies)
        m.progress.pending = None


def _evaluated_policies(members: list[_Member], trainer, state) -> tuple | None:
    """(actor parameters, obs mean, obs std) of the policy the latest evaluation ran, on the host, every
    member's rows; None unless a member keeps its policies. Along, that is the actor the last chunk
    started with (`TrainState.eval_actor`), else the state's."""
    if not any(m.run.keep_policies for m in members):
        return None
    from arc_jax import distributed

    actor = state.eval_actor if trainer.evaluates_along else state.agent.actor_params
    return distributed.fetch((actor, state.obs_mean, state.obs_std))  # a collective: every process calls it


def _checkpoint(members: list[_Member], trainer, state, iteration: int, out_of_time: bool) -> None:
    """Each member's checkpoint where the policy asks for one (`should_checkpoint`, counting a pending
    record as an evaluation), with the history and the pending record (if any) a resume needs; its
    wall clock is that of the newest record, pending or logged."""
    import jax

    from arc_jax import checkpoint

    host_state = None
    for m in members:
        evaluations = len(m.progress.history) + (m.progress.pending is not None)
        if not should_checkpoint(m.run, evaluations, iteration, trainer.total_iterations, out_of_time):
            continue
        newest = m.progress.pending or m.progress.history[-1]
        meta = {"iteration": iteration, "history": m.progress.history, "wall_clock_s": newest["wall_clock_s"],
                "config_hash": m.info["config_hash"], "pending": m.progress.pending}
        if m.rows is None:  # the whole state (global over several processes: checkpoint.save fetches)
            checkpoint.save(m.run.run_dir, iteration, state, meta)
            continue
        host_state = jax.device_get(state) if host_state is None else host_state
        checkpoint.save(m.run.run_dir, iteration, m.take(host_state), meta)


def summarise(run: RunSpec, trainer, info: dict, history: list[dict], last_eval: dict, iteration: int) -> dict:
    """The results.json of a run."""
    import numpy as np

    wall = history[-1]["wall_clock_s"] if history else 0.0
    env_steps = 0 if trainer.algo.learner == "bc" else iteration * trainer.steps_per_iteration
    return {
        "env": run.env,
        "algo": run.algo,
        "seeds": run.seeds,
        "total_env_steps": int(env_steps),
        **_return_stats(last_eval["returns"], "eval"),
        "eval_episodes_per_seed": int(np.asarray(last_eval["returns"]).shape[1]),
        **_sampled(last_eval),
        "expert_return_mean": info["expert_return_mean"],
        "expert_return_std": info["expert_return_std"],
        "imitated_return_mean": info["imitated_return_mean"],
        "wall_clock_s": wall,
        "env_steps_per_s": env_steps / wall if wall > 0 else None,
        "completed": iteration >= trainer.total_iterations,
        "gradient_steps": int(history[-1]["gradient_steps"]) if history else 0,
        "device": device_description(),
        # this process's XLA compilation: seconds and programs (one training chunk and one
        # initialisation per run, and one evaluation unless it rides along)
        "compile_s": trainer.compile_s,
        "compiled_programs": trainer.programs,
        # "along": each evaluation's episodes stepped with the training envs of the next chunk (eval_along)
        "evaluation": "along" if trainer.evaluates_along else "apart",
        "config_hash": info["config_hash"],
    }


def train(run: RunSpec) -> Finished:
    """Run (or resume, or extend) `run` into `run.run_dir`; writes run.json, metrics.jsonl,
    checkpoints/ and results.json. RunError (nothing written) for impossible settings."""
    return train_group([run])[0]


def train_group(group: list[RunSpec]) -> list[Finished]:
    """Runs whose algorithms share a learner (`arc_jax.algorithms.learner_groups`: they differ only
    in the reward transform) as one vmapped program over (algorithm x seed); each run keeps its own
    directory, checkpoints, metrics and results.json, with the numbers it would have alone (to float
    noise). A group of one is a plain run."""
    return run_group(open_group(group))


def train_groups(groups: list[list[RunSpec]], on_group: Callable | None = None,
                 concurrent: bool = False) -> list[list[Finished] | None]:
    """Several groups (each as `train_group`) in one process. Every group is opened (its settings and
    directories checked, its state built) before any compiles; then all of them compile at once, in
    threads (`Trainer.compile`), and train in turn, or with `concurrent` all at once, one thread each,
    so that one group's launches can fill the device while another's wait on the host. A run's wall
    clock counts the compilation's (shared) wall clock and its own group's training.

    A `time_budget_s` (the first run's) is the whole call's, from its start: a group stops at its first
    evaluation past it, and a group not started by then is left (None in the list) for a later call
    to resume. on_group(opened group, its Finished list, its seconds of training): after each group,
    one call at a time."""
    from concurrent.futures import ThreadPoolExecutor
    from threading import Lock

    t_call = time.time()
    budget = groups[0][0].time_budget_s if groups else None
    deadline = None if budget is None else t_call + budget
    checked = [check_group(g) for g in groups]  # every group's settings before any directory is written
    opened = [open_group(g, built) for g, built in zip(groups, checked, strict=True)]
    t = time.time()
    compile_together([(g.trainer, g.state) for g in opened])
    compile_wall, reporting = time.time() - t, Lock()

    def one(g: OpenGroup) -> list[Finished] | None:
        if deadline is not None and time.time() > deadline:
            print(f"time budget of {budget:.0f} s reached: {'+'.join(r.algo for r in g.runs)} not started "
                  f"(run the same command again to go on)", file=sys.stderr)
            return None
        t = time.time()
        finished = run_group(g, started=t - compile_wall, deadline=deadline)
        if on_group is not None:
            with reporting:  # the callers' figures and lists are not thread-safe
                on_group(g, finished, time.time() - t)
        return finished

    if not concurrent:
        return [one(g) for g in opened]
    with ThreadPoolExecutor(max_workers=max(len(opened), 1)) as pool:
        return list(pool.map(one, opened))


def compile_together(trainers: list[tuple[Any, Any]]) -> None:
    """`Trainer.compile(state)` of every (trainer, state) at once, one thread each."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=max(len(trainers), 1)) as pool:
        list(pool.map(lambda ts: ts[0].compile(ts[1]), trainers))


@dataclass
class OpenGroup:
    """A group's runs opened (`open_group`): the trainer, the stacked state and the members."""

    runs: list[RunSpec]
    built: list  # prepare()'s (spec, demos, trainer, info) per run
    trainer: Any  # Trainer
    members: list[_Member]
    state: Any  # TrainState


def check_group(group: list[RunSpec]) -> list:
    """prepare() of every run (RunError for impossible settings), and that they share a learner."""
    from arc_jax.algorithms import learner_groups

    built = [prepare(run) for run in group]
    if learner_groups([run.config for run in group]) != [list(range(len(group)))]:
        raise RunError(f"{[run.algo for run in group]} do not share a learner: run them apart")
    return built


def group_trainer(group: list[RunSpec], built: list) -> tuple[Any, list[str | None]]:
    """The group's trainer (a run's own, alone) and each run's reward transform (None alone)."""
    from arc_jax.loop import Trainer

    if len(group) == 1:
        return built[0][2], [None]
    spec, demos, _, _ = built[0]
    transforms = [t.transform for _, _, t, _ in built]
    return Trainer(spec, group[0].config, demos, transforms=transforms), transforms


def open_group(group: list[RunSpec], built: list | None = None) -> OpenGroup:
    """Check the group (unless `built`, `check_group`'s, is given) and create (or reopen) its runs'
    directories; the state stacked over members."""
    import jax
    import jax.numpy as jnp

    from arc_jax.sharding import place_on_devices

    built = check_group(group) if built is None else built
    trainer, transforms = group_trainer(group, built)
    members, states, row = [], [], 0
    for run, (_, _, _, info), transform in zip(group, built, transforms, strict=True):
        state, progress = open_run(run, info, trainer, transform)
        if transform is not None:  # this group's order decides the member's transform, not a checkpoint's
            state = state.replace(reward_id=jnp.full_like(state.reward_id, trainer.transforms.index(transform)))
        rows = None if len(group) == 1 else slice(row, row + len(run.seeds))
        members.append(_Member(run, info, rows, progress))
        states.append(state)
        row += len(run.seeds)
    stops = {m.run.algo: m.progress.iteration for m in members}
    if len(set(stops.values())) > 1:
        raise RunError(f"the runs of this group stopped at different iterations {stops}: resume each with "
                       f"`python -m experiments.run run_dir=... resume=true`, then the group again")
    state = states[0] if len(states) == 1 else jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *states)
    return OpenGroup(list(group), built, trainer, members, place_on_devices(state, group[0].devices))


def run_group(g: OpenGroup, started: float | None = None, deadline: float | None = None) -> list[Finished]:
    """Train an opened group to the end of its schedule (or time budget) and write each run's
    results.json. started, deadline: `_loop`'s."""
    from arc_jax import checkpoint, distributed

    state, iteration, last_eval = _loop(g.members, g.trainer, g.state, started, deadline)
    g.state = None  # donated to the first chunk
    out = []
    for m, (spec, demos, _, info) in zip(g.members, g.built, strict=True):
        evaluation = m.take(last_eval)
        results = summarise(m.run, g.trainer, info, m.progress.history, evaluation, iteration)
        if distributed.is_writer():
            checkpoint.write_json_atomic(os.path.join(m.run.run_dir, RESULTS_FILE), results)
        out.append(Finished(results=results, history=m.progress.history, last_eval=evaluation, info=info,
                            spec=spec, demos=demos))
    return out
