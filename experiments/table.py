"""Build the paper-style table, and optionally the learning curves, from finished run directories.

    python -m experiments.table runs/a runs/b ... [--out table.md] [--curves curves.png] [--last K]

Runs are grouped by env; each env gets a table (mean ± std over seeds, expert row, ranks). Runs of
one algorithm with the same config and budget but other seeds are pooled into one row, so seeds run
later (`seeds=[3,4]`) join the first run's. `--curves` plots each row's evaluations over training
(mean ± std over the row's seeds), one figure per env. `--last K` adds a column: each seed's return
averaged over its last K evaluations, then mean ± std over the row's seeds (one evaluation's luck
sways the final return; the last K show where a row has settled).
"""

from __future__ import annotations

import sys

from experiments.report import (
    add_last_evaluations,
    learning_curves,
    load_results,
    paper_rank,
    plot_curves,
    pool_results,
    results_table,
)

USAGE = "usage: python -m experiments.table RUN_DIR [RUN_DIR ...] [--out FILE] [--curves FILE.png] [--last K]"


def _take_option(argv: list[str], name: str, what: str = "a file name") -> tuple[list[str], str | None]:
    if name not in argv:
        return argv, None
    i = argv.index(name)
    if i + 1 >= len(argv):
        raise ValueError(f"{name} needs {what}")
    return argv[:i] + argv[i + 2:], argv[i + 1]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        argv, out = _take_option(argv, "--out")
        argv, curves_out = _take_option(argv, "--curves")
        argv, last = _take_option(argv, "--last", "a number of evaluations")
        if last is not None and not last.isdigit():
            raise ValueError(f"--last needs a whole number of evaluations, got {last!r}")
        if not argv:
            print(USAGE, file=sys.stderr)
            return 2
        unknown = [a for a in argv if a.startswith("--")]
        if unknown:
            raise ValueError(f"unknown option {unknown[0]}; valid: --out FILE, --curves FILE.png, --last K")
        results = [load_results(run_dir) for run_dir in argv]
        by_env: dict[str, list[dict]] = {}
        for r in results:
            by_env.setdefault(r["env"], []).append(r)
        pooled = {env: pool_results(rs) for env, rs in by_env.items()}
        if last is not None:
            pooled = {env: add_last_evaluations(rows, results, int(last)) for env, rows in pooled.items()}
        curves = learning_curves(results) if curves_out else None
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    text = "\n\n".join(results_table(sorted(rs, key=paper_rank)) for rs in pooled.values())
    print(text)
    if out:
        with open(out, "w") as f:
            f.write(text + "\n")
    if curves:
        print("curves: " + ", ".join(plot_curves(curves, curves_out)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
