"""The main entry: train one algorithm on one env for several vmapped seeds, evaluate, write results.

    python -m experiments.run env=ant algo=arc_gail [seeds=N] [total_steps=N] [run_dir=PATH] [key=value ...]
    python -m experiments.run run_dir=PATH resume=true [total_steps=N]   # go on, or extend to N env steps
    python -m experiments.run                      # the quick default: fetch_reach, arc_gail, small budget

Settings are composed with Hydra from `experiments/conf/`: `env/<name>.yaml` (schedule, per-env
overrides by algorithm family), `algo/<name>.yaml` (learning rates, alpha, reward scale, critic
steps), `profile/` (budget presets) and the command line. Any `TrainConfig` field may be given at
the top level (`alpha=0.5`); it wins over the files. Bad input exits non-zero with one line that
names the problem and the valid choices, before anything is written to `run_dir`.

With `resume=true` the run comes from `run_dir/run.json`: env, algo, seeds and every setting. What
the command line gives must agree with it, except `total_steps`, which may grow (the run is
extended). The run directory itself is written by `arc_jax.runs`: run.json, metrics.jsonl, tb/
(TensorBoard), checkpoints/, results.json; this command adds curves.png, actions.png (Fetch tasks)
and table.md.

`distributed=true` (with `coordinator=`, `num_processes=`, `process_id=` outside a cluster JAX
detects) makes this process one of a multi-process job (`arc_jax.distributed`, docs/SCALING.md):
those settings are taken out of the arguments and the job joined before anything else.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time

import yaml

from arc_jax import distributed, runs
from arc_jax.runs import NotFiniteError, RunSpec
from experiments.args import UsageError, coerce, parse_value
from experiments.report import plot_run, results_table

__all__ = ["EXIT_BAD_INPUT", "EXIT_NOT_FINITE", "NotFiniteError", "RunSpec", "UsageError", "compose", "main", "train",
           "train_group", "write_figures"]

CONF_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "conf")
HYDRA_KEYS = (
    "seeds", "run_dir", "resume", "demo", "backend", "physics", "devices", "checkpoint_every", "progress",
    "tensorboard", "eval_seed", "time_budget_s", "keep_policies", "env", "algo", "profile",
)
QUICK_DEFAULT = ["profile=quick"]
# physics=: "env" (the env file's `physics:` block of MJX solver options) or "brax" (Brax's own)
PHYSICS_PRESETS = ("env", "brax")
EXIT_BAD_INPUT, EXIT_NOT_FINITE = 2, 3
device_description = runs.device_description


# -- composing the configuration ------------------------------------------------------------------
def _split(argv: list[str], defaults: dict) -> tuple[list[str], dict, dict]:
    """The arguments as Hydra overrides, TrainConfig settings, and {key: value} of every one."""
    from arc_jax.algorithms import ALGORITHMS
    from envs.registry import KNOWN_ENVS

    hydra_overrides, settings, given = [], {}, {}
    for arg in argv:
        if "=" not in arg:
            raise UsageError(f"arguments are key=value pairs, got '{arg}' (e.g. env=hopper algo=arc_gail seeds=5)")
        key, value = arg.split("=", 1)
        key = key.lstrip("+")
        given[key] = value
        if key in defaults and key != "algo":
            settings[key] = parse_value(value)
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
    return hydra_overrides, settings, given


def _hydra(overrides: list[str]) -> dict:
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf import OmegaConf

    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
            cfg = hydra_compose(config_name="config", overrides=overrides)
    except HydraException as e:
        raise UsageError(str(e).splitlines()[0]) from e
    return OmegaConf.to_container(cfg, resolve=True)


def _config(raw: dict, settings: dict, defaults: dict):
    """TrainConfig from the composed files and the command line, every setting checked."""
    from arc_jax.algorithms import get_algorithm
    from arc_jax.config import ConfigError, TrainConfig

    env_file, algo_file = dict(raw["env"]), dict(raw["algo"])
    env_name, algo_name = env_file.pop("name"), algo_file.pop("name")
    family = get_algorithm(algo_name).family  # the algorithm table's, the one source
    env_file.pop("family", None)
    env_file.pop("backend", None)
    env_file.pop("physics", None)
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
            merged[key] = coerce(key, value, defaults[key])
    try:
        config = TrainConfig.from_dict({"algo": algo_name, **merged})
        config.validate()
    except (TypeError, ValueError, ConfigError) as e:
        raise UsageError(str(e)) from e
    return config


def _explicit(given: dict, defaults: dict) -> set[str]:
    """The settings the command line names: its keys, `env.X=`/`algo.X=` edits, and a profile's keys."""
    out = set()
    for key, value in given.items():
        out.add(key.split(".")[-1] if key.split(".")[0] in ("env", "algo") else key)
        if key == "profile":
            path = os.path.join(CONF_DIR, "profile", f"{value}.yaml")
            if os.path.exists(path):
                with open(path) as f:
                    out |= set(yaml.safe_load(f) or {})
    return out


