"""MJX solver settings of the Mujoco tasks: what each costs, and whether the shipped experts notice.

    python -m benchmarks.physics --out benchmarks/results/physics_cpu.json
    python -m benchmarks.physics --envs hopper walker2d --settings brax env --num-envs 16 64 --out x.json
    python -m benchmarks.physics --skip-fidelity --num-envs 128 1024 --out physics_gpu.json     # speed only
    python -m benchmarks.physics --table benchmarks/results/physics_cpu.json                    # its markdown table

Settings (`--settings`, per task):
- `brax`: Brax 0.14.2's own (hopper, walker2d, halfcheetah: the xml's Newton, 4 iterations, MuJoCo's
  50 line-search iterations; ant: Brax's MJX ant, Newton, 1 iteration, 4 line-search iterations);
- `ls4`: the line search capped at 4, the iterations kept;
- `newton1`: Newton, 1 iteration, 4 line-search iterations (what Brax's MJX ant sets);
- `newton4_ls4`: Newton, 4 iterations, 4 line-search iterations (`ls4` on all but ant);
- `newton2_ls4`: Newton, 2 iterations, 4 line-search iterations;
- `env`: the env file's `physics:` (experiments/conf/env/<name>.yaml), the experiments' default;
- `gym_floor`: the env file's, with every body geom touching the floor (`floor_geoms`), as in Gym's
  xmls (Brax's let a few: the ant's four feet, hopper's foot).
A setting whose solver options equal an earlier one's for that task is not measured again: its
entry names the setting it equals.

Measured per task and setting:
- fidelity (unless `--skip-fidelity`): the shipped expert (envs/experts/<name>.npz, its deterministic
  actor, the numpy bridge's file and formula evaluated in JAX) over `--episodes` episodes from the same
  starts (reset keys from `--seed`), up to 1000 steps: return mean and std, the fraction of episodes
  that reach 1000 steps, and, against the first setting measured (`brax` by default), the max abs
  difference of the observations over the first `--compare-steps` steps (steps where both are alive);
- speed (unless `--skip-speed`): acting only, zero actions, a jitted scan of `--scan` steps of the
  vmapped env over each of `--num-envs`, median of `--repeats` timed calls after a compiled one, in ms
  per vectorised step; a task's programs are all compiled first and their timed calls interleaved.
The JSON is written after each (task, setting)'s fidelity and each task's speed, so a command cut
short keeps what it measured.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from arc_jax.bridge.mujoco_sim import body_geoms
from arc_jax.export import jax_policy
from envs.brax_tasks import make_brax_env, physics_of
from envs.registry import BRAX_TASKS
from experiments.fall_probe import episode_ends
from experiments.replay_mujoco import env_physics

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXPERT_DIR = os.path.join(ROOT, "envs", "experts")
FIXED = {
    "brax": None,
    "ls4": {"ls_iterations": 4},
    "newton1": {"solver": "newton", "iterations": 1, "ls_iterations": 4},
    "newton4_ls4": {"solver": "newton", "iterations": 4, "ls_iterations": 4},
    "newton2_ls4": {"solver": "newton", "iterations": 2, "ls_iterations": 4},
}
DESCRIBED = {"env": "the env file's physics", "gym_floor": "the env file's, every body geom on the floor"}
SETTINGS = (*FIXED, *DESCRIBED)


def setting_physics(name: str, setting: str) -> dict | None:
    if setting == "gym_floor":  # the env file's, with every body geom on the floor (as Gym's xmls have it)
        body = body_geoms(make_brax_env(name, "mjx").unwrapped.sys.mj_model)
        return {**(env_physics(name) or {}), "floor_geoms": list(body)}
    return env_physics(name) if setting == "env" else FIXED[setting]


def fidelity(name: str, physics: dict | None, args) -> dict:
    env = make_brax_env(name, "mjx", physics)
    policy, meta = jax_policy(os.path.join(EXPERT_DIR, f"{name}.npz"))
    fn = jax.jit(lambda k: episode_ends(env, lambda obs, _key: policy(obs), k, args.episodes, args.episode_length,
                                        args.compare_steps))
    t0 = time.time()
    out = jax.device_get(fn(jax.random.PRNGKey(args.seed)))
    returns, lengths, obs, alive = (out[k] for k in ("returns", "lengths", "obs", "alive"))
    wall = time.time() - t0
    return {
        "expert_file": os.path.relpath(os.path.join(EXPERT_DIR, f"{name}.npz"), ROOT),
        "expert_recorded_return": meta.get("deterministic_return_mean"),
        "episodes": args.episodes,
        "return_mean": float(np.mean(returns)),
        "return_std": float(np.std(returns)),
        "returns": [round(float(r), 2) for r in returns],
        "lengths": [int(x) for x in lengths],
        "reach_full_length": float(np.mean(lengths >= args.episode_length)),
        "wall_s_with_compile": round(wall, 1),
        "_obs": obs,
        "_alive": alive,
    }


class ActingProgram:
    """Acting only: zero actions, a jitted scan of `scan` steps of the env vmapped over `num_envs`."""

    def __init__(self, name: str, physics: dict | None, num_envs: int, scan: int):
        env = make_brax_env(name, "mjx", physics)
        action = jnp.zeros((num_envs, env.action_size))
        self.num_envs, self.scan = num_envs, scan

        def body(s, _):
            return jax.vmap(env.step)(s, action), None

        self.act = jax.jit(lambda states: jax.lax.scan(body, states, None, length=scan)[0])
        states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), num_envs))
        # The scan's output state holds strongly typed leaves where reset's are weakly typed: without
        # this the second call would compile again.
        self.states = jax.tree_util.tree_map(lambda x: jnp.asarray(x, x.dtype), states)
        self.times: list[float] = []
        self.first_s = self.time()
        self.times.clear()

    def time(self) -> float:
        t0 = time.time()
        self.states = jax.block_until_ready(self.act(self.states))
        self.times.append(time.time() - t0)
        return self.times[-1]

    def summary(self) -> dict:
        median = statistics.median(self.times)
        return {
            "num_envs": self.num_envs,
            "ms_per_vector_step": 1e3 * median / self.scan,
            "env_steps_per_s": self.num_envs * self.scan / median,
            "compile_s": round(self.first_s - median, 2),
            "times_s": [round(t, 5) for t in self.times],
        }


def speeds(name: str, settings: dict[str, dict | None], args) -> dict[str, list[dict]]:
    """Acting-only speed of each setting at each of `args.num_envs`: every program compiled first,
    then the timed calls interleaved (one call of each per round, `args.repeats` rounds), so that a
    shared machine's load falls on all settings alike. Returns setting -> [summary per env count]."""
    programs = {(s, n): ActingProgram(name, physics, n, args.scan) for s, physics in settings.items()
                for n in args.num_envs}
    for _ in range(args.repeats):
        for program in programs.values():
            program.time()
    return {s: [programs[s, n].summary() for n in args.num_envs] for s in settings}


