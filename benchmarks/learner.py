"""The learner alone: one training call's `loops` x {1 discriminator step, 1 agent step}, timed.

    python benchmarks/learner.py --env hopper --algos gail arc_gail --seeds 1 5 --out learner.json
    python benchmarks/learner.py ... --critic-unroll 1 10 --loop-unroll 1 2
    python benchmarks/learner.py --env hopper --algos arc_gail --seeds 5 --trace /tmp/trace --out learner.json

The configs are the CLI's (`experiments.run.compose`: env file, algo file, the env's per-family
overrides), the buffer holds random transitions of the env's shapes and the expert data are the
shipped demos; only the learning half of an iteration is compiled and timed (no env steps), as
`jit(vmap(Trainer._learn))` over seeds with the state donated, median of `--repeats` calls after a
compiling one. `us_per_critic_step` is the call's time over its critic steps (`loops x critic_steps`,
the discriminator and actor steps included): SARC takes 10 critic steps per agent step, SAC 1.

`--trace DIR` profiles one more call per row (`jax.profiler.trace`, a Perfetto trace under DIR) and
adds its summary to the row (`summarise_trace`): per device (a GPU's streams, or the host when there
is none) the number of events in the call, their summed time, the time at least one was running
(busy) against the call's span, and the names that took longest. Kernels per critic step and busy
over span tell a launch-bound loop (many short kernels, the device idle between them) from a
compute-bound one. `--overlap` then times the algorithms' calls (the first unroll setting, the largest
seed count) one after another and at once in threads, each in its own: `threads_over_apart` below 1 says
programs of different threads share the device (the suite's groups could train side by side).

Run as a script (not `-m`) so that `PYTHONPATH` chooses the tree measured: the same file times an
earlier checkout of the library (`--label before`, `PYTHONPATH=<that tree>`) on the same card.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import inspect
import json
import os
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import device_fields


def build(env: str, algo: str, overrides: list[str]):
    from experiments.run import compose

    try:
        from arc_jax.runs import prepare
    except ImportError:  # an earlier tree (--label before): prepare lived in experiments.run
        from experiments.run import prepare

    run = compose([f"env={env}", f"algo={algo}", "seeds=1", "run_dir=/tmp/learner-bench", *overrides])
    spec, demos, trainer, _ = prepare(run)
    return spec, demos, trainer


def fill_buffer(trainer, state, seed: int = 0):
    """A full-enough buffer of random transitions (obs ~ N(0, 1), actions ~ U[-1, 1])."""
    from arc_jax import buffer as replay
    from arc_jax.types import Transition

    n = min(trainer.cfg.replay_size, 20_000)
    rng = np.random.default_rng(seed)
    o, a = trainer.spec.obs_size, trainer.spec.action_size
    members = jax.tree_util.tree_leaves(state)[0].shape[0]
    data = Transition(
        obs=jnp.asarray(rng.normal(size=(members, n, o)), jnp.float32),
        action=jnp.asarray(rng.uniform(-1, 1, size=(members, n, a)), jnp.float32),
        reward=jnp.asarray(rng.normal(size=(members, n)), jnp.float32),
        next_obs=jnp.asarray(rng.normal(size=(members, n, o)), jnp.float32),
        done=jnp.zeros((members, n), jnp.float32),
    )
    return state.replace(buffer=jax.vmap(replay.add)(state.buffer, data))


def summarise_trace(path: str, top: int = 12) -> dict:
    """Summary of a Perfetto trace (`jax.profiler.trace(..., create_perfetto_trace=True)`).

    Devices are the trace's processes named "/device:..." (a GPU's kernels and copies, one thread per
    stream); with none (a CPU run), the host's XLA threads. Per device: events (complete events),
    total_us (their summed durations), busy_us (the union of their intervals), span_us (first start
    to last end), busy_fraction, and `top`: the `top` names by summed time (name, count, total_us).
    """
    with gzip.open(path, "rt") if path.endswith(".gz") else open(path) as f:
        trace = json.load(f)
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    names = {e["pid"]: e["args"]["name"] for e in events if e.get("ph") == "M" and e.get("name") == "process_name"}
    threads = {(e["pid"], e.get("tid")): e["args"]["name"] for e in events
               if e.get("ph") == "M" and e.get("name") == "thread_name"}
    devices = {pid for pid, name in names.items() if name.startswith("/device:")}

    def on_host_xla(e):  # no device: the host threads that run XLA's programs
        thread = threads.get((e["pid"], e.get("tid")), "")
        return "XLA" in thread or "Eigen" in thread

    groups: dict[str, list] = collections.defaultdict(list)
    for e in events:
        if e.get("ph") != "X" or "dur" not in e:
            continue
        if devices:
            if e["pid"] in devices:
                groups[names[e["pid"]]].append(e)
        elif on_host_xla(e):
            groups[names.get(e["pid"], "host")].append(e)
    out = {}
    for device, evs in sorted(groups.items()):
        intervals = sorted((float(e["ts"]), float(e["ts"]) + float(e["dur"])) for e in evs)
        busy, end = 0.0, -float("inf")
        for start, stop in intervals:
            if stop > end:
                busy += stop - max(start, end)
                end = stop
        span = intervals[-1][1] - intervals[0][0]
        by_name: dict[str, list] = collections.defaultdict(lambda: [0, 0.0])
        for e in evs:
            by_name[e["name"]][0] += 1
            by_name[e["name"]][1] += float(e["dur"])
        longest = sorted(by_name.items(), key=lambda kv: -kv[1][1])[:top]
        out[device] = {
            "events": len(evs),
            "total_us": round(sum(float(e["dur"]) for e in evs), 1),
            "busy_us": round(busy, 1),
            "span_us": round(span, 1),
            "busy_fraction": round(busy / span, 4) if span > 0 else None,
            "top": [{"name": n[:160], "count": c, "total_us": round(t, 1)} for n, (c, t) in longest],
        }
    return out


def trace_call(fn, state, trace_dir: str):
    """One more call of `fn` under the profiler; (its state, the trace's summary)."""
    pattern = os.path.join(trace_dir, "plugins", "profile", "*", "*perfetto_trace.json.gz")
    before = set(glob.glob(pattern))
    with jax.profiler.trace(trace_dir, create_perfetto_trace=True):
        state = jax.block_until_ready(fn(state))
    made = sorted(set(glob.glob(pattern)) - before)
    return state, (summarise_trace(made[-1]) if made else {"error": f"no perfetto trace written under {trace_dir}"})


def learner_call(trainer, seeds: int):
    """(the jitted, seed-vmapped learning call with its state donated, its first state)."""
    state = fill_buffer(trainer, trainer.init(list(range(seeds))))
    takes_steps = "steps" in inspect.signature(trainer._learn).parameters  # the earlier trainer's signature
    learn = (lambda s: trainer._learn(s, trainer.cfg.loops)[0]) if takes_steps else (lambda s: trainer._learn(s)[0])
    return jax.jit(jax.vmap(learn), donate_argnums=0), state


def overlap(calls: list, repeats: int) -> dict:
    """Several learners' calls one after another against all at once, one thread each (median of
    `repeats` rounds, each call compiled before): whether the device runs programs of different
    threads side by side, or the host's launches were what bounded them.
    calls: [(fn, state)] as `measure` returns them; each round calls every fn once."""
    from concurrent.futures import ThreadPoolExecutor

    states = [jax.block_until_ready(fn(state)) for fn, state in calls]  # each compiled and called before
    fns = [fn for fn, _ in calls]

    def one(i):
        states[i] = jax.block_until_ready(fns[i](states[i]))

    apart, together = [], []
    with ThreadPoolExecutor(max_workers=len(fns)) as pool:
        for _ in range(repeats):
            t = time.perf_counter()
            for i in range(len(fns)):
                one(i)
            apart.append(time.perf_counter() - t)
            t = time.perf_counter()
            list(pool.map(one, range(len(fns))))
            together.append(time.perf_counter() - t)
    a, b = statistics.median(apart), statistics.median(together)
    return {"apart_s": a, "threads_s": b, "threads_over_apart": b / a, "apart_calls_s": apart,
            "threads_calls_s": together}


def measure(trainer, seeds: int, repeats: int, trace_dir: str | None = None) -> tuple[dict, tuple]:
    """The row of one trainer at `seeds`, and its compiled call with its last state (fn, state)."""
    fn, state = learner_call(trainer, seeds)
    t = time.perf_counter()
    state = jax.block_until_ready(fn(state))
    first = time.perf_counter() - t
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        state = jax.block_until_ready(fn(state))
        times.append(time.perf_counter() - t)
    call = statistics.median(times)
    cfg = trainer.cfg
    critic_steps = cfg.loops * cfg.critic_steps
    traced = {}
    if trace_dir is not None:
        state, summary = trace_call(fn, state, trace_dir)
        per_step = {d: round(v["events"] / critic_steps, 2) for d, v in summary.items() if "events" in v}
        traced = {"trace": summary, "trace_events_per_critic_step": per_step}
    finite = all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree_util.tree_leaves(state.agent)
                 if jnp.issubdtype(x.dtype, jnp.floating))
    return {
        "seeds": seeds,
        "loops": cfg.loops,
        "critic_steps": cfg.critic_steps,
        "call_s": call,
        "calls_s": times,
        "compile_and_first_s": first,
        "us_per_agent_step": 1e6 * call / cfg.loops,
        "us_per_critic_step": 1e6 * call / critic_steps,
        "us_per_critic_step_per_seed": 1e6 * call / critic_steps / seeds,
        "finite": finite,
        **traced,
    }, (fn, state)


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="hopper")
    p.add_argument("--algos", nargs="+", default=["gail", "arc_gail"])
    p.add_argument("--seeds", nargs="+", type=int, default=[1, 5])
    p.add_argument("--critic-unroll", nargs="+", type=int, default=[1])
    p.add_argument("--loop-unroll", nargs="+", type=int, default=[1])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--label", default="today", help="names the tree measured (e.g. before)")
    p.add_argument("--set", nargs="*", default=[], help="extra key=value settings for every config")
    p.add_argument("--trace", default=None, metavar="DIR", help="profile one more call per row into DIR")
    p.add_argument("--overlap", action="store_true",
                   help="then the algos' calls at the largest seed count in threads against one after another")
    p.add_argument("--out", required=True, help="JSON path, rewritten after every measurement")
    args = p.parse_args(argv)
    rows: list[dict] = []
    machine = {**device_fields(), "xla_flags": os.environ.get("XLA_FLAGS", "")}
    kept: dict[str, tuple] = {}  # per algorithm, the first unroll setting's call at the largest seed count

    def write():
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump({"benchmark": "learner", "command": " ".join(sys.argv), "results": rows}, f, indent=1)
    for algo in args.algos:
        for cu in args.critic_unroll:
            for lu in args.loop_unroll:
                unroll = [] if args.label == "before" else [f"critic_unroll={cu}", f"loop_unroll={lu}"]
                spec, demos, trainer = build(args.env, algo, [*unroll, *args.set])
                for seeds in args.seeds:
                    measured, call = measure(trainer, seeds, args.repeats, args.trace)
                    if args.overlap and seeds == max(args.seeds):
                        kept.setdefault(algo, call)
                    row = {"label": args.label, "env": args.env, "algo": algo, "critic_unroll": cu, "loop_unroll": lu,
                           **measured, **machine}
                    rows.append(row)
                    print(json.dumps({k: (round(v, 2) if isinstance(v, float) else v) for k, v in row.items()
                                      if k not in ("calls_s", "trace")}), flush=True)
                    write()
                if args.label == "before":
                    break
            if args.label == "before":
                break
    if args.overlap and len(kept) > 1:
        row = {"label": args.label, "env": args.env, "overlap": list(kept), "seeds": max(args.seeds),
               **overlap(list(kept.values()), args.repeats), **machine}
        rows.append(row)
        print(json.dumps({k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items()
                          if not k.endswith("calls_s")}), flush=True)
        write()
    return rows


if __name__ == "__main__":
    main()
