"""Several ``causaltraj eval sensitivity`` outputs summarised: mean ± sd over runs, and paired differences.

Each folder under ``ROOT`` holds one ``sensitivity.csv`` (one run: a held-out split and a seed, with
the same models side by side). This prints, per model and input group, the mean ± sd over the
folders of

* ``all_modes``: how far the predictions move (m, mean over modes and steps) when the group is
  removed;
* ``ade_change``: the change of the most likely mode's ADE under that removal (m; positive: the
  model needs the group);

and, for each ``--pairs BASE:OTHER``, ``OTHER − BASE`` per column over the folders that hold both,
with the exact sign test.

    python scripts/sensitivity_summary.py runs/eval/sensitivity_ethucy --pairs causaltraj_host:causaltraj
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path

from causaltraj.eval.sweep import add_pairs_argument, sign_test_p
from causaltraj.eval.tables import markdown_table

COLUMNS = ("all_modes", "ade_change")
Runs = dict[str, dict[tuple[str, str], dict[str, float]]]  # folder → (model, group) → column → value


def read_runs(root: Path) -> Runs:
    """Every ``ROOT/*/sensitivity.csv`` by folder name (``SystemExit`` naming ``root`` when none)."""
    files = sorted(root.glob("*/sensitivity.csv"))
    if not files:
        raise SystemExit(f"{root}: no */sensitivity.csv (the outputs of `causaltraj eval sensitivity --out`)")
    runs: Runs = {}
    for f in files:
        with f.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
        missing = {"model", "group", *COLUMNS} - set(rows[0] if rows else {})
        if missing:
            raise SystemExit(f"{f}: missing columns {sorted(missing)}")
        runs[f.parent.name] = {(r["model"], r["group"]): {c: float(r[c]) for c in COLUMNS} for r in rows}
    return runs


def _mean_sd(values: Sequence[float]) -> str:
    if len(values) == 1:
        return f"{values[0]:.3f}"
    return f"{statistics.mean(values):.3f} ± {statistics.stdev(values):.3f}"


def summary(runs: Runs, pairs: Sequence[tuple[str, str]] = ()) -> str:
    """The two markdown tables (means, then the paired differences when ``pairs`` is given)."""
    keys = list(dict.fromkeys(k for run in runs.values() for k in run))
    rows = []
    for model, group in keys:
        per_run = [run[(model, group)] for run in runs.values() if (model, group) in run]
        rows.append([model, group, str(len(per_run)), *[_mean_sd([v[c] for v in per_run]) for c in COLUMNS]])
    text = (
        f"Over {len(runs)} runs ({', '.join(runs)}): mean ± sd of how far the predictions move (m) when a "
        "group is removed, and of the most likely mode's ADE change (m; positive: the model needs it):\n\n"
        + markdown_table(["model", "input group", "runs", *COLUMNS], rows)
        + "\n"
    )
    diff_rows = []
    groups = list(dict.fromkeys(g for _, g in keys))
    for base, other in pairs:
        for group in groups:
            for c in COLUMNS:
                diffs = [
                    run[(other, group)][c] - run[(base, group)][c]
                    for run in runs.values()
                    if (base, group) in run and (other, group) in run
                ]
                if len(diffs) < 2:
                    continue
                untied = [d for d in diffs if d != 0]
                above = sum(d > 0 for d in untied)
                diff_rows.append(
                    [
                        f"{other} − {base}",
                        group,
                        c,
                        str(len(diffs)),
                        f"{statistics.mean(diffs):+.3f} ± {statistics.stdev(diffs):.3f}",
                        f"{above} / {len(untied)}",
                        f"{sign_test_p(above, len(untied)):.3g}",
                    ]
                )
    if diff_rows:
        head = ["pair", "input group", "column", "runs", "mean difference ± sd", "OTHER higher in", "sign-test p"]
        text += "\nPaired over the runs that hold both models:\n\n" + markdown_table(head, diff_rows) + "\n"
    return text


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("root", type=Path, help="folder whose subfolders each hold a sensitivity.csv")
    add_pairs_argument(
        parser, help_text="model pairs (config stems) whose differences to report, OTHER − BASE per folder"
    )
    args = parser.parse_args(list(argv))
    print(summary(read_runs(args.root), args.pairs or ()), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
