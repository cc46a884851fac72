"""Reading finished run directories back: the paper-style table and the learning curves.

A finished run directory holds results.json (the final summary) and metrics.jsonl (one line per
evaluation); see arc_jax.runs. Nothing here imports jax, so tables and plots build anywhere.
"""

from __future__ import annotations

import os

import numpy as np

from arc_jax.runs import read_metrics, read_results

PAPER_ORDER = (
    "arc_f_max_rkl", "f_max_rkl", "naive_diff_f_max_rkl", "arc_gail", "gail", "naive_diff_gail", "bc",
)


def paper_rank(result: dict) -> int:
    """Sort key: the paper's row order (ARC, standard, Naive-Diff per family, then BC)."""
    return PAPER_ORDER.index(result["algo"]) if result["algo"] in PAPER_ORDER else len(PAPER_ORDER)


def load_results(run_dir: str) -> dict:
    """The run's results.json, with `run_dir` added; ValueError if the run has not finished."""
    return read_results(run_dir)


def pool_results(results: list[dict]) -> list[dict]:
    """One result per (env, algo, config, env steps): runs of the same setting with other seeds are
    merged, so seeds added later (`seeds=[3,4]`) join the row of the first run's seeds.

    Runs of one algorithm with different configs stay separate rows. A seed that two runs of the
    same setting both hold is an error (the row would count it twice)."""
    pooled: dict[tuple, dict] = {}
    for r in results:
        key = (r["env"], r["algo"], r.get("config_hash"), r["total_env_steps"])
        if key not in pooled:
            pooled[key] = {**r, "seeds": list(r["seeds"]), "eval_returns_per_seed": list(r["eval_returns_per_seed"])}
            continue
        row = pooled[key]
        twice = sorted(set(row["seeds"]) & set(r["seeds"]))
        if twice:
            raise ValueError(f"two runs of {r['algo']} on {r['env']} with config {r.get('config_hash')} both hold "
                             f"seed(s) {twice}; give each seed once")
        row["seeds"] += list(r["seeds"])
        row["eval_returns_per_seed"] += list(r["eval_returns_per_seed"])
    for row in pooled.values():
        per_seed = np.asarray(row["eval_returns_per_seed"], dtype=np.float64)
        row["eval_return_mean"], row["eval_return_std"] = float(per_seed.mean()), float(per_seed.std())
    rows = list(pooled.values())
    names = [r["algo"] for r in rows]
    for r in rows:  # one algorithm under two configs: name each row by its config
        if names.count(r["algo"]) > 1:
            r["label"] = f"{r['algo']} ({r.get('config_hash')})"
    return rows


def results_table(results: list[dict]) -> str:
    """A markdown table in the layout of the paper's: mean ± std over seeds, expert row, ranks."""
    if not results:
        return "(no results)"
    env = results[0]["env"]
    ranked = sorted(results, key=lambda r: -r["eval_return_mean"])
    rank = {id(r): i + 1 for i, r in enumerate(ranked)}
    last = "last_k" in results[0]
    head = f"| method | {env} | rank |" + (f" last {results[0]['last_k']} evaluations |" if last else "")
    lines = [head + " seeds | env steps |", "| --- " * (6 if last else 5) + "|"]
    expert = next((r for r in results if r.get("expert_return_mean") is not None), None)
    if expert is not None:
        lines.append(
            f"| expert | {expert['expert_return_mean']:.2f} ± {expert.get('expert_return_std') or 0.0:.2f} | | | |"
            + (" |" if last else "")
        )
    for r in results:
        name = r.get("label", r["algo"])
        recent = f" {r['last_k_mean']:.2f} ± {r['last_k_std']:.2f} |" if last else ""
        lines.append(
            f"| {name} | {r['eval_return_mean']:.2f} ± {r['eval_return_std']:.2f} | {rank[id(r)]} |{recent} "
            f"{len(r['seeds'])} | {r['total_env_steps']} |"
        )
    return "\n".join(lines)


def _setting(r: dict) -> tuple:
    return (r["env"], r["algo"], r.get("config_hash"), r["total_env_steps"])


def _row_evaluations(row: dict, results: list[dict]) -> tuple[str, list[int], np.ndarray]:
    """A pooled row's evaluations: (x key, the evaluation points all its runs share, returns
    [points, seeds of the row]). Env steps are the x axis, gradient steps for BC (no env steps)."""
    members = [r for r in results if _setting(r) == _setting(row)]
    x_key = "gradient_steps" if row["algo"] == "bc" else "env_steps"
    per_run = []
    for r in members:
        lines = read_metrics(r["run_dir"])
        per_run.append({int(m[x_key]): m["eval_returns_per_seed"] for m in lines})
    shared = sorted(set.intersection(*(set(p) for p in per_run)))
    returns = np.array([sum((p[x] for p in per_run), []) for x in shared], dtype=np.float64).reshape(
        len(shared), -1)
    return x_key, shared, returns


