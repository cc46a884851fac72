"""Appendix A.1, Theorem 2 (Figure 7): an accurate approximation can have an arbitrarily wrong gradient.

    python -m experiments.analyses.theorem2 [out=DIR] [eps=0.05] [big_d=5.0] [x0=0.5]

f(x) = sin(2 x) + x^2 / 2 on A = [-2, 2] (any differentiable f works), and
f_hat(x) = f(x) + eps sin(b (x - x0)) with b = 2 D / eps. On a dense grid we check
max |f_hat - f| <= eps (Eq. 14), and with jax.grad that |f_hat'(x0) - f'(x0)| = eps b = 2 D > D
(Eq. 15). A table over several (eps, D) shows the two do not trade off: shrinking eps keeps the
gradient error at 2 D. Writes DIR/theorem2.json and DIR/theorem2.png.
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

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)

from experiments.args import parse_overrides

DOMAIN = (-2.0, 2.0)
FLOAT_TOL = 1e-6
DEFAULTS: dict[str, Any] = {"out": "runs/analyses", "eps": 0.05, "big_d": 5.0, "x0": 0.5, "n_grid": 400_001}




def f(x: jax.Array) -> jax.Array:
    """The function being approximated. x: [...] -> [...]."""
    return jnp.sin(2.0 * x) + 0.5 * x**2


def f_hat(x: jax.Array, eps: float, big_d: float, x0: float) -> jax.Array:
    """The proof's approximation f + eps sin(b (x - x0)), b = 2 D / eps. x: [...] -> [...]."""
    b = 2.0 * big_d / eps
    return f(x) + eps * jnp.sin(b * (x - x0))


def check_theorem2(eps: float, big_d: float, x0: float, n_grid: int = 400_001) -> dict[str, float]:
    """Value error on a dense grid of DOMAIN and gradient error at x0 (jax.grad) for one (eps, D).

    The grid spacing must resolve the wiggle (period 2 pi eps / (2 D)); with the defaults there are
    about 100 points per period, so the sampled maximum is within 0.1% of the true supremum eps.
    """
    xs = jnp.linspace(*DOMAIN, n_grid)
    # The difference is formed from the two functions as a user would see them, not from the sine.
    value_err = jnp.abs(f_hat(xs, eps, big_d, x0) - f(xs))
    grad_f = jax.vmap(jax.grad(f))
    grad_f_hat = jax.vmap(jax.grad(lambda x: f_hat(x, eps, big_d, x0)))
    grad_err = jnp.abs(grad_f_hat(xs) - grad_f(xs))
    grad_err_x0 = jnp.abs(jax.grad(lambda x: f_hat(x, eps, big_d, x0))(x0) - jax.grad(f)(x0))
    return {
        "eps": eps,
        "big_d": big_d,
        "b": 2.0 * big_d / eps,
        "max_value_error": float(jnp.max(value_err)),
        "grad_error_at_x0": float(grad_err_x0),
        "max_grad_error_on_grid": float(jnp.max(grad_err)),
        "two_d": 2.0 * big_d,
        # float32 rounding of f (|f| <= 3 on DOMAIN) adds up to ~3e-7 to the difference.
        "bound_holds": bool(jnp.max(value_err) <= eps + FLOAT_TOL),
    }


def plot_theorem2(eps: float, big_d: float, x0: float, path: str) -> None:
    """Figure 7: f and f_hat over the domain, and a zoom at x0 with the two tangents."""
    xs = np.linspace(*DOMAIN, 20_001)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.3))
    ax = axes[0]
    ax.plot(xs, f(xs), color="black", lw=2, label="$f$")
    ax.plot(
        xs, f_hat(xs, eps, big_d, x0), color="tab:orange", lw=0.6, label=f"$\\hat f$ ($\\epsilon$ = {eps:g})"
    )
    ax.fill_between(xs, f(xs) - eps, f(xs) + eps, color="grey", alpha=0.3, label="$f \\pm \\epsilon$")
    ax.set_title("$|\\hat f - f| \\leq \\epsilon$ everywhere (Eq. 14)")
    ax.set_xlabel("x")
    ax.legend()
    ax = axes[1]
    period = 2 * np.pi * eps / (2 * big_d)
    zoom = np.linspace(x0 - 1.5 * period, x0 + 1.5 * period, 2001)
    slope_f = float(jax.grad(f)(x0))
    slope_hat = float(jax.grad(lambda x: f_hat(x, eps, big_d, x0))(x0))
    ax.plot(zoom, f(zoom), color="black", lw=2, label="$f$")
    ax.plot(zoom, f_hat(zoom, eps, big_d, x0), color="tab:orange", lw=2, label="$\\hat f$")
    ax.fill_between(zoom, f(zoom) - eps, f(zoom) + eps, color="grey", alpha=0.3)
    half = 0.3 * period
    tangent = np.linspace(x0 - half, x0 + half, 2)
    ax.plot(
        tangent,
        float(f(x0)) + slope_f * (tangent - x0),
        "--",
        color="tab:blue",
        label=f"$f'(x_0)$ = {slope_f:.2f}",
    )
    ax.plot(
        tangent,
        float(f(x0)) + slope_hat * (tangent - x0),
        "--",
        color="tab:red",
        label=f"$\\hat f'(x_0)$ = {slope_hat:.2f}",
    )
    ax.axvline(x0, color="grey", lw=0.5)
    ax.set_ylim(float(f(x0)) - 3 * eps, float(f(x0)) + 3 * eps)
    ax.set_title(
        f"at $x_0$ = {x0:g}: gradient error = {abs(slope_hat - slope_f):.2f} = 2D (D = {big_d:g}, Eq. 15)"
    )
    ax.set_xlabel("x")
    ax.legend(fontsize=8, loc="lower right")
    fig.suptitle(
        f"Theorem 2: $\\hat f = f + \\epsilon \\sin(b (x - x_0))$, $b = 2D/\\epsilon$ = {2 * big_d / eps:g}"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str]) -> dict[str, Any]:
    config = parse_overrides(argv, DEFAULTS)
    os.makedirs(config["out"], exist_ok=True)
    headline = check_theorem2(config["eps"], config["big_d"], config["x0"], config["n_grid"])
    # eps and D over two decades each: the gradient error is 2 D however accurate the values are.
    table = [
        check_theorem2(eps, big_d, config["x0"], config["n_grid"])
        for eps in (0.1, 0.01)
        for big_d in (1.0, 10.0)
    ]
    result = {
        "config": config,
        "f": "sin(2x) + x^2/2",
        "domain": DOMAIN,
        "headline": headline,
        "table": table,
    }
    with open(os.path.join(config["out"], "theorem2.json"), "w") as fh:
        json.dump(result, fh, indent=1)
    plot_theorem2(config["eps"], config["big_d"], config["x0"], os.path.join(config["out"], "theorem2.png"))
    for row in [headline, *table]:
        print(
            f"eps = {row['eps']:g}, D = {row['big_d']:g}: max |f_hat - f| = {row['max_value_error']:.6f} "
            f"(<= eps: {row['bound_holds']}); |grad error at x0| = "
            f"{row['grad_error_at_x0']:.4f} (2D = {row['two_d']:g})"
        )
    print(f"wrote {config['out']}/theorem2.json and theorem2.png")
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
