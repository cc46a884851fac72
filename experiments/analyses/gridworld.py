"""Policy iteration with C and with Q on the 4x4 grid world of appendix E.1 (the paper's Figure 2).

    python -m experiments.analyses.gridworld [out=DIR] [gamma=0.9] [size=4]

Writes DIR/gridworld.json (for each method: final policy as a grid of moves, improvement steps,
evaluation sweeps, the state x action table and the greedy-action value grid) and DIR/gridworld.png
(optimal policy, immediate reward of the policy, C*, Q*). Default DIR: runs/analyses/.
"""

from __future__ import annotations

import json
import os
import sys
from typing import Any

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np

from arc_jax.tabular import (
    ARROWS,
    MOVES,
    PIResult,
    TabularMDP,
    greedy_values,
    make_gridworld,
    policy_iteration,
)

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)

from experiments.args import parse_overrides

DEFAULTS: dict[str, Any] = {"out": "runs/analyses", "gamma": 0.9, "size": 4}




def run_gridworld(size: int = 4, gamma: float = 0.9) -> tuple[TabularMDP, int, int, dict[str, PIResult]]:
    """Both policy iterations on the grid world. Returns (mdp, start, goal, {"c": ..., "q": ...})."""
    mdp, start, goal = make_gridworld(size, gamma)
    solve = jax.jit(policy_iteration, static_argnames=("method",))
    return mdp, start, goal, {method: solve(mdp, method=method) for method in ("c", "q")}


def policy_grid(policy: jax.Array, terminal: jax.Array, size: int) -> list[list[str]]:
    """[S] actions -> size x size grid of move letters, 'G' at terminal states."""
    pairs = zip(np.asarray(policy), np.asarray(terminal), strict=True)
    letters = [("G" if bool(t) else MOVES[int(a)]) for a, t in pairs]
    return [letters[row * size : (row + 1) * size] for row in range(size)]


def summarise(mdp: TabularMDP, results: dict[str, PIResult], start: int, size: int) -> dict[str, Any]:
    """JSON-ready summary of both runs, with the checks of SPEC section 5."""
    summary: dict[str, Any] = {"gamma": mdp.gamma, "size": size, "moves": list(MOVES), "methods": {}}
    for method, res in results.items():
        table = np.asarray(res.values)
        policy_values = np.asarray(greedy_values(res.values, res.policy)).reshape(size, size)
        summary["methods"][method] = {
            "policy": policy_grid(res.policy, mdp.terminal, size),
            "improvement_steps": int(res.improvement_steps),
            "eval_sweeps": int(res.eval_sweeps),
            "table_name": f"{method.upper()}*",
            "table": np.round(table.astype(np.float64), 7).tolist(),  # [S, A], columns in `moves` order
            "greedy_value_grid": np.round(policy_values.astype(np.float64), 7).tolist(),
        }
    c_res, q_res = results["c"], results["q"]
    reward_grid = greedy_values(mdp.reward, c_res.policy)
    summary["reward_of_policy_grid"] = np.asarray(reward_grid).reshape(size, size).tolist()
    summary["checks"] = {
        "same_policy": bool(jnp.all(c_res.policy == q_res.policy)),
        "max_abs_q_minus_r_plus_c": float(jnp.max(jnp.abs(q_res.values - (mdp.reward + c_res.values)))),
        "q_start_best": float(jnp.max(q_res.values[start])),
        "gamma_pow_5": mdp.gamma**5,
    }
    return summary


def _value_panel(ax: plt.Axes, grid: np.ndarray, title: str, terminal: np.ndarray, fmt: str) -> None:
    """Heatmap with the value written in each cell; terminal cells marked G."""
    size = grid.shape[0]
    ax.imshow(grid, cmap="viridis", vmin=0.0, vmax=1.0)
    for row in range(size):
        for col in range(size):
            if terminal[row, col]:
                ax.text(col, row, "G", ha="center", va="center", color="white", fontsize=14, weight="bold")
            else:
                value = grid[row, col]
                colour = "black" if value > 0.6 else "white"
                ax.text(col, row, format(value, fmt), ha="center", va="center", color=colour, fontsize=11)
    ax.set_title(title)
    ax.set_xticks([])
    ax.set_yticks([])


def plot_gridworld(summary: dict[str, Any], path: str) -> None:
    """The four panels of Figure 2: policy, r(s, pi*(s)), C*(s, pi*(s)), Q*(s, pi*(s))."""
    size = summary["size"]
    policy = summary["methods"]["c"]["policy"]
    terminal = np.array([[cell == "G" for cell in row] for row in policy])
    fig, axes = plt.subplots(1, 4, figsize=(15, 4.2))
    ax = axes[0]
    ax.imshow(np.where(terminal, 1.0, 0.0), cmap="Greys", vmin=0.0, vmax=2.0)
    for row in range(size):
        for col in range(size):
            cell = policy[row][col]
            label = "G" if cell == "G" else ARROWS[cell]
            ax.text(col, row, label, ha="center", va="center", fontsize=20)
    ax.text(-0.45, -0.45, "start", ha="left", va="top", fontsize=9, color="tab:red")
    # Cell borders: the arrows alone do not show the grid.
    ax.set_xticks(np.arange(-0.5, size, 1.0), minor=True)
    ax.set_yticks(np.arange(-0.5, size, 1.0), minor=True)
    ax.grid(which="minor", color="black", linewidth=0.8)
    ax.tick_params(which="minor", length=0)
    ax.set_title("(a) optimal policy $\\pi^*$ (C and Q agree)")
    ax.set_xticks([])
    ax.set_yticks([])
    _value_panel(
        axes[1],
        np.array(summary["reward_of_policy_grid"]),
        "(b) immediate reward $r(s, \\pi^*(s))$",
        terminal,
        ".0f",
    )
    _value_panel(
        axes[2],
        np.array(summary["methods"]["c"]["greedy_value_grid"]),
        "(c) $C^*(s, \\pi^*(s))$, PI with C",
        terminal,
        ".3f",
    )
    _value_panel(
        axes[3],
        np.array(summary["methods"]["q"]["greedy_value_grid"]),
        "(d) $Q^*(s, \\pi^*(s))$, PI with Q",
        terminal,
        ".3f",
    )
    fig.suptitle(f"Grid world, $\\gamma$ = {summary['gamma']}: $Q^* = r + C^*$", y=0.98)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str]) -> dict[str, Any]:
    config = parse_overrides(argv, DEFAULTS)
    os.makedirs(config["out"], exist_ok=True)
    mdp, start, _, results = run_gridworld(config["size"], config["gamma"])
    summary = summarise(mdp, results, start, config["size"])
    with open(os.path.join(config["out"], "gridworld.json"), "w") as f:
        json.dump(summary, f, indent=1)
    plot_gridworld(summary, os.path.join(config["out"], "gridworld.png"))
    for method in ("c", "q"):
        m = summary["methods"][method]
        print(
            f"PI with {method.upper()}: {m['improvement_steps']} improvement steps, "
            f"{m['eval_sweeps']} evaluation sweeps; policy rows: {[''.join(r) for r in m['policy']]}"
        )
    checks = summary["checks"]
    print(
        f"same policy: {checks['same_policy']}; "
        f"max |Q* - (r + C*)| = {checks['max_abs_q_minus_r_plus_c']:.2e}; "
        f"Q*(start, best) = {checks['q_start_best']:.6f} (gamma^5 = {checks['gamma_pow_5']:.6f})"
    )
    print(f"wrote {config['out']}/gridworld.json and gridworld.png")
    return summary


if __name__ == "__main__":
    main(sys.argv[1:])
