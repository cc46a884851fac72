"""Plot the scaling curves from `benchmarks.scaling`'s JSON files.

    python -m benchmarks.plot benchmarks/results/scaling_envs_gpu.json benchmarks/results/scaling_seeds_gpu.json \
        --out benchmarks/results/scaling.png

Left: env steps/s (training loop, and acting-only where timed) against the number of envs, log-log.
Right: time per chunk relative to one seed against the number of vmapped seeds, with the ideal
(flat: seeds are free) and linear (no batching gain) references.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")  # headless machines
import matplotlib.pyplot as plt  # noqa: E402


def _label(payload: dict) -> str:
    """The device and jax version: a dict (throughput, peers, scaling), a string (physics, table, which
    carry jax beside it) or, for the learner, on every row."""
    d = payload.get("device")
    if isinstance(d, dict):
        return f"{d['device']} (jax {d['jax']})"
    if isinstance(d, str):
        return d if "jax" in d or "jax" not in payload else f"{d} (jax {payload['jax']})"
    rows = payload.get("results", [])
    seen = dict.fromkeys(f"{r['device']} (jax {r.get('jax', '?')})" for r in rows if "device" in r)
    return ", ".join(seen) or "device not recorded"


def _table(rows: Sequence[dict], keys: Sequence[str]) -> list[str]:
    lines = [" | ".join(keys)]
    for r in rows:
        cells = [r.get(k, "") for k in keys]
        lines.append(" | ".join(f"{c:.4g}" if isinstance(c, float) else str(c) for c in cells))
    return lines


def _figures(payload: dict) -> list[str]:
    return [f"{k}: {v:.3f}" for k, v in {**payload.get("goals", {}), **payload.get("ratios", {})}.items()]


def solver_text(options: dict | None) -> str:
    """MJX solver options in a table cell: "newton it4 ls4" ("-" for none)."""
    return "-" if not options else f"{options['solver']} it{options['iterations']} ls{options['ls_iterations']}"


def _throughput(payload: dict) -> list[str]:
    keys = ("algo", "env_steps_per_s", "act_env_steps_per_s", "critic_steps_per_s", "us_per_critic_step", "compile_s")
    return _table(payload["results"], keys) + _figures(payload)


def _peers(payload: dict) -> list[str]:
    rows = payload["results"]
    keys = ("peer", "env_steps_per_s", "compile_s", "error")
    if any("physics" in r for r in rows):  # rows of benchmarks/peers.py --physics: the setting and its solver
        rows = [{**r, "solver": solver_text(r.get("solver_options"))} for r in rows]
        keys = ("physics", "solver", *keys)
    skipped = [f"skipped {peer}: {why}" for peer, why in payload.get("skipped", {}).items()]
    return _table(rows, keys) + skipped + _figures(payload)


def _scaling(payload: dict) -> list[str]:
    keys = ("num_envs", "seeds", "env_steps_per_s", "env_steps_per_s_all_seeds", "cost_vs_one_seed", "compile_s",
            "peak_mib")
    return _table(payload["results"], keys) + _figures(payload)


def _learner(payload: dict) -> list[str]:
    keys = ("label", "algo", "seeds", "critic_unroll", "loop_unroll", "us_per_critic_step")
    return _table(payload["results"], keys)


def _physics(payload: dict) -> list[str]:
    """benchmarks/physics.py: per task and setting, its solver options and ms per vectorised step."""
    rows = []
    for task, entries in payload["tasks"].items():
        for setting, entry in entries.items():
            row = {"task": task, "setting": setting, "solver": solver_text(entry["physics"])}
            if "same_as" in entry:
                rows.append({**row, "num_envs": f"= {entry['same_as']}"})
            elif not entry.get("speed"):
                rows.append({**row, "num_envs": "speed not measured"})
            rows += [{**row, **speed} for speed in entry.get("speed", [])]
    return _table(rows, ("task", "setting", "solver", "num_envs", "ms_per_vector_step", "env_steps_per_s"))


def _learning_table(payload: dict) -> list[str]:
    """benchmarks/table.py: per algorithm, its last evaluation's return over the seeds."""
    rows = []
    for algo, entry in payload["algos"].items():
        last = (entry["evaluations"] or [{}])[-1]
        returns = last.get("returns_per_seed", [])
        mean = sum(returns) / len(returns) if returns else ""
        rows.append({"algo": algo, "evaluations": len(entry["evaluations"]), "env_steps": last.get("env_steps", ""),
                     "return_mean": mean, "returns_per_seed": " ".join(f"{x:.0f}" for x in returns)})
    return _table(rows, ("algo", "evaluations", "env_steps", "return_mean", "returns_per_seed"))


