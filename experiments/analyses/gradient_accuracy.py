"""Appendix D.2: fitting C (Q_hat = r + C_hat) gives a better grad_a Q than fitting Q directly.

    python -m experiments.analyses.gradient_accuracy [epochs=1000] [repeats=5] [out=DIR] [eval_every=10] ...

Set-up (the appendix leaves these open; our choices):
- Driving toy of `envs/driving1d.py`: x' = clip(x + a, 0, 1), the episode ends at x >= 1 (terminal)
  or after HORIZON = 50 steps; r(x, a) = -100 (a - expert(x))^2, expert(x) = 0.1 (1 - x) + 0.1.
- States x ~ U[0, 1] and actions a ~ U[-1, 1] (`A_RANGE`, the environment's whole action space:
  "we uniformly sampled states and actions in this environment"). Over it r spans [-144, 0] and
  grad_a r = -200 (a - expert(x)) spans [-240, 200], while C = Q - r stays within about [-1, 0]:
  the regime of AIL, where the reward carries most of the action dependence. `a_min=0 a_max=0.3`
  (around the expert's 0.1 to 0.2) is the harder case for ARC: there C's jumps (below) are as large
  as r's variation and the two fits end much closer (at 500 epochs grad errors 1.61 vs 1.40).
- True Q of the fixed agent policy a = 0.15 (Listing 1) by rollout from t = 0: first action a, then
  0.15 until the goal or the horizon, gamma = 0.99. A negative a can only push the car back to
  x' = 0 (clip), from where 0.15 reaches the goal in 7 steps, so the horizon (50) never binds; the
  clip makes C flat in a for a < -x (a kink, not a jump). True C = Q - r.
- True grad_a Q by finite differences of the rollout Q with step h = 5e-3. Between jumps, Q is a
  quadratic in a (r is quadratic, and every later state is x + a + 0.15 k), so a central (or
  second-order one-sided) difference is exact up to float rounding. Q jumps where x + a crosses
  a threshold 1 - 0.15 k (one step more or less before the goal): there the derivative is a Dirac
  that no network can fit, so we take the derivative of the smooth piece that holds a: we compare
  the episode lengths at a - 2h .. a + 2h and, when the central stencil straddles a jump, use the
  one-sided three-point stencil on the side whose episode length equals that at a.
- Two MLPs (64, 64, tanh), inputs (x, a) rescaled to [-1, 1], regressed by Adam (lr 1e-3, batch
  256) on the same 4096 samples, with the same initialisation and the same minibatch order: one on
  Q, one on C. One epoch is one pass over the data. The networks are trained once for `epochs`
  epochs and scored every `eval_every` epochs along the way (the appendix retrains for each epoch
  count; scoring a prefix of one run is the same thing for a fixed seed).
- Errors: mean absolute error over a 64 x 64 grid of (x, a), of Q and of grad_a Q; the estimated
  gradient is jax.grad of the network (Q_hat) or the exact grad_a r plus jax.grad of C_hat (r + C_hat).
  Mean and standard deviation over `repeats` seeds (vmapped).

Writes DIR/gradient_accuracy.json and the figures DIR/gradient_accuracy_errors.png (Figure 11) and
DIR/gradient_accuracy_heatmaps.png (Figures 12 and 13, after `heatmap_epoch` epochs).
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import matplotlib
import numpy as np
import optax
from flax import struct

from envs.driving1d import HORIZON, agent_policy, reward_fn, transition

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)

from experiments.args import parse_overrides

X_RANGE = (0.0, 1.0)
A_RANGE = (-1.0, 1.0)
GAMMA = 0.99
FD_STEP = 5e-3

DEFAULTS: dict[str, Any] = {
    "out": "runs/analyses",
    "epochs": 1000,
    "repeats": 5,
    "eval_every": 10,
    "heatmap_epoch": 500,
    "n_data": 4096,
    "batch": 256,
    "lr": 1e-3,
    "width": 64,
    "grid": 64,
    "seed": 0,
    "a_min": A_RANGE[0],
    "a_max": A_RANGE[1],
}




# ----------------------------------------------------------------------------- ground truth


def reward(x: jax.Array, a: jax.Array) -> jax.Array:
    """r(x, a) of the driving toy on flat arrays. x, a: [...] -> [...]."""
    return reward_fn(x[..., None], a[..., None])


def rollout_q(
    x: jax.Array, a: jax.Array, gamma: float = GAMMA, horizon: int = HORIZON
) -> tuple[jax.Array, jax.Array]:
    """Q of the agent policy by rollout: first action a, then agent_policy, until goal or horizon.

    x, a: [B]. Returns (q [B], episode length in steps [B] int).
    """

    def step(carry: tuple[jax.Array, ...], t: jax.Array) -> tuple[tuple[jax.Array, ...], None]:
        pos, q, alive, length = carry
        action = jnp.where(t == 0, a, agent_policy(pos[:, None])[:, 0])
        q = q + jnp.where(alive, gamma**t * reward(pos, action), 0.0)
        next_pos, at_goal = transition(pos, action)
        length = length + alive.astype(jnp.int32)
        return (next_pos, q, alive & ~at_goal, length), None

    init = (x, jnp.zeros_like(x), jnp.ones_like(x, dtype=bool), jnp.zeros_like(x, dtype=jnp.int32))
    (_, q, _, length), _ = jax.lax.scan(step, init, jnp.arange(horizon))
    return q, length


def true_grad_a(x: jax.Array, a: jax.Array, h: float = FD_STEP, gamma: float = GAMMA) -> jax.Array:
    """d/da of the rollout Q by finite differences, on the smooth piece that holds a. x, a: [B] -> [B].

    Central difference where a - h .. a + h has one episode length; otherwise the three-point
    one-sided stencil on the side whose episode length matches that at a (jumps are >= 0.15 apart
    in a, so one side always qualifies when 4h < 0.15).
    """
    offsets = jnp.arange(-2, 3) * h  # a - 2h, a - h, a, a + h, a + 2h
    q, length = jax.vmap(lambda d: rollout_q(x, a + d, gamma))(offsets)  # [5, B] each
    central = (q[3] - q[1]) / (2 * h)
    forward = (-3 * q[2] + 4 * q[3] - q[4]) / (2 * h)
    backward = (3 * q[2] - 4 * q[1] + q[0]) / (2 * h)
    central_ok = (length[1] == length[2]) & (length[3] == length[2])
    forward_ok = (length[3] == length[2]) & (length[4] == length[2])
    return jnp.where(central_ok, central, jnp.where(forward_ok, forward, backward))


# ----------------------------------------------------------------------------- networks and training


class MLP(nn.Module):
    """Scalar regressor of (x, a): inputs rescaled to [-1, 1], tanh hidden layers."""

    hidden: Sequence[int] = (64, 64)
    a_range: tuple[float, float] = A_RANGE

    @nn.compact
    def __call__(self, x: jax.Array, a: jax.Array) -> jax.Array:
        """x, a: [...] -> [...]."""
        lo = jnp.array([X_RANGE[0], self.a_range[0]])
        hi = jnp.array([X_RANGE[1], self.a_range[1]])
        h = 2.0 * (jnp.stack([x, a], axis=-1) - lo) / (hi - lo) - 1.0
        for width in self.hidden:
            h = nn.tanh(nn.Dense(width)(h))
        return nn.Dense(1)(h)[..., 0]


@struct.dataclass
class FitState:
    """Both regressions of one repeat: same init, same minibatches, different targets."""

    params_q: Any
    params_c: Any
    opt_q: Any
    opt_c: Any
    rng: jax.Array
    epoch: jax.Array


@struct.dataclass
class Dataset:
    """Training samples. Every field: [N]."""

    x: jax.Array
    a: jax.Array
    q: jax.Array
    c: jax.Array


def make_dataset(rng: jax.Array, n: int, a_range: tuple[float, float] = A_RANGE) -> Dataset:
    """n uniform (x, a) samples with their rollout Q and C = Q - r."""
    rx, ra = jax.random.split(rng)
    x = jax.random.uniform(rx, (n,), minval=X_RANGE[0], maxval=X_RANGE[1])
    a = jax.random.uniform(ra, (n,), minval=a_range[0], maxval=a_range[1])
    q, _ = rollout_q(x, a)
    return Dataset(x=x, a=a, q=q, c=q - reward(x, a))


def make_fit(net: MLP, optimizer: optax.GradientTransformation, batch: int):
    """Returns (init(rng) -> FitState, run_epochs(state, data, n_epochs) -> FitState)."""

    def init(rng: jax.Array) -> FitState:
        init_rng, rng = jax.random.split(rng)
        params = net.init(init_rng, jnp.zeros(()), jnp.zeros(()))
        # The same initial parameters for both networks: the comparison is paired.
        return FitState(params, params, optimizer.init(params), optimizer.init(params), rng, jnp.array(0))

    def mse(params: Any, x: jax.Array, a: jax.Array, target: jax.Array) -> jax.Array:
        return jnp.mean(jnp.square(net.apply(params, x, a) - target))

    def sgd_step(state: FitState, batch_data: Dataset) -> tuple[FitState, None]:
        grad_q = jax.grad(mse)(state.params_q, batch_data.x, batch_data.a, batch_data.q)
        grad_c = jax.grad(mse)(state.params_c, batch_data.x, batch_data.a, batch_data.c)
        upd_q, opt_q = optimizer.update(grad_q, state.opt_q, state.params_q)
        upd_c, opt_c = optimizer.update(grad_c, state.opt_c, state.params_c)
        return state.replace(
            params_q=optax.apply_updates(state.params_q, upd_q),
            params_c=optax.apply_updates(state.params_c, upd_c),
            opt_q=opt_q,
            opt_c=opt_c,
        ), None

    def epoch(state: FitState, data: Dataset) -> FitState:
        rng, perm_rng = jax.random.split(state.rng)
        n_batches = data.x.shape[0] // batch
        perm = jax.random.permutation(perm_rng, data.x.shape[0])[: n_batches * batch]
        batches = jax.tree.map(lambda v: v[perm].reshape(n_batches, batch), data)
        state, _ = jax.lax.scan(sgd_step, state.replace(rng=rng), batches)
        return state.replace(epoch=state.epoch + 1)

    def run_epochs(state: FitState, data: Dataset, n_epochs: int | jax.Array) -> FitState:
        return jax.lax.fori_loop(0, n_epochs, lambda _, s: epoch(s, data), state)

    return init, run_epochs


def estimates(net: MLP, state: FitState, x: jax.Array, a: jax.Array) -> dict[str, jax.Array]:
    """Q and grad_a Q of both estimators at points x, a: [B]. Returns dict of [B] arrays."""

    def q_direct(xi: jax.Array, ai: jax.Array) -> jax.Array:
        return net.apply(state.params_q, xi, ai)

    def q_decomposed(xi: jax.Array, ai: jax.Array) -> jax.Array:
        # jax.grad of this gives grad_a r exactly (r is a known function) plus grad_a C_hat.
        return reward(xi, ai) + net.apply(state.params_c, xi, ai)

    grad = lambda f: jax.vmap(jax.grad(f, argnums=1))(x, a)
    return {
        "q_hat": q_direct(x, a),
        "r_plus_c_hat": q_decomposed(x, a),
        "grad_q_hat": grad(q_direct),
        "grad_r_plus_c_hat": grad(q_decomposed),
        "grad_c_hat": grad(lambda xi, ai: net.apply(state.params_c, xi, ai)),
    }


def errors(est: dict[str, jax.Array], q_true: jax.Array, grad_true: jax.Array) -> dict[str, jax.Array]:
    """Mean absolute errors of both estimators. Arrays [B] -> scalars."""
    return {
        "q_err_q_hat": jnp.mean(jnp.abs(est["q_hat"] - q_true)),
        "q_err_r_plus_c_hat": jnp.mean(jnp.abs(est["r_plus_c_hat"] - q_true)),
        "grad_err_q_hat": jnp.mean(jnp.abs(est["grad_q_hat"] - grad_true)),
        "grad_err_r_plus_c_hat": jnp.mean(jnp.abs(est["grad_r_plus_c_hat"] - grad_true)),
    }


def eval_grid(n: int, a_range: tuple[float, float] = A_RANGE) -> tuple[jax.Array, jax.Array]:
    """Cell centres of an n x n grid over X_RANGE x a_range; returns (x, a), each [n, n] (rows: a)."""
    xs = X_RANGE[0] + (jnp.arange(n) + 0.5) / n * (X_RANGE[1] - X_RANGE[0])
    as_ = a_range[0] + (jnp.arange(n) + 0.5) / n * (a_range[1] - a_range[0])
    a, x = jnp.meshgrid(as_, xs, indexing="ij")
    return x, a


def run_gradient_accuracy(
    epochs: int = 1000,
    repeats: int = 5,
    eval_every: int = 10,
    heatmap_epoch: int = 500,
    n_data: int = 4096,
    batch: int = 256,
    lr: float = 1e-3,
    width: int = 64,
    grid: int = 64,
    seed: int = 0,
    a_min: float = A_RANGE[0],
    a_max: float = A_RANGE[1],
) -> dict[str, Any]:
    """Fit Q and C for `epochs` epochs in `repeats` vmapped seeds, scoring every `eval_every` epochs.

    Returns a dict with "epochs" [T], per-metric "curves" [repeats, T] (numpy), the grid truth and the
    repeat-0 estimates at `heatmap_epoch` (clipped to `epochs`), each [grid, grid].
    """
    a_range = (a_min, a_max)
    net = MLP(hidden=(width, width), a_range=a_range)
    init, run_epochs = make_fit(net, optax.adam(lr), batch)
    data_rng, seeds_rng = jax.random.split(jax.random.PRNGKey(seed))
    data = make_dataset(data_rng, n_data, a_range)
    gx, ga = eval_grid(grid, a_range)
    x_flat, a_flat = gx.ravel(), ga.ravel()
    q_true, _ = rollout_q(x_flat, a_flat)
    grad_true = true_grad_a(x_flat, a_flat)

    states = jax.vmap(init)(jax.random.split(seeds_rng, repeats))
    # The epoch count is a traced argument (fori_loop becomes a while_loop), so one compilation serves
    # every chunk length.
    advance = jax.jit(jax.vmap(lambda s, n: run_epochs(s, data, n), in_axes=(0, None)))
    score = jax.jit(jax.vmap(lambda s: errors(estimates(net, s, x_flat, a_flat), q_true, grad_true)))

    heatmap_epoch = min(heatmap_epoch, epochs)
    checkpoints = sorted(set(range(0, epochs + 1, eval_every)) | {heatmap_epoch, epochs})
    curves, heatmap_state, done = [], None, 0
    for target in checkpoints:
        states = advance(states, jnp.asarray(target - done))
        done = target
        curves.append(score(states))
        if done == heatmap_epoch:
            heatmap_state = states
    first = jax.tree.map(lambda v: v[0], heatmap_state)
    est = estimates(net, first, x_flat, a_flat)
    to_grid = lambda v: np.asarray(v).reshape(grid, grid)
    return {
        "epochs": np.asarray(checkpoints),
        "curves": {k: np.stack([np.asarray(c[k]) for c in curves], axis=1) for k in curves[0]},
        "heatmap_epoch": heatmap_epoch,
        "a_range": a_range,
        "grid_x": to_grid(gx),
        "grid_a": to_grid(ga),
        "q_true": to_grid(q_true),
        "grad_true": to_grid(grad_true),
        **{k: to_grid(v) for k, v in est.items()},
    }


# ----------------------------------------------------------------------------- outputs


def summarise(result: dict[str, Any], config: dict[str, Any]) -> dict[str, Any]:
    """JSON-ready curves (mean, std, per repeat) and the errors at the heatmap epoch."""
    epochs = result["epochs"]
    at = int(np.searchsorted(epochs, result["heatmap_epoch"]))
    curves = {
        k: {"mean": v.mean(0).tolist(), "std": v.std(0).tolist(), "per_repeat": v.tolist()}
        for k, v in result["curves"].items()
    }
    return {
        "config": config,
        "setup": {
            "x_range": X_RANGE,
            "a_range": result["a_range"],
            "gamma": GAMMA,
            "horizon": HORIZON,
            "agent_action": 0.15,
            "fd_step": FD_STEP,
            "error": "mean absolute error on the grid",
        },
        "epochs": epochs.tolist(),
        "curves": curves,
        "at_heatmap_epoch": {
            "epoch": int(epochs[at]),
            **{
                k: {"mean": float(v[:, at].mean()), "std": float(v[:, at].std())}
                for k, v in result["curves"].items()
            },
        },
        "final": {
            k: {"mean": float(v[:, -1].mean()), "std": float(v[:, -1].std())}
            for k, v in result["curves"].items()
        },
    }


def plot_errors(result: dict[str, Any], path: str) -> None:
    """Figure 11: errors in Q and in grad_a Q vs epochs, mean +- std over repeats."""
    epochs = result["epochs"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, kind, title in (
        (axes[0], "q_err", "(a) error in $Q$"),
        (axes[1], "grad_err", "(b) error in $\\nabla_a Q$"),
    ):
        for method, label, colour in (
            ("q_hat", "fit $Q$", "tab:red"),
            ("r_plus_c_hat", "$r$ + fit $C$", "tab:blue"),
        ):
            v = result["curves"][f"{kind}_{method}"]
            mean, std = v.mean(0), v.std(0)
            ax.plot(epochs, mean, color=colour, label=label)
            ax.fill_between(epochs, np.maximum(mean - std, 1e-4), mean + std, color=colour, alpha=0.25)
        ax.set_yscale("log")
        ax.set_xlabel("epochs")
        ax.set_ylabel("mean absolute error")
        ax.set_title(title)
        ax.grid(alpha=0.3, which="both")
        ax.legend()
    n = result["curves"]["q_err_q_hat"].shape[0]
    fig.suptitle(f"1D driving toy, agent a = 0.15: fitting Q vs fitting C (mean $\\pm$ std over {n} repeats)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_heatmaps(result: dict[str, Any], path: str) -> None:
    """Figures 12 and 13: true / fitted-Q / r + fitted-C values of Q (top) and grad_a Q (middle).

    The bottom row shows what the reward's gradient hides at this scale: the true grad_a C and the
    gradient error of each estimator, on one symmetric colour scale.
    """
    extent = (X_RANGE[0], X_RANGE[1], *result["a_range"])
    epoch = result["heatmap_epoch"]
    grad_c_true = result["grad_true"] - (result["grad_r_plus_c_hat"] - result["grad_c_hat"])
    panels = (
        (
            ("Q: true", result["q_true"]),
            ("Q: fit $Q$", result["q_hat"]),
            ("Q: $r$ + fit $C$", result["r_plus_c_hat"]),
        ),
        (
            ("$\\nabla_a Q$: true", result["grad_true"]),
            ("$\\nabla_a Q$: fit $Q$", result["grad_q_hat"]),
            ("$\\nabla_a Q$: $r$ + fit $C$", result["grad_r_plus_c_hat"]),
        ),
        (
            ("true $\\nabla_a C$ (= $\\nabla_a Q - \\nabla_a r$)", grad_c_true),
            ("gradient error, fit $Q$", result["grad_q_hat"] - result["grad_true"]),
            ("gradient error, $r$ + fit $C$", result["grad_r_plus_c_hat"] - result["grad_true"]),
        ),
    )
    fig, axes = plt.subplots(3, 3, figsize=(14, 11))
    err_scale = np.percentile(np.abs(panels[2][1][1]), 99)
    for row, cells in enumerate(panels):
        truth = cells[0][1]
        for col, (title, values) in enumerate(cells):
            if row < 2:
                cmap, vmin, vmax = (
                    ("viridis" if row == 0 else "coolwarm"),
                    np.percentile(truth, 1),
                    np.percentile(truth, 99),
                )
                suffix = (
                    ""
                    if col == 0
                    else f" ({epoch} ep.)\nmean abs error {np.mean(np.abs(values - truth)):.3f}"
                )
            else:
                cmap, vmin, vmax = "PuOr", -err_scale, err_scale
                suffix = "" if col == 0 else f" ({epoch} ep.)\nmean abs {np.mean(np.abs(values)):.3f}"
            ax = axes[row, col]
            im = ax.imshow(
                values, origin="lower", extent=extent, aspect="auto", cmap=cmap, vmin=vmin, vmax=vmax
            )
            ax.set_title(title + suffix, fontsize=10)
            ax.set_xlabel("state x")
            ax.set_ylabel("action a")
            fig.colorbar(im, ax=ax)
    fig.suptitle("True and estimated Q and $\\nabla_a Q$ (repeat 0); C jumps where x + a crosses 1 - 0.15 k")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: list[str]) -> dict[str, Any]:
    config = parse_overrides(argv, DEFAULTS)
    out = config["out"]
    os.makedirs(out, exist_ok=True)
    start = time.time()
    kwargs = {k: v for k, v in config.items() if k != "out"}
    result = run_gradient_accuracy(**kwargs)
    summary = summarise(result, config)
    summary["wall_s"] = time.time() - start
    with open(os.path.join(out, "gradient_accuracy.json"), "w") as f:
        json.dump(summary, f, indent=1)
    plot_errors(result, os.path.join(out, "gradient_accuracy_errors.png"))
    plot_heatmaps(result, os.path.join(out, "gradient_accuracy_heatmaps.png"))
    at_epoch = summary["at_heatmap_epoch"]["epoch"]
    for label, block in ((f"at epoch {at_epoch}", summary["at_heatmap_epoch"]), ("final", summary["final"])):
        for kind, name in (("q_err", "Q error   "), ("grad_err", "grad error")):
            fit_q, fit_c = block[f"{kind}_q_hat"], block[f"{kind}_r_plus_c_hat"]
            print(
                f"{label}: {name} fit-Q {fit_q['mean']:.4f} +- {fit_q['std']:.4f}, "
                f"r+fit-C {fit_c['mean']:.4f} +- {fit_c['std']:.4f}"
            )
    print(f"wrote {out}/gradient_accuracy.json and 2 PNGs in {summary['wall_s']:.1f} s")
    return summary


if __name__ == "__main__":
    main(sys.argv[1:])
