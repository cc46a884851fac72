"""Export a trained policy for the numpy runtime (`arc_jax.bridge`), e.g. for a real robot.

    python -m experiments.export run_dir=runs/fetch_reach-sac out=reach.npz          # best seed
    python -m experiments.export run_dir=runs/fetch_reach-sac seed=2 step=5000 out=reach.npz
    python -m experiments.export run_dir=runs/fetch_reach-sac out=reach.npz onnx=reach.onnx   # needs `onnx`

run_dir: a run directory (run.json + orbax checkpoints); seed: an index into the run's seeds
(default: the best by results.json's latest evaluation, else 0); step: a checkpoint (default: the
latest); out: the file to write (default: run_dir/policy.npz); onnx: also write this ONNX model.
See docs/EXPORT.md.
"""

from __future__ import annotations

import sys

from omegaconf import OmegaConf

from arc_jax.export import export_run, to_onnx

USAGE = "usage: python -m experiments.export run_dir=PATH [seed=K] [step=N] [out=FILE] [onnx=FILE]"
KEYS = ("run_dir", "seed", "step", "out", "onnx")


def main(argv: list[str] | None = None) -> dict:
    """Parse key=value arguments, export, print what was chosen. Returns the metadata written."""
    args = OmegaConf.to_container(OmegaConf.from_cli(sys.argv[1:] if argv is None else list(argv)))
    unknown = sorted(set(args) - set(KEYS))
    if unknown or "run_dir" not in args:
        raise SystemExit(f"{USAGE}\n" + (f"unknown argument(s) {unknown}" if unknown else "run_dir is required"))
    run_dir = str(args["run_dir"])
    out = str(args.get("out") or f"{run_dir.rstrip('/')}/policy.npz")
    seed, step = args.get("seed"), args.get("step")
    meta = export_run(
        run_dir, out, seed_index=None if seed is None else int(seed), step=None if step is None else int(step)
    )
    print(f"exported {meta['env']} / {meta['algo']} seed {meta['seed']} (index {meta['seed_index']})")
    print(f"  chosen: {meta['chosen_because']}")
    print(f"  checkpoint step {meta['step']}, config {meta['config_hash']}, sizes {meta['sizes']} {meta['activation']}")
    print(f"  -> {out}")
    if args.get("onnx"):
        to_onnx(out, str(args["onnx"]))
        print(f"  -> {args['onnx']} (ONNX)")
    return meta


if __name__ == "__main__":
    main()
