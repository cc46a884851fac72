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
    d = payload["device"]
    return f"{d['device']} (jax {d['jax']})"


def summarise(files: Sequence[str]) -> None:
    """One short table per benchmark file: the figures RESULTS.md quotes."""
    for path in files:
        with open(path) as f:
            payload = json.load(f)
        kind, rows = payload["benchmark"], payload["results"]
        print(f"## {kind}: {_label(payload)}  [{path}]")
        if kind == "throughput":
            keys = ("algo", "env_steps_per_s", "act_env_steps_per_s", "critic_steps_per_s", "us_per_critic_step",
                    "compile_s")
        elif kind == "peers":
            keys = ("peer", "env_steps_per_s", "compile_s", "error")
        else:
            keys = ("num_envs", "seeds", "env_steps_per_s", "env_steps_per_s_all_seeds", "cost_vs_one_seed",
                    "compile_s", "peak_mib")
        print(" | ".join(keys))
        for r in rows:
            cells = [r.get(k, "") for k in keys]
            print(" | ".join(f"{c:.4g}" if isinstance(c, float) else str(c) for c in cells))
        for k, v in {**payload.get("goals", {}), **payload.get("ratios", {})}.items():
            print(f"{k}: {v:.3f}")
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
