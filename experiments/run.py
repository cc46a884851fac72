"""The main entry: train one algorithm on one env for several vmapped seeds, evaluate, write results.

    python -m experiments.run env=ant algo=arc_gail [seeds=N] [total_steps=N] [run_dir=PATH] [key=value ...]
    python -m experiments.run                      # the quick default: fetch_reach, arc_gail, small budget

Settings are composed with Hydra from `experiments/conf/`: `env/<name>.yaml` (schedule, per-env
overrides by algorithm family), `algo/<name>.yaml` (learning rates, alpha, reward scale, critic
steps), `profile/` (budget presets) and the command line. Any `TrainConfig` field may be given at
the top level (`alpha=0.5`); it wins over the files. Bad input exits non-zero with one line that
names the problem and the valid choices, before anything is written to `run_dir`.

The Mujoco tasks step with the MJX solver options of their env file (`physics:` in
`env/<name>.yaml`: solver, iterations, ls_iterations; `env.physics.ls_iterations=N` edits one);
`physics=brax` gives Brax's own. run.json records the options a run stepped with.

run_dir gets: run.json (the resolved config), metrics.jsonl, tb/ (TensorBoard), checkpoints/,
curves.png, actions.png (Fetch tasks), results.json, table.md.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from arc_jax.runs import METRICS_FILE, RESULTS_FILE, RUN_FILE
from experiments.report import results_table

CONF_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "conf")
HYDRA_KEYS = (
    "seeds", "run_dir", "resume", "demo", "backend", "physics", "devices", "checkpoint_every", "progress",
    "tensorboard", "eval_seed", "time_budget_s", "env", "algo", "profile",
)
QUICK_DEFAULT = ["profile=quick"]
# physics=: "env" (the env file's `physics:` block of MJX solver options) or "brax" (Brax's own)
PHYSICS_PRESETS = ("env", "brax")
EXIT_BAD_INPUT, EXIT_NOT_FINITE = 2, 3


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit code 2."""


class NotFiniteError(Exception):
    """A NaN or inf in the losses or parameters: exit code 3, the last good checkpoint kept."""


# -- composing the configuration ------------------------------------------------------------------
def _parse_value(text: str):
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def _coerce(name: str, value, default):
    """Check a setting's type against TrainConfig's default; ints are accepted for floats."""
    if value is None:
        return None
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise UsageError(f"setting '{name}' must be true or false, got {value!r}")
        return value
    if isinstance(default, int) and not isinstance(default, bool):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not isinstance(value, int) or isinstance(value, bool):
            raise UsageError(f"setting '{name}' must be an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise UsageError(f"setting '{name}' must be a number, got {value!r}")
        return float(value)
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, int) for v in value):
            raise UsageError(f"setting '{name}' must be a list of integers like [256,256], got {value!r}")
        return tuple(value)
    if isinstance(default, str) and not isinstance(value, str):
        raise UsageError(f"setting '{name}' must be a string, got {value!r}")
    return value


@dataclass
class RunSpec:
    """Everything a run needs, resolved and checked."""

    env: str
    algo: str
    seeds: list[int]
    config: object  # TrainConfig
    run_dir: str
    resume: bool
    demo: str | None
    backend: str | None
    devices: object
    checkpoint_every: int
    progress: bool
    tensorboard: bool
    eval_seed: int
    time_budget_s: float | None = None
    # MJX solver options of a Mujoco task (envs.brax_tasks), None: Brax's own; and where they came from
    physics: dict | None = None
    physics_preset: str = "env"


