"""Action magnitude over an episode, several trained runs beside the expert (the paper's Fetch figure).

    python -m experiments.action_profile RUN_DIR [RUN_DIR ...] [--out PATH.png] [--json PATH.json]

Each run's latest checkpoint is loaded (`arc_jax.runs.load_run`) and its deterministic policy rolled
out for fresh episodes with the run's evaluation (`Trainer.evaluate`: one traced episode per seed).
The profile is mean over seeds and action dimensions of |action| at each step; the expert's comes from
the run's demo file (mean over demonstrations). Also printed: the "front-loading" ratio, mean |action|
over the first quarter of the episode / over the last quarter: the expert's large-then-small profile
has a ratio well above 1, a nearly constant action a ratio near 1.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import jax
import numpy as np

from arc_jax.runs import load_run


def quarter_means(profile: np.ndarray) -> tuple[float, float]:
    """mean over the first quarter of the steps, mean over the last quarter."""
    q = max(1, len(profile) // 4)
    return float(np.mean(profile[:q])), float(np.mean(profile[-q:]))


def front_loading(profile: np.ndarray) -> float:
    """mean over the first quarter of the steps / mean over the last quarter."""
    first, last = quarter_means(profile)
    return first / max(last, 1e-8)


def run_profile(run_dir: str, eval_seed: int = 12345) -> dict:
    loaded = load_run(run_dir)
    trainer = loaded.trainer
    ev = trainer.evaluate(loaded.state, jax.random.PRNGKey(eval_seed))
    actions = np.abs(np.asarray(ev["actions"]))  # [S, T, a]
    T = int(np.asarray(ev["alive"]).astype(bool).sum(axis=1).min())
    profile = actions[:, :T].mean(axis=(0, 2))
    out = {"run_dir": run_dir, "algo": loaded.info["algo"], "env": loaded.info["env"],
           "seeds": len(loaded.info["seeds"]), "profile": profile.tolist(),
           "returns_per_seed": np.asarray(ev["returns"]).mean(axis=1).tolist()}
    if loaded.demos is not None:
        acts = np.abs(np.asarray(loaded.demos.actions))  # [N, T, a]
        n = int(np.min(np.asarray(loaded.demos.lengths)))
        out["expert_profile"] = acts[:, :n].mean(axis=(0, 2)).tolist()
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("runs", nargs="+", help="run directories (experiments.run's run_dir)")
    p.add_argument("--out", default=None, help="PNG path for the plot")
    p.add_argument("--json", default=None, help="JSON path for the profiles")
    args = p.parse_args(argv)
    try:
        profiles = [run_profile(r) for r in args.runs]
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    expert = next((q["expert_profile"] for q in profiles if "expert_profile" in q), None)
    print(f"{'run':<40} {'algo':<16} {'seeds':>5} {'|a| first quarter':>18} {'last quarter':>13} {'ratio':>9}")
    rows = ([("(demos)", "expert", "", np.asarray(expert))] if expert is not None else []) + [
        (q["run_dir"], q["algo"], q["seeds"], np.asarray(q["profile"])) for q in profiles]
    for name, algo, seeds, prof in rows:
        first, last = quarter_means(prof)
        print(f"{name:<40} {algo:<16} {seeds:>5} {first:>18.3f} {last:>13.3f} {front_loading(prof):>9.2f}")
    for q in profiles:
        q["front_loading"] = front_loading(np.asarray(q["profile"]))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"expert_profile": expert, "runs": profiles}, f, indent=1)
    if args.out:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 3.8))
        if expert is not None:
            ax.plot(expert, "k--s", label="expert (demos)")
        for q in profiles:
            ax.plot(q["profile"], marker="o", label=f"{q['algo']} ({q['seeds']} seed{'s' * (q['seeds'] > 1)})")
        ax.set_xlabel("time step")
        ax.set_ylabel("mean |action|")
        ax.set_ylim(0, 1.05)
        ax.set_title(f"{profiles[0]['env']}: action magnitude over an episode")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.out, dpi=120)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
