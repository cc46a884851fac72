"""Several algorithms on one env, then the paper-style table.

    python -m experiments.suite env=fetch_reach algos=[arc_gail,gail] seeds=5 [out=DIR] [key=value ...]

Each algorithm runs as `experiments.run` would, into `<out>/<algo>/`; `<out>/table.md` holds
mean ± std over seeds per algorithm, the expert row and ranks, and `<out>/curves.png` every
algorithm's learning curve on one plot. Other key=value arguments are passed to every run. A
finished algorithm (results.json present) is not run again, unless total_steps now asks for more than
it ran: then it is extended from its last checkpoint, as `experiments.run resume=true` extends a run.

Algorithms that share a learner (`arc_jax.algorithms.learner_groups`: gail with f_max_rkl,
arc_gail with arc_f_max_rkl, the Naive-Diff pair, when every other setting agrees) run as one
program vmapped over (algorithm x seed), the reward transform data per member; each keeps its own
run folder and results.json. `together=false` runs every algorithm apart. Every group is checked and
opened before the first trains; then all of them compile at once, in threads, and train in turn
(`arc_jax.runs.train_groups`), or with `concurrent=true` side by side, one thread each, each with the
numbers it has alone. `time_budget_s=` is the whole suite's: the group training then stops at
its first evaluation past it, later groups are not started, and the same command again resumes what
is unfinished, so one table can span several calls.
"""

from __future__ import annotations

import json
import os
import sys
import time

from arc_jax.algorithms import learner_groups
from arc_jax.runs import RESULTS_FILE, RUN_FILE, RunError, read_run_info, train_groups
from experiments.args import parse_value
from experiments.report import learning_curves, load_results, paper_rank, plot_curves, results_table
from experiments.run import EXIT_BAD_INPUT, UsageError, compose, write_figures


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = dict(a.split("=", 1) for a in argv if "=" in a)
    bad = [a for a in argv if "=" not in a]
    if bad:
        print(f"error: arguments are key=value pairs, got {bad}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if "run_dir" in args:  # compose keeps the last run_dir, so every algorithm would share one folder
        print(f"error: the suite takes out=DIR (each algorithm runs into DIR/<algo>), not run_dir="
              f"{args['run_dir']}", file=sys.stderr)
        return EXIT_BAD_INPUT
    env = args.pop("env", "fetch_reach")
    algos = parse_value(args.pop("algos", "[arc_f_max_rkl,f_max_rkl,arc_gail,gail]"))
    if isinstance(algos, str):
        algos = [algos]
    out = args.pop("out", os.path.join("runs", f"suite-{env}-{time.strftime('%Y%m%d-%H%M%S')}"))
    together = parse_value(args.pop("together", "true"))
    concurrent = parse_value(args.pop("concurrent", "false"))
    for name, value in (("together", together), ("concurrent", concurrent)):
        if not isinstance(value, bool):
            print(f"error: {name}= takes true or false, got {value!r}", file=sys.stderr)
            return EXIT_BAD_INPUT
    rest = [f"{k}={v}" for k, v in args.items()]
    try:  # check every run's arguments before starting the first
        runs = [compose([f"env={env}", f"algo={a}", f"run_dir={os.path.join(out, a)}", *rest]) for a in algos]
    except UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    results, timing, pending = [], {}, []
    for run in runs:
        finished = load_results(run.run_dir) if os.path.exists(os.path.join(run.run_dir, RESULTS_FILE)) else None
        if finished is not None and finished.get("completed", True) and not extends(run):
            results.append(finished)
            continue
        if os.path.exists(os.path.join(run.run_dir, RUN_FILE)):
            run.resume = True  # a suite killed mid-run continues that run
        pending.append(run)

    def done(group, finished, seconds):
        for run, f in zip(group.runs, finished, strict=True):
            write_figures(run, f)
            results.append({**f.results, "run_dir": run.run_dir})
        timing["+".join(run.algo for run in group.runs)] = seconds

    try:
        train_groups(groups_of(pending, together), done, concurrent=concurrent)
    except (UsageError, RunError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    done_algos = {r["algo"] for r in results if r.get("completed", True)}
    unfinished = [run.algo for run in runs if run.algo not in done_algos]
    if unfinished:
        print(f"unfinished (time budget): {', '.join(unfinished)}; the same command again goes on", file=sys.stderr)
    table = results_table(sorted(results, key=paper_rank))
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "table.md"), "w") as f:
        f.write(table + "\n")
    plot_curves(learning_curves(results), os.path.join(out, "curves.png"))
    print(table)
    print(f"\nwall clock per algorithm (s): {json.dumps({k: round(v, 1) for k, v in timing.items()})}; table in {out}")
    return 0


def extends(run) -> bool:
    """Whether `run` asks for more total_steps than the run in its directory was set to (its run.json)."""
    return run.config.total_steps > read_run_info(run.run_dir)["config"]["total_steps"]


def groups_of(runs: list, together: bool = True) -> list[list]:
    """The runs in the groups they train in: those sharing a learner together (or each apart)."""
    members = learner_groups([r.config for r in runs]) if together else [[i] for i in range(len(runs))]
    return [[runs[i] for i in group] for group in members]


if __name__ == "__main__":
    sys.exit(main())
