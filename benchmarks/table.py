"""A whole task table end to end: every algorithm x seeds, algorithms that share a learner vmapped together.

    python benchmarks/table.py --env hopper --seeds 5 --out table_hopper.json [--set total_steps=1000000 ...]

Each algorithm's config is the CLI's (`experiments.run.compose`); `arc_jax.algorithms.learner_groups`
puts those that differ only in their reward transform (the GAIL / f-MAX-RKL pairs) into one program,
vmapped over (algorithm x seed). Every member is evaluated at every evaluation point as the CLI does
it (its evaluation keys; along the next chunk where eval_along is on), so the per-seed returns are
those of separate `experiments.run` runs, to float noise. The JSON is rewritten after every
evaluation, so a command cut short keeps what it measured: per algorithm its evaluations (env steps,
per-seed returns), and per group its wall clock from the start of building, its compile seconds and
its programs.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import numpy as np

PAPER_ALGOS = ("arc_f_max_rkl", "f_max_rkl", "arc_gail", "gail", "naive_diff_f_max_rkl", "naive_diff_gail", "bc")


def main(argv=None) -> dict:
    from arc_jax.algorithms import learner_groups
    from experiments.run import compose

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="hopper")
    p.add_argument("--algos", nargs="+", default=list(PAPER_ALGOS))
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--set", nargs="*", default=[], help="key=value settings for every algorithm")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)

    t_start = time.time()
    runs = [compose([f"env={args.env}", f"algo={a}", f"seeds={args.seeds}", "run_dir=/tmp/table-bench", *args.set])
            for a in args.algos]
    device = jax.devices()[0]
    out = {"benchmark": "table", "command": " ".join(sys.argv), "env": args.env, "seeds": args.seeds,
           "device": getattr(device, "device_kind", device.platform), "jax": jax.__version__,
           "algos": {}, "groups": []}

    def write():
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(out, f, indent=1)

    for members in learner_groups([r.config for r in runs]):
        _run_group([runs[i] for i in members], out, write, t_start)
    out["wall_s"] = time.time() - t_start
    write()
    print(f"total {out['wall_s']:.1f} s")
    return out


def _run_group(group_runs, out: dict, write, t_start: float) -> None:
    """One learner group's runs vmapped together, its evaluations into `out` as they come."""
    from arc_jax.loop import Trainer
    from arc_jax.runs import prepare

    t_group = time.time()
    spec, demos, _, info = prepare(group_runs[0])
    transforms = [r.config.reward_transform or _transform(r.algo) for r in group_runs]
    trainer = Trainer(spec, group_runs[0].config, demos, transforms=transforms if transforms[0] else None)
    seeds = group_runs[0].seeds
    per_member = [t for t in transforms for _ in seeds] if transforms[0] else None
    state = trainer.init(seeds * len(group_runs), per_member)
    eval_key = jax.random.PRNGKey(group_runs[0].eval_seed)
    group = {"algos": [r.algo for r in group_runs], "members": len(seeds) * len(group_runs)}
    out["groups"].append(group)
    for r in group_runs:
        out["algos"][r.algo] = {"evaluations": [], "imitated_return_mean": info["imitated_return_mean"],
                                "config": r.config.to_dict()}

    def record(at, returns, metrics):
        returns = np.asarray(returns).mean(-1)
        for j, r in enumerate(group_runs):
            rows = slice(j * len(seeds), (j + 1) * len(seeds))
            out["algos"][r.algo]["evaluations"].append({
                "env_steps": at * trainer.steps_per_iteration,
                "returns_per_seed": returns[rows].tolist(),
                "finite": bool(np.all(metrics["finite"][rows])),
            })
        group.update(wall_s=time.time() - t_group, compile_s=trainer.compile_s, programs=trainer.programs,
                     since_start_s=time.time() - t_start)
        write()

    # Along (eval_along): a chunk returns the evaluation of the state it started from, the run's end
    # one more evaluation-only pass; apart: an evaluation after every chunk.
    at, metrics = 0, None
    for first, stop in trainer.schedule.chunks(0):
        state, chunk_metrics = trainer.chunk(state, first, stop, jax.random.fold_in(eval_key, first))
        chunk_metrics = jax.device_get(chunk_metrics)
        if not trainer.evaluates_along:
            record(stop, trainer.evaluate(state, jax.random.fold_in(eval_key, stop))["returns"], chunk_metrics)
        elif first > 0:
            record(first, chunk_metrics["eval_returns"], metrics)
        at, metrics = stop, chunk_metrics
    if trainer.evaluates_along:
        state, evaluation = trainer.evaluate_along(state, at, jax.random.fold_in(eval_key, at))
        record(at, jax.device_get(evaluation["returns"]), metrics)
    last = {r.algo: np.round(out["algos"][r.algo]["evaluations"][-1]["returns_per_seed"], 1).tolist()
            for r in group_runs}
    print(f"{group['algos']}: {group['wall_s']:.1f} s (compile {group['compile_s']:.1f} s), final {last}",
          flush=True)


def _transform(algo: str):
    from arc_jax.algorithms import get_algorithm

    return get_algorithm(algo).transform


if __name__ == "__main__":
    main()