def compose(argv: list[str]) -> RunSpec:
    """Hydra composition + TrainConfig resolution. Raises UsageError with one clear line."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf import OmegaConf

    from arc_jax.algorithms import ALGORITHMS
    from arc_jax.config import TrainConfig
    from envs.registry import KNOWN_ENVS

    defaults = {f.name: f.default for f in dataclasses.fields(TrainConfig)}
    hydra_overrides, settings = [], {}
    for arg in argv:
        if "=" not in arg:
            raise UsageError(f"arguments are key=value pairs, got '{arg}' (e.g. env=hopper algo=arc_gail seeds=5)")
        key, value = arg.split("=", 1)
        key = key.lstrip("+")
        if key in defaults and key != "algo":
            settings[key] = _parse_value(value)
        elif key == "env" and value not in KNOWN_ENVS:
            raise UsageError(f"unknown env '{value}'; known envs: {', '.join(KNOWN_ENVS)}")
        elif key == "algo" and value not in ALGORITHMS:
            raise UsageError(f"unknown algo '{value}'; known algos: {', '.join(ALGORITHMS)}")
        elif key.split(".")[0] in HYDRA_KEYS:
            hydra_overrides.append(arg)
        else:
            raise UsageError(
                f"unknown setting '{key}'; valid settings: {', '.join(sorted(set(defaults) - {'algo'}))}, "
                f"and {', '.join(HYDRA_KEYS)}"
            )

    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
            cfg = hydra_compose(config_name="config", overrides=hydra_overrides)
    except HydraException as e:
        raise UsageError(str(e).splitlines()[0]) from e
    raw = OmegaConf.to_container(cfg, resolve=True)
    env_file, algo_file = dict(raw["env"]), dict(raw["algo"])
    env_name, algo_name = env_file.pop("name"), algo_file.pop("name")
    family = algo_file.pop("family")
    env_file.pop("family", None)
    env_backend = env_file.pop("backend", None)
    backend = raw.get("backend") or env_backend
    env_physics = env_file.pop("physics", None)
    physics_preset = raw.get("physics") or "env"
    if physics_preset not in PHYSICS_PRESETS:
        raise UsageError(
            f"unknown physics '{physics_preset}'; valid: env (the env file's solver settings), brax (Brax's own)"
        )
    # The env file's block is MJX solver options: other backends and physics=brax keep Brax's own.
    physics = env_physics if physics_preset == "env" and backend == "mjx" else None
    family_overrides = (env_file.pop("family_overrides", None) or {}).get(family, {})

    # Precedence: TrainConfig defaults < env file < algo file < env's per-family overrides
    #             < top-level settings (profile, then the command line).
    top = {k: raw[k] for k in raw if k in defaults and k != "algo"}
    merged = {}
    for source, layer in (
        (f"env/{env_name}.yaml", env_file),
        (f"algo/{algo_name}.yaml", algo_file),
        (f"env/{env_name}.yaml family_overrides.{family}", family_overrides),
        ("the profile", top),
        ("the command line", settings),
    ):
        for key, value in layer.items():
            if key not in defaults:
                raise UsageError(f"unknown setting '{key}' in {source}; valid settings: {', '.join(sorted(defaults))}")
            merged[key] = _coerce(key, value, defaults[key] if defaults[key] is not None else value)
    try:
        config = TrainConfig.from_dict({"algo": algo_name, **merged})
    except (TypeError, ValueError) as e:
        raise UsageError(str(e)) from e

    seeds_value = raw["seeds"]
    seeds = list(range(seeds_value)) if isinstance(seeds_value, int) else [int(s) for s in seeds_value]
    if not seeds:
        raise UsageError("seeds must be a positive count or a list of seeds")
    run_dir = raw.get("run_dir") or os.path.join("runs", f"{env_name}-{algo_name}-{time.strftime('%Y%m%d-%H%M%S')}")
    return RunSpec(
        env=env_name,
        algo=algo_name,
        seeds=seeds,
        config=config,
        run_dir=run_dir,
        resume=bool(raw["resume"]),
        demo=raw.get("demo"),
        backend=backend,
        devices=raw.get("devices", 1),
        checkpoint_every=int(raw["checkpoint_every"]),
        progress=bool(raw["progress"]),
        tensorboard=bool(raw["tensorboard"]),
        eval_seed=int(raw["eval_seed"]),
        time_budget_s=None if raw.get("time_budget_s") is None else float(raw["time_budget_s"]),
        physics=physics,
        physics_preset=physics_preset,
    )


# -- building the run (all checks before anything is written) --------------------------------------
def prepare(run: RunSpec):
    """Env, demos, trainer and run.json contents; raises UsageError for any impossible combination."""
    from arc_jax.algorithms import get_algorithm
    from arc_jax.demos import DemoError, load_demos
    from arc_jax.loop import ConfigError, Trainer
    from envs.registry import make_env

    try:
        spec = make_env(run.env, backend=run.backend, episode_length=run.config.episode_length, physics=run.physics)
    except ValueError as e:
        raise UsageError(str(e)) from e
    algo = get_algorithm(run.algo)
    demo_path, demos = None, None
    if algo.imitation or run.demo:
        demo_path = os.path.abspath(run.demo or spec.demo_path)
        if not os.path.exists(demo_path):
            raise UsageError(
                f"demo file not found: {demo_path} (make it with `python -m experiments.expert env={run.env}` "
                f"or pass demo=PATH)"
            )
        try:
            demos = load_demos(demo_path, spec.obs_size, spec.action_size, env=spec.name)
            if algo.imitation:
                demos.transitions(run.config.expert_episodes)
        except DemoError as e:
            raise UsageError(str(e)) from e
    try:
        trainer = Trainer(spec, run.config, demos if algo.imitation else None)
    except (ConfigError, ValueError) as e:
        raise UsageError(str(e)) from e
    info = {
        "env": run.env,
        "algo": run.algo,
        "seeds": run.seeds,
        "backend": run.backend,
        # the solver options the env steps with (Mujoco tasks on MJX; None elsewhere)
        "physics": None if spec.info.get("physics") is None else {"preset": run.physics_preset, **spec.info["physics"]},
        "demo": demo_path if algo.imitation else None,
        "config": run.config.to_dict(),
        "config_hash": run.config.hash(),
        "expert_return_mean": None if demos is None else float(np.mean(demos.returns)),
        "expert_return_std": None if demos is None else float(np.std(demos.returns)),
        # The file's mean above; this one is of the first `expert_episodes`, the ones imitated.
        "imitated_return_mean": (
            float(np.mean(demos.returns[: run.config.expert_episodes])) if demos is not None and algo.imitation
            else None
        ),
    }
    return spec, demos, trainer, info


def device_description() -> str:
    import jax

    d = jax.devices()[0]
    kind = getattr(d, "device_kind", d.platform)
    return f"{len(jax.devices())}x {kind} ({d.platform}), jax {jax.__version__}"


def _check_same_physics(run: RunSpec, stored: dict, info: dict) -> None:
    """A resumed run keeps its physics. A run.json without `physics` is of a run that stepped with
    Brax's own solver options (they were the only ones before the setting existed)."""
    from envs.brax_tasks import PHYSICS_KEYS, brax_physics

    def options(physics):
        return None if physics is None else {k: physics[k] for k in PHYSICS_KEYS}

    given = options(info["physics"])
    if "physics" in stored:
        before = options(stored["physics"])
    else:
        before = brax_physics(run.env) if given is not None else None
    if before != given:
        hint = " (pass physics=brax)" if before is not None and before == brax_physics(run.env) else ""
        raise UsageError(f"cannot resume {run.run_dir}: it ran with physics {before}, this run's is {given}{hint}")


