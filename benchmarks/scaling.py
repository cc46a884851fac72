"""Scaling of the compiled loop with the number of envs and with the number of vmapped seeds.

    python -m benchmarks.scaling --sweep envs --num-envs 1 16 256 4096
    python -m benchmarks.scaling --sweep seeds --seeds 1 8 32
    python -m benchmarks.scaling --sweep envs --quick          # CPU budget

Each point is `benchmarks.throughput.measure` (train chunk, optionally acting-only) at the paper's
ratio of agent steps to env steps (`paper_schedule`), so as the envs grow each iteration holds more
env steps and proportionally more agent steps. The seed sweep keeps one setting and vmaps more seeds;
its `cost_per_seed` (time per chunk / seeds) and `cost_vs_one_seed` (time / time at 1 seed) are the
figures the "8 seeds cost at most 2x one seed" goal is read from.

Peak device memory: the allocator's process-wide high-water mark (`peak_bytes_in_use`) cannot be
reset, so points run in ascending size and each reads the mark after it ran; run the two sweeps in
separate processes (as `gpu_run.sh` does) so one sweep's peak does not hide the other's.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from benchmarks.throughput import (
    RESULTS_DIR,
    algo_config,
    bench_spec,
    device_info,
    measure,
    paper_schedule,
    print_header,
    print_table,
    write_json,
)

KEYS = ("num_envs", "seeds", "env_steps_per_s", "env_steps_per_s_all_seeds", "act_env_steps_per_s",
        "critic_steps_per_s", "per_seed_s", "cost_vs_one_seed", "compile_s", "peak_mib")


def main(argv: Sequence[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--sweep", choices=("envs", "seeds"), required=True)
    p.add_argument("--env", default="hopper")
    p.add_argument("--backend", default="mjx")
    p.add_argument("--algo", default="sac")
    p.add_argument("--num-envs", type=int, nargs="+", default=None,
                   help="envs sweep: the points (default 1 16 256 4096); seeds sweep: one value (default 128)")
    p.add_argument("--seeds", type=int, nargs="+", default=None, help="seeds sweep: the points (default 1 8 32)")
    p.add_argument("--iterations", type=int, default=None)
    p.add_argument("--repeats", type=int, default=None)
    p.add_argument("--act", action="store_true", help="also time acting-only chunks (one more compile per point)")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)

    quick = args.quick
    if args.sweep == "envs":
        points = [(n, 1) for n in (args.num_envs or ([1, 8, 64] if quick else [1, 16, 256, 4096]))]
    else:
        n = (args.num_envs or [8 if quick else 128])[0]
        points = [(n, s) for s in (args.seeds or ([1, 2, 4] if quick else [1, 8, 32]))]
    iterations = args.iterations or 1
    repeats = args.repeats or (2 if quick else 3)

    info = device_info()
    settings = dict(sweep=args.sweep, env=args.env, backend=args.backend, algo=args.algo, points=points,
                    iterations=iterations, repeats=repeats, batch=256, hidden=(256, 256),
                    schedule=f"paper ratio: loops = train_every / 10, train_every >= {80 if quick else 1000}")
    print_header(info, settings)
    spec = bench_spec(args.env, args.backend)
    rows: list[dict] = []
    for num_envs, seeds in sorted(points, key=lambda p: p[0] * p[1]):
        train_every, loops = paper_schedule(num_envs, min_train_every=80 if quick else 1000)
        cfg = algo_config(args.algo, num_envs=num_envs, train_every=train_every, loops=loops,
                          replay_size=10_000 if quick else 200_000, env=args.env)
        r = measure(spec, cfg, seeds=seeds, iterations=iterations, repeats=repeats, act=args.act)
        r["num_envs"] = num_envs
        mem = r["memory"]
        r["peak_mib"] = mem.get("device_peak_bytes", mem["host_max_rss_bytes"]) / 2**20
        r["peak_kind"] = "device peak_bytes_in_use" if "device_peak_bytes" in mem else "host max RSS"
        rows.append(r)
        print_table([r], KEYS)
        sys.stdout.flush()
    if args.sweep == "seeds":
        base = min(rows, key=lambda r: r["seeds"])
        for r in rows:
            # Same iterations per chunk at every point, so chunk times compare directly; a base of
            # more than one seed is scaled to one seed linearly (an upper bound on the gain).
            r["cost_vs_one_seed"] = r["train_s"] / (base["train_s"] / base["seeds"])
    payload = {"benchmark": f"scaling-{args.sweep}", "command": " ".join(sys.argv), "device": info,
               "settings": settings, "results": rows}
    print()
    print_table(rows, KEYS)
    write_json(args.out or os.path.join(RESULTS_DIR, f"scaling_{args.sweep}_{info['platform']}.json"), payload)
    return payload


if __name__ == "__main__":
    main()
