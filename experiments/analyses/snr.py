"""Appendix A.2 (Figure 8): SNR of grad_a Q with and without the decomposition Q = r + C.

    python -m experiments.analyses.snr [out=DIR] [n_samples=200000] [s_r_over_s_c=1.0] [rhos=-0.5,0,0.5]

Formula (Eq. 26): with the decomposition the estimate is grad r + grad C + eps_c, grad r exact, so

    net SNR = snr_c * (S_r / S_c + 1 + 2 S_rC / S_c),

against snr_Q without it. As in Figure 8 we take snr_c = snr_Q = 1 / (noise-to-signal ratio) and
S_r = S_c by default; the correlation rho = S_rC / sqrt(S_r S_c) of the two true gradients is an
option (rho = 0 is Figure 8; rho = -0.5 with S_r = S_c is the edge of the appendix's Case 2, where
the two SNRs are equal).

Monte Carlo check: draw the true gradients (grad r, grad C) jointly Gaussian with strengths S_r, S_c
and cross term S_rC, noise eps_c with strength S_c / snr_c and, for the undecomposed critic, eps_Q
with strength S_Q / snr_Q (S_Q = S_r + S_c + 2 S_rC, the strength of grad Q); the empirical SNR is
mean(true^2) / mean(noise^2), with a delta-method standard error.

Writes DIR/snr.json and DIR/snr.png.
"""

from __future__ import annotations

import json
import os
import sys
from typing import Any

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)

from experiments.args import parse_overrides

DEFAULTS: dict[str, Any] = {
    "out": "runs/analyses",
    "n_samples": 200_000,
    "s_r_over_s_c": 1.0,
    "rhos": "-0.5,0,0.5",
    "n_points": 25,
    "seed": 0,
}




def net_snr_formula(snr_c: np.ndarray, s_r: float, s_c: float, s_rc: float) -> np.ndarray:
    """Eq. 26: SNR of grad r + grad C_hat. snr_c: [...] -> [...]."""
    return snr_c * (s_r / s_c + 1.0 + 2.0 * s_rc / s_c)


def _empirical_snr(signal: np.ndarray, noise: np.ndarray) -> tuple[float, float]:
    """mean(signal^2) / mean(noise^2) and its standard error (delta method). [N], [N] -> scalars."""
    s2, n2 = np.square(signal), np.square(noise)
    ratio = s2.mean() / n2.mean()
    n = signal.shape[0]
    # signal and noise are independent, so the relative variances of the two means add.
    rel_var = s2.var() / (n * s2.mean() ** 2) + n2.var() / (n * n2.mean() ** 2)
    return float(ratio), float(ratio * np.sqrt(rel_var))


def simulate_snr(
    rng: np.random.Generator,
    snr_c: np.ndarray,
    snr_q: np.ndarray,
    s_r: float,
    s_c: float,
    s_rc: float,
    n_samples: int,
) -> dict[str, np.ndarray]:
    """Monte Carlo SNRs of the decomposed and the direct gradient estimates.

    snr_c, snr_q: [P] SNRs of grad C_hat and grad Q_hat. Returns "with", "with_se", "without",
    "without_se", each [P]. Signals and noise are drawn afresh for every point.
    NumPy in float64: a float32 mean over 10^5 squares drifts by about a percent, as much as the
    sampling error we want to resolve.
    """
    cov = np.array([[s_r, s_rc], [s_rc, s_c]])
    s_q = s_r + s_c + 2.0 * s_rc
    out: dict[str, list[float]] = {"with": [], "with_se": [], "without": [], "without_se": []}
    for snr_c_i, snr_q_i in zip(snr_c, snr_q, strict=True):
        # Fresh true gradients per point keep the points' sampling errors independent.
        grads = rng.multivariate_normal(np.zeros(2), cov, size=n_samples)  # [N, 2]
        grad_r, grad_c = grads[:, 0], grads[:, 1]
        grad_q = grad_r + grad_c  # the net true signal, Eq. 18
        eps_c = np.sqrt(s_c / snr_c_i) * rng.standard_normal(n_samples)
        eps_q = np.sqrt(s_q / snr_q_i) * rng.standard_normal(n_samples)
        estimate_with = grad_r + (grad_c + eps_c)  # exact grad r + noisy grad C_hat
        estimate_without = grad_q + eps_q  # noisy grad Q_hat
        for name, estimate in (("with", estimate_with), ("without", estimate_without)):
            value, se = _empirical_snr(grad_q, estimate - grad_q)
            out[name].append(value)
            out[f"{name}_se"].append(se)
    return {k: np.asarray(v) for k, v in out.items()}


