"""Where a seed's evaluation return fell between two evaluations, and the policies either side.

    python -m experiments.falls RUN_DIR [RUN_DIR ...] [--drop 0.5] [--out DIR [--max N]]

A fall: a seed's evaluation return (`eval_returns_per_seed` in metrics.jsonl) lower than its previous
evaluation's by more than `drop` times the expert's return magnitude (results.json's
`expert_return_mean`, else run.json's). Prints one line per fall. With `--out`, a run that kept its
policies (`keep_policies=true`: <run_dir>/policies/) has the policy files of each fall and of the
evaluation before it copied to DIR/<run folder name>/ (with `--max N`, only the N deepest falls of
each run), to roll out with `experiments.fall_probe policy=...` or the numpy bridge.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from collections.abc import Sequence

from arc_jax.runs import METRICS_FILE, RESULTS_FILE, RUN_FILE, policy_file, read_metrics, read_run_info


def expert_return(run_dir: str) -> float:
    for name in (RESULTS_FILE, RUN_FILE):
        path = os.path.join(run_dir, name)
        if os.path.exists(path):
            with open(path) as f:
                value = json.load(f).get("expert_return_mean")
            if value is not None:
                return float(value)
    raise ValueError(f"{run_dir}: no expert_return_mean in {RESULTS_FILE} or {RUN_FILE}")


def falls(run_dir: str, drop: float = 0.5) -> list[dict]:
    """Every fall of the run: {seed, before_step, step, before, after}, in the order of the evaluations."""
    seeds = [int(s) for s in read_run_info(run_dir)["seeds"]]
    records = [r for r in read_metrics(run_dir) if "eval_returns_per_seed" in r]
    is_bc = all(r["env_steps"] == 0 for r in records)
    point = lambda r: r["iteration"] if is_bc else r["env_steps"]
    threshold = drop * abs(expert_return(run_dir))
    out = []
    for prev, cur in zip(records[:-1], records[1:], strict=True):
        for i, seed in enumerate(seeds):
            before, after = prev["eval_returns_per_seed"][i], cur["eval_returns_per_seed"][i]
            if before - after > threshold:
                out.append({"seed": seed, "before_step": point(prev), "step": point(cur), "before": before,
                            "after": after})
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.falls", description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--drop", type=float, default=0.5)
    parser.add_argument("--out", default=None)
    parser.add_argument("--max", type=int, default=None, help="copy the policies of a run's N deepest falls")
    args = parser.parse_args(argv)
    if args.max is not None and args.max < 0:
        print(f"error: --max must be >= 0, got {args.max}", file=sys.stderr)
        return 2
    found_of = {}
    for run_dir in args.runs:  # every run read before anything is printed or copied
        if not os.path.exists(os.path.join(run_dir, METRICS_FILE)):
            print(f"error: {run_dir} is not a run directory (no {METRICS_FILE})", file=sys.stderr)
            return 2
        try:
            found_of[run_dir] = falls(run_dir, args.drop)
        except (ValueError, KeyError, OSError) as e:
            print(f"error: {run_dir}: {e}", file=sys.stderr)
            return 2
    for run_dir, found in found_of.items():
        name = os.path.basename(os.path.normpath(run_dir))
        print(f"{name}: {len(found)} fall(s) of more than {args.drop} x the expert's return")
        copied = 0
        deepest = sorted(found, key=lambda f: f["after"] - f["before"])[: args.max]
        for fall in found:
            print(f"  seed {fall['seed']}: {fall['before']:.1f} at {fall['before_step']} -> {fall['after']:.1f} "
                  f"at {fall['step']}")
            if args.out is None or fall not in deepest:
                continue
            for step in (fall["before_step"], fall["step"]):
                src = policy_file(run_dir, step, fall["seed"])
                if os.path.exists(src):
                    os.makedirs(os.path.join(args.out, name), exist_ok=True)
                    shutil.copy2(src, os.path.join(args.out, name, os.path.basename(src)))
                    copied += 1
        if args.out is not None and found:
            print(f"  {copied} policy file(s) copied to {os.path.join(args.out, name)}"
                  + ("" if copied else " (none kept: the run had keep_policies=false)"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
