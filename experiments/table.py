"""Build the paper-style table from finished run directories.

    python -m experiments.table runs/a runs/b ... [--out table.md]

Runs are grouped by env; each env gets a table (mean ± std over seeds, expert row, ranks). Runs of
one algorithm with the same config and budget but other seeds are pooled into one row, so seeds run
later (`seeds=[3,4]`) join the first run's.
"""

from __future__ import annotations

import json
import os
import sys

from experiments.run import pool_results, results_table
from experiments.suite import _paper_rank


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = None
    if "--out" in argv:
        i = argv.index("--out")
        out = argv[i + 1]
        argv = argv[:i] + argv[i + 2:]
    if not argv:
        print("usage: python -m experiments.table RUN_DIR [RUN_DIR ...] [--out FILE]", file=sys.stderr)
        return 2
    by_env: dict[str, list[dict]] = {}
    for run_dir in argv:
        path = os.path.join(run_dir, "results.json")
        if not os.path.exists(path):
            print(f"error: {run_dir} has no results.json (not a finished run)", file=sys.stderr)
            return 2
        with open(path) as f:
            r = json.load(f)
        by_env.setdefault(r["env"], []).append(r)
    try:
        pooled = {env: pool_results(rs) for env, rs in by_env.items()}
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    text = "\n\n".join(results_table(sorted(rs, key=_paper_rank)) for rs in pooled.values())
    print(text)
    if out:
        with open(out, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
