"""A suite's groups compiled one after another against all at once in threads (`arc_jax.runs.train_groups`).

    python -m benchmarks.compile_groups --env hopper --seeds 2 --out compile_groups.json [--set key=value ...]

The groups are the suite's (`experiments.suite.groups_of`: the GAIL / f-MAX-RKL pairs, the Naive-Diff
pair, ...), each trainer built as the suite builds it; each mode runs in a fresh process (nothing
cached between them): the trainers' states are initialised, then every trainer's `Trainer.compile`
runs, back to back ("serial") or in one thread per group ("threads"). Reports the compile phase's
wall clock and each group's own compile seconds (overlapping, in threads).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

from benchmarks import device_fields

DEFAULT_ALGOS = ("arc_gail", "arc_f_max_rkl", "gail", "f_max_rkl", "naive_diff_gail", "naive_diff_f_max_rkl")


def measure(env: str, algos: list[str], seeds: int, settings: list[str], mode: str) -> dict:
    """One mode in this process: {"mode", "wall_s", "groups": [{"algos", "compile_s", "programs"}]}; a
    group's compile_s includes its initialisation's, compiled before the phase."""
    from arc_jax.runs import check_group, compile_together, group_trainer
    from experiments.run import compose
    from experiments.suite import groups_of

    runs = [compose([f"env={env}", f"algo={a}", f"seeds={seeds}", "run_dir=/tmp/compile-groups", *settings])
            for a in algos]
    opened = []
    for group in groups_of(runs):
        trainer, transforms = group_trainer(group, check_group(group))
        members = None if transforms[0] is None else [t for t in transforms for _ in range(seeds)]
        opened.append((group, trainer, trainer.init(list(range(seeds)) * len(group), members)))
    start = time.perf_counter()
    if mode == "serial":
        for _, trainer, state in opened:
            trainer.compile(state)
    else:
        compile_together([(trainer, state) for _, trainer, state in opened])
    wall = time.perf_counter() - start
    return {"mode": mode, "wall_s": wall,
            "groups": [{"algos": [r.algo for r in g], "compile_s": t.compile_s, "programs": t.programs}
                       for g, t, _ in opened]}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="hopper")
    p.add_argument("--algos", nargs="+", default=list(DEFAULT_ALGOS))
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--set", nargs="*", default=[], help="key=value settings for every algorithm")
    p.add_argument("--mode", choices=("serial", "threads"), help="one mode in this process (else both, each fresh)")
    p.add_argument("--out")
    args = p.parse_args(argv)
    if args.mode:
        result = measure(args.env, args.algos, args.seeds, args.set, args.mode)
        print(json.dumps(result))
        return result
    out = {"benchmark": "compile-groups", "command": " ".join(sys.argv), "env": args.env, "seeds": args.seeds,
           "algos": args.algos, **device_fields(),
           "cpu_count": os.cpu_count(), "modes": []}
    for mode in ("serial", "threads"):
        cmd = [sys.executable, "-m", "benchmarks.compile_groups", "--env", args.env, "--seeds", str(args.seeds),
               "--mode", mode, "--algos", *args.algos, *(["--set", *args.set] if args.set else [])]
        done = subprocess.run(cmd, capture_output=True, text=True, check=True)
        out["modes"].append(json.loads(done.stdout.strip().splitlines()[-1]))
        print(f"{mode}: {out['modes'][-1]['wall_s']:.1f} s", flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