SUMMARIES = {"throughput": _throughput, "peers": _peers, "scaling-envs": _scaling, "scaling-seeds": _scaling,
             "learner": _learner, "benchmarks.physics": _physics, "table": _learning_table}


def summarise(files: Sequence[str]) -> None:
    """One short table per benchmark file: the figures RESULTS.md quotes. A file of another kind, or
    not of the shape its kind writes, gets one line saying it was skipped."""
    for path in files:
        try:
            with open(path) as f:
                payload = json.load(f)
        except (OSError, ValueError) as e:
            print(f"## skipped {path}: cannot be read as JSON ({type(e).__name__})\n")
            continue
        kind = payload.get("benchmark") if isinstance(payload, dict) else None
        if kind not in SUMMARIES:
            print(f"## skipped {path}: not a benchmark file this summary knows (benchmark: {kind})\n")
            continue
        try:  # built whole before printing, so a file of an unexpected shape prints only its skip line
            lines = [f"## {kind}: {_label(payload)}  [{path}]", *SUMMARIES[kind](payload)]
        except (KeyError, TypeError, ValueError, AttributeError, IndexError) as e:
            print(f"## skipped {path}: a '{kind}' file of an unexpected shape ({type(e).__name__}: {e})\n")
            continue
        print("\n".join(lines))
        print()


def main(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("files", nargs="+", help="scaling_*.json files")
    p.add_argument("--out", default="benchmarks/results/scaling.png")
    p.add_argument("--summary", action="store_true", help="print a table of any benchmark JSONs instead of plotting")
    args = p.parse_args(argv)
    if args.summary:
        summarise(args.files)
        return

    fig, (ax_envs, ax_seeds) = plt.subplots(1, 2, figsize=(11, 4))
    for path in args.files:
        with open(path) as f:
            payload = json.load(f)
        rows, label = payload["results"], _label(payload)
        if payload["benchmark"] == "scaling-envs":
            n = [r["num_envs"] for r in rows]
            ax_envs.plot(n, [r["env_steps_per_s"] for r in rows], "o-", label=f"train loop, {label}")
            if all("act_env_steps_per_s" in r for r in rows):
                ax_envs.plot(n, [r["act_env_steps_per_s"] for r in rows], "s--", label=f"acting only, {label}")
        elif payload["benchmark"] == "scaling-seeds":
            s = [r["seeds"] for r in rows]
            ax_seeds.plot(s, [r["cost_vs_one_seed"] for r in rows], "o-", label=label)
            ax_seeds.plot(s, s, ":", color="grey", label="linear (no gain)")
            ax_seeds.axhline(1.0, ls="--", color="grey", lw=0.8)
            ax_seeds.axhline(2.0, ls="-.", color="red", lw=0.8, label="goal at 8 seeds: 2x")
    ax_envs.set(xscale="log", yscale="log", xlabel="num_envs", ylabel="env steps / s (one seed)",
                title="SAC, paper ratio (0.1 agent steps per env step)")
    ax_seeds.set(xscale="log", yscale="log", xlabel="vmapped seeds", ylabel="chunk time / one seed's",
                 title="SAC, cost of vmapped seeds")
    for ax in (ax_envs, ax_seeds):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
