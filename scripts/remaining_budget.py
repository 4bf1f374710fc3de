"""How many core-hours a table still needs, from the fit times of its finished runs.

For each ``CONFIG=SEEDS`` of the plan (e.g. ``gru=5``: seeds 0-4), every axis value (split) of the
sweep folder (or of ``--values``) that has no finished record ``OUT/<config>/<value>/seed<k>/result.json`` counts the
mean ``fit_seconds`` of that config's finished runs of the same value (of all its values where that
one has none yet). Evaluations on another run's weights (``--tde-from``) cost seconds and are not
counted. The estimate assumes one run per core, at the load the finished runs had. A resumed run's
record holds the fit time of every process up to its last checkpoint (the task keeps it in the
checkpoints), without the part of an epoch an interruption lost, so it errs slightly low there.

    python scripts/remaining_budget.py records/zoo/ethucy gru=5 cslstm=5 causaltraj_host=3 causaltraj=3
"""

from __future__ import annotations

import argparse
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path

from causaltraj.experiment.record import load_records


def remaining_hours(
    out: Path, plan: dict[str, int], values: Sequence[str] | None = None
) -> dict[str, tuple[int, float]]:
    """``config → (runs left, core-hours left)`` for ``plan`` (config → number of seeds, from 0) over
    the axis ``values`` (default: every value any config of ``out`` has a folder for — a table, where
    every config runs every split)."""
    files = sorted(out.glob("*/*/seed*/result.json"))
    # (config folder, axis value, seed) from where each record lies, not from paths inside it
    where = [(f.parents[2].name, f.parents[1].name, f.parent.name.removeprefix("seed")) for f in files]
    finished: dict[tuple[str, str, int], float] = {
        (config, value, int(seed)): r.fit_seconds or 0.0
        for (config, value, seed), r in zip(where, load_records(files), strict=True)
        if r.weights_from is None and r.error is None and seed.isdigit()
    }
    values = sorted({p.parent.name for p in out.glob("*/*/seed*")}) if values is None else list(values)
    if not values:
        raise SystemExit(f"{out}: no run folder (CONFIG/VALUE/seedK)")
    left: dict[str, tuple[int, float]] = {}
    for config, seeds in plan.items():
        mine = {(v, s): t for (c, v, s), t in finished.items() if c == config}
        if not mine:
            raise SystemExit(f"{out}: no finished run of {config!r} to estimate its fit time from")
        runs, seconds = 0, 0.0
        for value in values:
            same = [t for (v, _), t in mine.items() if v == value]
            typical = statistics.mean(same or list(mine.values()))
            todo = [s for s in range(seeds) if (value, s) not in mine]
            runs, seconds = runs + len(todo), seconds + typical * len(todo)
        left[config] = (runs, seconds / 3600)
    return left


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path, help="a causaltraj sweep --out folder, or its records")
    parser.add_argument("plan", nargs="+", help="CONFIG=SEEDS, e.g. gru=5 (seeds 0 to SEEDS-1)")
    parser.add_argument("--values", help="the axis values to count, V1,V2,... (default: every value in OUT)")
    args = parser.parse_args(argv)
    plan = {}
    for item in args.plan:
        config, _, seeds = item.partition("=")
        if not seeds.isdigit() or int(seeds) < 1:
            parser.error(f"plan items look like CONFIG=SEEDS with SEEDS ≥ 1, got {item!r}")
        plan[config] = int(seeds)
    left = remaining_hours(args.out, plan, args.values.split(",") if args.values else None)
    for config, (runs, hours) in left.items():
        print(f"{config}: {runs} runs left, about {hours:.1f} core-hours")
    print(f"total: {sum(r for r, _ in left.values())} runs, about {sum(h for _, h in left.values()):.1f} core-hours")
    return 0


if __name__ == "__main__":
    sys.exit(main())