# -- the host loop ---------------------------------------------------------------------------------
def train(run: RunSpec) -> dict:
    """Run (or resume) the training of `run`; returns the results dict written to results.json."""
    import jax

    from arc_jax import checkpoint
    from arc_jax.sharding import place_on_devices

    spec, demos, trainer, info = prepare(run)
    run_path = os.path.join(run.run_dir, RUN_FILE)
    start_iteration, history, wall_before = 0, [], 0.0
    state = trainer.init(run.seeds)
    if run.resume:
        if not os.path.exists(run_path):
            raise UsageError(f"resume=true but {run.run_dir} holds no run to resume (no {RUN_FILE})")
        with open(run_path) as f:
            stored = json.load(f)
        if stored["config_hash"] != info["config_hash"] or stored["seeds"] != info["seeds"]:
            diff = {k: (stored["config"].get(k), v) for k, v in info["config"].items() if stored["config"].get(k) != v}
            raise UsageError(
                f"cannot resume {run.run_dir}: its config differs from this one "
                f"(setting: (stored, given) = {diff or {'seeds': (stored['seeds'], info['seeds'])}})"
            )
        _check_same_physics(run, stored, info)
        if checkpoint.latest_step(run.run_dir) is not None:
            state, meta = checkpoint.restore(run.run_dir, state)
            start_iteration, history, wall_before = meta["iteration"], meta["history"], meta["wall_clock_s"]
        # The metrics file restarts from the checkpoint's history: evaluations logged after the last
        # checkpoint by the killed process are redone, not duplicated.
        with open(os.path.join(run.run_dir, METRICS_FILE), "w") as f:
            f.writelines(json.dumps(record) + "\n" for record in history)
    else:
        if os.path.exists(run_path):
            raise UsageError(f"{run.run_dir} already holds a run; pass resume=true to continue it or another run_dir")
        os.makedirs(run.run_dir, exist_ok=True)
        checkpoint.write_json_atomic(run_path, info)
        with open(os.path.join(run.run_dir, METRICS_FILE), "w"):
            pass
    state = place_on_devices(state, run.devices)

    writer = None
    if run.tensorboard:
        from tensorboardX import SummaryWriter

        writer = SummaryWriter(os.path.join(run.run_dir, "tb"))
    progress = _progress(run, trainer, start_iteration)
    eval_key = jax.random.PRNGKey(run.eval_seed)
    iteration, evaluations = start_iteration, len(history)
    t_start = time.time()
    last_eval = None
    try:
        for first, stop in trainer.schedule.chunks(start_iteration):
            state, metrics = trainer.chunk(state, first, stop)
            n, iteration = stop - first, stop
            metrics = jax.device_get(metrics)
            _check_finite(metrics, run, trainer, iteration)
            ev = trainer.evaluate(state, jax.random.fold_in(eval_key, iteration))
            last_eval = ev
            per_seed = np.asarray(ev["returns"]).mean(axis=1)
            env_steps = iteration * trainer.steps_per_iteration
            wall = wall_before + time.time() - t_start
            record = {
                "iteration": iteration,
                "env_steps": int(env_steps) if trainer.algo.learner != "bc" else 0,
                "gradient_steps": int(np.asarray(state.agent.steps)[0]),
                "eval_return_mean": float(per_seed.mean()),
                "eval_return_std": float(per_seed.std()),
                "eval_returns_per_seed": per_seed.tolist(),
                "wall_clock_s": wall,
                **{k: float(np.mean(v)) for k, v in metrics.items() if k != "finite"},
            }
            history.append(record)
            evaluations += 1
            _log(run, writer, record, trainer.steps_per_iteration * iteration)
            # Stop at the first evaluation past the time budget; a later resume=true goes on.
            out_of_time = run.time_budget_s is not None and time.time() - t_start > run.time_budget_s
            if evaluations % run.checkpoint_every == 0 or iteration == trainer.total_iterations or out_of_time:
                checkpoint.save(
                    run.run_dir, iteration, jax.device_get(state),
                    {"iteration": iteration, "history": history, "wall_clock_s": wall,
                     "config_hash": info["config_hash"]},
                )
            progress.set_postfix(ret=f"{record['eval_return_mean']:.3g}", refresh=False)
            progress.update(n * trainer.steps_per_iteration)
            if out_of_time:
                print(f"time budget of {run.time_budget_s:.0f} s reached at iteration {iteration}", file=sys.stderr)
                break
    finally:
        progress.close()
        if writer is not None:
            writer.close()

    if last_eval is None:  # resumed a finished run: evaluate once more
        last_eval = trainer.evaluate(state, jax.random.fold_in(eval_key, iteration))
    results = _results(run, trainer, info, history, last_eval, iteration)
    checkpoint.write_json_atomic(os.path.join(run.run_dir, RESULTS_FILE), results)
    _plots(run, spec, demos, history, last_eval, info)
    table = results_table([results])
    with open(os.path.join(run.run_dir, "table.md"), "w") as f:
        f.write(table + "\n")
    return results