def run_snr(
    noise_to_signal: np.ndarray,
    rhos: list[float],
    s_r_over_s_c: float = 1.0,
    n_samples: int = 200_000,
    seed: int = 0,
) -> dict[str, Any]:
    """Formula and simulation for every rho, with snr_c = snr_Q = 1 / noise_to_signal [P]."""
    s_c = 1.0
    s_r = s_r_over_s_c * s_c
    snr = 1.0 / np.asarray(noise_to_signal, np.float64)
    curves = []
    for i, rho in enumerate(rhos):
        s_rc = rho * np.sqrt(s_r * s_c)
        sim = simulate_snr(np.random.default_rng(seed + i), snr, snr, s_r, s_c, s_rc, n_samples)
        formula = net_snr_formula(snr, s_r, s_c, s_rc)
        z = np.concatenate(
            [
                (np.asarray(sim["with"]) - np.asarray(formula)) / np.asarray(sim["with_se"]),
                (np.asarray(sim["without"]) - np.asarray(snr)) / np.asarray(sim["without_se"]),
            ]
        )
        curves.append(
            {
                "rho": rho,
                "s_rc": float(s_rc),
                "gain_factor": float(s_r / s_c + 1.0 + 2.0 * s_rc / s_c),
                "formula_with": np.asarray(formula).tolist(),
                "formula_without": np.asarray(snr).tolist(),
                **{f"sim_{k}": np.asarray(v).tolist() for k, v in sim.items()},
                "max_abs_z": float(np.max(np.abs(z))),
                "max_rel_err": float(
                    max(
                        np.max(np.abs(np.asarray(sim["with"]) / np.asarray(formula) - 1)),
                        np.max(np.abs(np.asarray(sim["without"]) / np.asarray(snr) - 1)),
                    )
                ),
            }
        )
    return {
        "noise_to_signal": np.asarray(noise_to_signal).tolist(),
        "s_r_over_s_c": s_r_over_s_c,
        "n_samples": n_samples,
        "curves": curves,
    }


def plot_snr(result: dict[str, Any], path: str) -> None:
    """Figure 8 with Monte Carlo markers: SNR vs noise-to-signal ratio, log-log."""
    nsr = np.asarray(result["noise_to_signal"])
    fig, ax = plt.subplots(figsize=(7, 4.8))
    ax.plot(
        nsr,
        result["curves"][0]["formula_without"],
        color="black",
        lw=2,
        label="without decomposition ($snr_Q$)",
    )
    colours = plt.cm.viridis(np.linspace(0.1, 0.8, len(result["curves"])))
    for curve, colour in zip(result["curves"], colours, strict=True):
        ax.plot(
            nsr,
            curve["formula_with"],
            color=colour,
            lw=2,
            ls="--" if curve["rho"] != 0 else "-",
            label=f"with decomposition, $\\rho$ = {curve['rho']:g} (x{curve['gain_factor']:.2f})",
        )
        ax.plot(nsr, curve["sim_with"], "o", color=colour, ms=4)
    ax.plot(nsr, result["curves"][0]["sim_without"], "o", color="black", ms=4, label="Monte Carlo (markers)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("noise-to-signal ratio $1/snr_C = 1/snr_Q$")
    ax.set_ylabel("effective SNR of $\\nabla_a Q$ (higher is better)")
    ax.set_title(
        f"Appendix A.2, $S_r/S_C$ = {result['s_r_over_s_c']:g}, $\\rho = S_{{rC}}/\\sqrt{{S_r S_C}}$"
    )
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str]) -> dict[str, Any]:
    config = parse_overrides(argv, DEFAULTS)
    os.makedirs(config["out"], exist_ok=True)
    rhos = [float(r) for r in config["rhos"].split(",")]
    nsr = np.logspace(-2, 2, config["n_points"])
    result = run_snr(nsr, rhos, config["s_r_over_s_c"], config["n_samples"], config["seed"])
    result["config"] = config
    with open(os.path.join(config["out"], "snr.json"), "w") as f:
        json.dump(result, f, indent=1)
    plot_snr(result, os.path.join(config["out"], "snr.png"))
    for curve in result["curves"]:
        print(
            f"rho = {curve['rho']:+.2f}: net SNR = {curve['gain_factor']:.3f} x snr_Q; "
            "Monte Carlo vs formula: "
            f"max |z| = {curve['max_abs_z']:.2f}, max relative error = {curve['max_rel_err']:.2%}"
        )
    print(f"wrote {config['out']}/snr.json and snr.png")
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
