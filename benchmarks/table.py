"""A whole task table end to end: every algorithm x seeds, algorithms that share a learner vmapped together.

    python benchmarks/table.py --env hopper --seeds 5 --out table_hopper.json [--runs DIR] [--set key=value ...]

The runs are those of `experiments.suite` (each algorithm's config the CLI's; the GAIL / f-MAX-RKL
pairs one program each; every group compiled at once, then trained in turn) into `--runs`
(default: the JSON's name without .json, plus `_runs`), one folder per algorithm with its
metrics.jsonl (written at every evaluation), results.json and run.json, so `experiments.table` makes
the table from them. The JSON, rewritten after every group, holds the benchmark's figures: per
group its algorithms, members, seconds of training, compile seconds and programs, and the seconds
since the start; per algorithm its evaluations (env steps, per-seed returns); the total wall clock.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from benchmarks import device_fields

PAPER_ALGOS = ("arc_f_max_rkl", "f_max_rkl", "arc_gail", "gail", "naive_diff_f_max_rkl", "naive_diff_gail", "bc")


def main(argv=None) -> dict:
    from arc_jax.runs import train_groups
    from experiments.run import compose
    from experiments.suite import groups_of

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="hopper")
    p.add_argument("--algos", nargs="+", default=list(PAPER_ALGOS))
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--set", nargs="*", default=[], help="key=value settings for every algorithm")
    p.add_argument("--out", required=True)
    p.add_argument("--runs", default=None, help="the run folders' parent (default: OUT without .json + _runs)")
    args = p.parse_args(argv)
    runs_dir = args.runs or os.path.splitext(args.out)[0] + "_runs"

    t_start = time.time()
    runs = [compose([f"env={args.env}", f"algo={a}", f"seeds={args.seeds}", f"run_dir={os.path.join(runs_dir, a)}",
                     "progress=false", "tensorboard=false", *args.set]) for a in args.algos]
    out = {"benchmark": "table", "command": " ".join(sys.argv), "env": args.env, "seeds": args.seeds,
           **device_fields(), "runs": runs_dir,
           "algos": {}, "groups": []}

    def write():
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(out, f, indent=1)

    def done(group, finished, seconds):
        out["groups"].append({"algos": [r.algo for r in group.runs], "members": sum(len(r.seeds) for r in group.runs),
                              "train_s": seconds, "compile_s": group.trainer.compile_s,
                              "programs": group.trainer.programs, "since_start_s": time.time() - t_start})
        for run, f in zip(group.runs, finished, strict=True):
            points = [{"iteration": r["iteration"], "env_steps": r["env_steps"],
                       "returns_per_seed": r["eval_returns_per_seed"]} for r in f.history]
            out["algos"][run.algo] = {
                "evaluations": points,
                "imitated_return_mean": f.info["imitated_return_mean"], "config": run.config.to_dict()}
        write()
        last = {r.algo: [round(x, 1) for x in f.results["eval_returns_per_seed"]]
                for r, f in zip(group.runs, finished, strict=True)}
        print(f"{out['groups'][-1]['algos']}: {seconds:.1f} s of training (compile {group.trainer.compile_s:.1f} s, "
              f"with the others'), final {last}", flush=True)

    train_groups(groups_of(runs), done)
    out["wall_s"] = time.time() - t_start
    write()
    print(f"total {out['wall_s']:.1f} s")
    return out


if __name__ == "__main__":
    main()