def _check_finite(metrics: dict, run: RunSpec, trainer, iteration: int) -> None:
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


def _progress(run: RunSpec, trainer, start_iteration: int):
    from tqdm import tqdm

    unit = "grad step" if trainer.algo.learner == "bc" else "env step"
    total = trainer.total_iterations * trainer.steps_per_iteration
    return tqdm(
        total=total,
        initial=start_iteration * trainer.steps_per_iteration,
        unit=unit,
        unit_scale=True,
        desc=f"{run.env} {run.algo} x{len(run.seeds)}",
        disable=not run.progress,
        dynamic_ncols=True,
    )


def _log(run: RunSpec, writer, record: dict, step: int) -> None:
    with open(os.path.join(run.run_dir, METRICS_FILE), "a") as f:
        f.write(json.dumps(record) + "\n")
    if writer is not None:
        for k, v in record.items():
            if isinstance(v, float):
                writer.add_scalar(k, v, step)


def _results(run: RunSpec, trainer, info: dict, history: list[dict], last_eval, iteration: int) -> dict:
    per_seed = np.asarray(last_eval["returns"]).mean(axis=1)
    wall = history[-1]["wall_clock_s"] if history else 0.0
    env_steps = 0 if trainer.algo.learner == "bc" else iteration * trainer.steps_per_iteration
    return {
        "env": run.env,
        "algo": run.algo,
        "seeds": run.seeds,
        "total_env_steps": int(env_steps),
        "eval_return_mean": float(per_seed.mean()),
        "eval_return_std": float(per_seed.std()),
        "eval_returns_per_seed": per_seed.tolist(),
        "eval_episodes_per_seed": int(np.asarray(last_eval["returns"]).shape[1]),
        "expert_return_mean": info["expert_return_mean"],
        "expert_return_std": info["expert_return_std"],
        "imitated_return_mean": info["imitated_return_mean"],
        "wall_clock_s": wall,
        "env_steps_per_s": env_steps / wall if wall > 0 else None,
        "completed": iteration >= trainer.total_iterations,
        "gradient_steps": int(history[-1]["gradient_steps"]) if history else 0,
        "device": device_description(),
        # this process's XLA compilation: seconds and programs (one training chunk, one evaluation
        # and one initialisation per run)
        "compile_s": trainer.compile_s,
        "compiled_programs": trainer.programs,
        "config_hash": info["config_hash"],
    }