def device() -> str:
    d = jax.devices()[0]
    return f"{len(jax.devices())}x {getattr(d, 'device_kind', d.platform)} ({d.platform}), jax {jax.__version__}"


def write(out: str, result: dict) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    tmp = out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(result, f, indent=1)
    os.replace(tmp, out)


def _options(physics: dict) -> str:
    """Solver, iterations and line search; then the geoms touching the floor, where recorded."""
    text = f"{physics['solver']}, {physics['iterations']} it, ls {physics['ls_iterations']}"
    if "floor_geoms" in physics:
        text += "; floor: " + " + ".join(g.removesuffix("_geom") for g in physics["floor_geoms"])
    return text


def table(result: dict) -> str:
    """The markdown table of a result: per task and setting, solver options, speed and expert return."""
    counts = sorted({sp["num_envs"] for t in result["tasks"].values() for e in t.values() for sp in e.get("speed", [])})
    head = ["task", "setting", "solver options"] + [f"ms / vector step, {n} envs" for n in counts]
    entries = [e for t in result["tasks"].values() for e in t.values()]
    fids = [e["fidelity"] for e in entries if "compare_steps" in e.get("fidelity", {})]
    first = f"first {fids[0]['compare_steps']} steps" if fids else "first steps"
    head += ["speed-up", "expert return (mean ± std)", "reach 1000", f"max abs obs diff vs brax, {first}"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for name, task in result["tasks"].items():
        base = {sp["num_envs"]: sp["ms_per_vector_step"] for sp in next(iter(task.values())).get("speed", [])}
        for setting, entry in task.items():
            if "same_as" in entry:
                same = f"= {entry['same_as']}"
                row = [name, setting, _options(entry["physics"]), *[""] * len(counts), "", same, "", ""]
                lines.append("| " + " | ".join(row) + " |")
                continue
            ms = {sp["num_envs"]: sp["ms_per_vector_step"] for sp in entry.get("speed", [])}
            row = [name, setting, _options(entry["physics"]), *[f"{ms[n]:.2f}" if n in ms else "" for n in counts]]
            ups = [f"{base[n] / ms[n]:.1f}x" for n in counts if n in ms and n in base]
            row.append(" / ".join(ups))
            fid = entry.get("fidelity")
            if fid:
                diff = fid.get("obs_max_abs_diff_first_steps")
                reached = round(fid["episodes"] * fid["reach_full_length"])
                row += [f"{fid['return_mean']:.1f} ± {fid['return_std']:.1f}", f"{reached}/{fid['episodes']}",
                        "-" if diff is None else f"{diff:.2g}"]
            else:
                row += ["", "", ""]
            lines.append("| " + " | ".join(row) + " |")
    merged = result.get("merged_commands", [])
    commands = [(result["command"], result["date"])] + [(m["command"], m["date"]) for m in merged]
    said = "; ".join(f"`{c}` ({d})" for c, d in commands)
    return "\n".join(lines) + f"\n\n{said}; {result['device']}"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", nargs="+", default=list(BRAX_TASKS), help=f"tasks among {', '.join(BRAX_TASKS)}")
    p.add_argument("--settings", nargs="+", default=["brax", "ls4", "newton1"], help=f"among {', '.join(SETTINGS)}")
    p.add_argument("--num-envs", nargs="+", type=int, default=[16], help="env counts for the speed measure")
    p.add_argument("--scan", type=int, default=50, help="env steps per timed call (speed)")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--episode-length", type=int, default=1000)
    p.add_argument("--compare-steps", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--skip-fidelity", action="store_true")
    p.add_argument("--skip-speed", action="store_true")
    p.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results", "physics_cpu.json"))
    p.add_argument("--merge", action="store_true",
                   help="add to the result in --out: measured entries replace theirs, the others stay")
    p.add_argument("--table", metavar="JSON", help="print the markdown table of an earlier result and exit")
    args = p.parse_args(argv)
    if args.table:
        with open(args.table) as f:
            print(table(json.load(f)))
        return
    for name in args.envs:
        if name not in BRAX_TASKS:
            sys.exit(f"unknown task '{name}'; valid: {', '.join(BRAX_TASKS)}")
    for s in args.settings:
        if s not in SETTINGS:
            sys.exit(f"unknown setting '{s}'; valid: {', '.join(SETTINGS)}")
    if min(args.num_envs) < 1 or args.scan < 1 or args.repeats < 1 or args.episodes < 1:
        sys.exit("--num-envs, --scan, --repeats and --episodes must be positive")
    if not 1 <= args.compare_steps <= args.episode_length:
        sys.exit("--compare-steps must be between 1 and --episode-length")

    command = "python -m benchmarks.physics " + " ".join(sys.argv[1:] if argv is None else argv)
    result = {
        "benchmark": "benchmarks.physics",
        "command": command,
        "device": device(),
        "host": platform.node(),
        "cpu_count": os.cpu_count(),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "settings": {k: FIXED.get(k, DESCRIBED.get(k)) for k in args.settings},
        "tasks": {},
    }
    if args.merge and os.path.exists(args.out):  # add to an earlier result, entry by entry
        with open(args.out) as f:
            earlier = json.load(f)
        earlier.setdefault("merged_commands", []).append({"command": command, "date": result["date"]})
        earlier["settings"].update(result["settings"])
        result = earlier
    for name in args.envs:
        task = result["tasks"].setdefault(name, {})
        measured: dict[str, dict] = {}  # setting -> solver options, for settings equal to an earlier one
        reference = None  # the first setting's observations
        for s in args.settings:
            physics = setting_physics(name, s)
            options = physics_of(make_brax_env(name, "mjx", physics))
            entry = {**task.get(s, {}), "physics": options}
            entry.pop("same_as", None)
            same = next((k for k, v in measured.items() if v == options), None)
            if same is not None:
                entry["same_as"] = same
                task[s] = entry
                write(args.out, result)
                print(f"{name} {s}: {options} = {same}'s, not measured again", flush=True)
                continue
            measured[s] = options
            if not args.skip_fidelity:
                fid = fidelity(name, physics, args)
                obs, alive = fid.pop("_obs"), fid.pop("_alive")
                if reference is None:
                    reference = (s, obs, alive)
                else:
                    both = (alive * reference[2]) > 0  # [keep, E]
                    diff = np.abs(obs - reference[1]).max(axis=-1)  # [keep, E]
                    fid["obs_max_abs_diff_vs"] = reference[0]
                    fid["obs_max_abs_diff_first_steps"] = float(np.where(both, diff, 0.0).max())
                    fid["obs_max_abs_diff_at_step"] = {
                        str(t): float(np.where(both[t], diff[t], 0.0).max())
                        for t in (1, 10, 25, 50, args.compare_steps - 1) if t < args.compare_steps
                    }
                    fid["compare_steps"] = args.compare_steps
                    fid["obs_max_abs"] = float(np.abs(reference[1]).max())
                entry["fidelity"] = fid
                print(f"{name} {s} {options}: return {fid['return_mean']:.1f} +- {fid['return_std']:.1f}, "
                      f"{fid['reach_full_length']:.2f} reach {args.episode_length}, "
                      f"obs diff {fid.get('obs_max_abs_diff_first_steps', 0.0):.3g} ({fid['wall_s_with_compile']} s)",
                      flush=True)
            task[s] = entry
            write(args.out, result)
        if not args.skip_speed:
            for s, summaries in speeds(name, {s: setting_physics(name, s) for s in measured}, args).items():
                task[s]["speed"] = summaries
                for sp in summaries:
                    print(f"{name} {s} {sp['num_envs']} envs: {sp['ms_per_vector_step']:.3f} ms per vectorised step "
                          f"(compile {sp['compile_s']} s)", flush=True)
            write(args.out, result)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