def learning_curves(results: list[dict]) -> dict[str, list[dict]]:
    """Per env, one curve per row of the table (the same pooling as `pool_results`): the evaluations'
    true return against env steps (gradient steps for BC), mean and std over all the row's seeds.

    results: `load_results` of each run. Runs pooled into one row contribute their seeds at the
    evaluation points they share. Returns {env: [{"label", "algo", "x_key", "x": [n], "mean": [n],
    "std": [n], "seeds", "expert_return_mean"}]}, rows in the paper's order."""
    curves: dict[str, list[dict]] = {}
    for row in sorted(pool_results(results), key=paper_rank):
        x_key, shared, returns = _row_evaluations(row, results)
        curves.setdefault(row["env"], []).append({
            "label": row.get("label", row["algo"]), "algo": row["algo"], "x_key": x_key,
            "x": shared, "mean": returns.mean(axis=1).tolist() if shared else [],
            "std": returns.std(axis=1).tolist() if shared else [], "seeds": len(row["seeds"]),
            "expert_return_mean": row.get("expert_return_mean"),
        })
    return curves


def add_last_evaluations(rows: list[dict], results: list[dict], k: int) -> list[dict]:
    """Each pooled row with "last_k_mean" / "last_k_std": every seed's return averaged over the
    last k evaluations its runs share, then mean and std over the row's seeds. Less swayed by one
    evaluation's luck than the final return. ValueError when a row's runs share fewer than k."""
    if k < 1:
        raise ValueError(f"--last needs a positive number of evaluations, got {k}")
    for row in rows:
        _, shared, returns = _row_evaluations(row, results)
        if len(shared) < k:
            raise ValueError(f"--last {k}: the runs of {row.get('label', row['algo'])} on {row['env']} share "
                             f"{len(shared)} evaluations; give at most {len(shared)}")
        per_seed = returns[-k:].mean(axis=0)
        row["last_k"], row["last_k_mean"], row["last_k_std"] = k, float(per_seed.mean()), float(per_seed.std())
    return rows


def plot_curves(curves: dict[str, list[dict]], path: str) -> list[str]:
    """One figure per env: each row's mean return ± std over seeds against env steps; BC (trained
    on no env steps) as a dotted line at its final return; the expert dashed. With several envs the
    files are named <path stem>-<env>.png. Returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    stem, ext = os.path.splitext(path)
    for env, rows in curves.items():
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for c in rows:
            label = f"{c['label']} ({c['seeds']} seeds)"
            if c["x_key"] != "env_steps":
                if c["mean"]:
                    ax.axhline(c["mean"][-1], linestyle=":", color="grey", label=f"{label}, final")
                continue
            x, mean, std = np.asarray(c["x"]), np.asarray(c["mean"]), np.asarray(c["std"])
            (line,) = ax.plot(x, mean, marker=".", label=label)
            ax.fill_between(x, mean - std, mean + std, alpha=0.15, color=line.get_color())
        expert = next((c["expert_return_mean"] for c in rows if c["expert_return_mean"] is not None), None)
        if expert is not None:
            ax.axhline(expert, color="k", linestyle="--", label="expert")
        ax.set_xlabel("env steps")
        ax.set_ylabel("true return (deterministic policy)")
        ax.set_title(f"{env}: mean ± std over seeds")
        ax.legend(fontsize=8)
        fig.tight_layout()
        out = path if len(curves) == 1 else f"{stem}-{env}{ext}"
        fig.savefig(out, dpi=120)
        plt.close(fig)
        written.append(out)
    return written


def plot_run(run_dir: str, env: str, algo: str, family: str, history: list[dict], last_eval: dict,
             expert_return_mean: float | None, demos=None) -> None:
    """One run's figures: curves.png (the evaluations, mean ± std over seeds) and, for the Fetch
    tasks, actions.png (|action| over seed 0's first evaluation episode, beside the expert's)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x_key = "gradient_steps" if algo == "bc" else "env_steps"
    xs = np.array([h[x_key] for h in history])
    ys = np.array([h["eval_returns_per_seed"] for h in history])
    fig, ax = plt.subplots(figsize=(6, 4))
    if len(xs):
        mean, std = ys.mean(axis=1), ys.std(axis=1)
        ax.plot(xs, mean, label=f"{algo} (mean of {ys.shape[1]} seeds)")
        ax.fill_between(xs, mean - std, mean + std, alpha=0.25, label="± std over seeds")
    if expert_return_mean is not None:
        ax.axhline(expert_return_mean, color="k", linestyle="--", label="expert")
    ax.set_xlabel(x_key.replace("_", " "))
    ax.set_ylabel("true return (deterministic policy)")
    ax.set_title(f"{env}: {algo}")
    ax.legend()
    fig.tight_layout()
    fig.savefig(os.path.join(run_dir, "curves.png"), dpi=120)
    plt.close(fig)

    if family == "fetch":
        actions = np.abs(np.asarray(last_eval["actions"])[0])  # seed 0, episode 0: [T, a]
        expert = np.abs(demos.actions[0][: demos.lengths[0]]) if demos is not None else None
        fig, axes = plt.subplots(1, actions.shape[1], figsize=(5 * actions.shape[1], 3.5), squeeze=False)
        for d, ax in enumerate(axes[0]):
            ax.plot(np.arange(len(actions)), actions[:, d], marker="o", label=algo)
            if expert is not None:
                ax.plot(np.arange(len(expert)), expert[:, d], marker="s", linestyle="--", label="expert")
            ax.set_xlabel("time step")
            ax.set_ylabel(f"|action[{d}]|")
            ax.set_ylim(0, 1.05)
            ax.legend()
        fig.suptitle(f"{env}: action magnitude over one episode")
        fig.tight_layout()
        fig.savefig(os.path.join(run_dir, "actions.png"), dpi=120)
        plt.close(fig)