def _plots(run: RunSpec, spec, demos, history: list[dict], last_eval, info: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x_key = "gradient_steps" if run.algo == "bc" else "env_steps"
    xs = np.array([h[x_key] for h in history])
    ys = np.array([h["eval_returns_per_seed"] for h in history])
    fig, ax = plt.subplots(figsize=(6, 4))
    if len(xs):
        mean, std = ys.mean(axis=1), ys.std(axis=1)
        ax.plot(xs, mean, label=f"{run.algo} (mean of {ys.shape[1]} seeds)")
        ax.fill_between(xs, mean - std, mean + std, alpha=0.25, label="± std over seeds")
    if info["expert_return_mean"] is not None:
        ax.axhline(info["expert_return_mean"], color="k", linestyle="--", label="expert")
    ax.set_xlabel(x_key.replace("_", " "))
    ax.set_ylabel("true return (deterministic policy)")
    ax.set_title(f"{run.env}: {run.algo}")
    ax.legend()
    fig.tight_layout()
    fig.savefig(os.path.join(run.run_dir, "curves.png"), dpi=120)
    plt.close(fig)

    if spec.family == "fetch":
        actions = np.abs(np.asarray(last_eval["actions"])[0])  # seed 0, episode 0: [T, a]
        expert = np.abs(demos.actions[0][: demos.lengths[0]]) if demos is not None else None
        fig, axes = plt.subplots(1, actions.shape[1], figsize=(5 * actions.shape[1], 3.5), squeeze=False)
        for d, ax in enumerate(axes[0]):
            ax.plot(np.arange(len(actions)), actions[:, d], marker="o", label=run.algo)
            if expert is not None:
                ax.plot(np.arange(len(expert)), expert[:, d], marker="s", linestyle="--", label="expert")
            ax.set_xlabel("time step")
            ax.set_ylabel(f"|action[{d}]|")
            ax.set_ylim(0, 1.05)
            ax.legend()
        fig.suptitle(f"{run.env}: action magnitude over one episode")
        fig.tight_layout()
        fig.savefig(os.path.join(run.run_dir, "actions.png"), dpi=120)
        plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        print("no arguments: the quick default (fetch_reach, arc_gail, 3000 env steps, 2 seeds); "
              "see experiments/conf/ and the README for the paper's settings", file=sys.stderr)
        argv = list(QUICK_DEFAULT)
    try:
        run = compose(argv)
        results = train(run)
    except UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except NotFiniteError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_NOT_FINITE
    print()
    print(results_table([results]))
    print(f"\nwall clock {results['wall_clock_s']:.1f} s on {results['device']}; results in {run.run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