def compose(argv: list[str]) -> RunSpec:
    """Hydra composition + TrainConfig resolution. Raises UsageError with one clear line.

    With `resume=true run_dir=DIR` the run comes from DIR's run.json (`arc_jax.runs.resume_spec`).
    """
    from arc_jax.config import TrainConfig

    defaults = {f.name: f.default for f in dataclasses.fields(TrainConfig)}
    hydra_overrides, settings, given = _split(argv, defaults)
    resume = coerce("resume", parse_value(given.get("resume", "false")), False)
    stored = None
    if resume:
        if "run_dir" not in given:
            raise UsageError("resume=true needs run_dir=PATH, the run to continue")
        if os.path.exists(os.path.join(given["run_dir"], runs.RUN_FILE)):
            stored = runs.read_run_info(given["run_dir"])
            # The env and algo files are composed for the stored run, so that a setting given on
            # the command line is checked, and typed, against the right files.
            hydra_overrides += [f"{k}={stored[k]}" for k in ("env", "algo") if k not in given]
    raw = _hydra(hydra_overrides)
    config = _config(raw, settings, defaults)
    seeds_value = raw["seeds"]
    seeds = list(range(seeds_value)) if isinstance(seeds_value, int) else [int(s) for s in seeds_value]
    if not seeds:
        raise UsageError("seeds must be a positive count or a list of seeds")
    env_name, algo_name = raw["env"]["name"], raw["algo"]["name"]
    backend = raw.get("backend") or raw["env"].get("backend")
    preset = raw.get("physics") or "env"
    if preset not in PHYSICS_PRESETS:
        raise UsageError(f"unknown physics '{preset}'; valid: env (the env file's solver options), brax (Brax's own)")
    # The env file's `physics:` block is MJX solver options: other backends have none.
    physics = None if backend != "mjx" else (raw["env"].get("physics") or "brax") if preset == "env" else "brax"
    run_dir = raw.get("run_dir") or os.path.join("runs", f"{env_name}-{algo_name}-{time.strftime('%Y%m%d-%H%M%S')}")
    run = RunSpec(
        env=env_name,
        algo=algo_name,
        seeds=seeds,
        config=config,
        run_dir=run_dir,
        resume=resume,
        demo=raw.get("demo"),
        backend=backend,
        physics=physics,
        devices=raw.get("devices", 1),
        checkpoint_every=int(raw["checkpoint_every"]),
        progress=bool(raw["progress"]),
        tensorboard=bool(raw["tensorboard"]),
        eval_seed=int(raw["eval_seed"]),
        time_budget_s=None if raw.get("time_budget_s") is None else float(raw["time_budget_s"]),
        keep_policies=coerce("keep_policies", raw.get("keep_policies", False), False),
    )
    if stored is None:
        return run
    return runs.resume_spec(run, _explicit(given, defaults))


# -- running ---------------------------------------------------------------------------------------
def train(run: RunSpec) -> dict:
    """Run (or resume) `run` (arc_jax.runs.train), then the figures and table.md; returns the results."""
    return train_group([run])[0]


def train_group(group: list[RunSpec]) -> list[dict]:
    """Runs that share a learner as one vmapped program (arc_jax.runs.train_group), then each run's
    figures and table.md; returns each run's results."""
    finished = runs.train_group(group)
    for run, f in zip(group, finished, strict=True):
        write_figures(run, f)
    # Process 0 plots after the last collective; the others wait here, not at JAX's shutdown barrier,
    # whose timeout (heartbeat_timeout_s) the plotting can outlast on a busy host.
    distributed.barrier("figures-written")
    return [f.results for f in finished]


def write_figures(run: RunSpec, finished: runs.Finished) -> None:
    """A finished run's figures and table.md in its directory (several processes: process 0's)."""
    if not distributed.is_writer():
        return
    plot_run(run.run_dir, run.env, run.algo, finished.spec.family, finished.history, finished.last_eval,
             finished.info["expert_return_mean"], finished.demos)
    with open(os.path.join(run.run_dir, "table.md"), "w") as f:
        f.write(results_table([finished.results]) + "\n")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        print("no arguments: the quick default (fetch_reach, arc_gail, 3000 env steps, 2 seeds); "
              "see experiments/conf/ and the README for the paper's settings", file=sys.stderr)
        argv = list(QUICK_DEFAULT)
    try:
        argv = distributed.join_from_argv(argv)  # distributed=true ...: join the job before anything else
        run = compose(argv)
        results = train(run)
    except (UsageError, distributed.SettingError) as e:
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
