"""Choose one hyperparameter of a config from a ``causaltraj sweep`` over it, on validation only.

The sweep stores, for every run, the validation metric that chose its tested checkpoint
(``val_score``, lower is better); the test metrics it also stores are never looked at here. The
choice is the axis value with the lowest ``val_score`` (the mean over seeds when several ran).

A grid whose best value is at one of its ends has not bracketed the optimum, so :func:`choose` also
names the next value to try: half the smallest value when that one won, twice the largest when
that one won, as long as it stays inside ``[low, high]``. ``scripts/zoo_tables.sh search`` runs
that value and asks again, until the choice is interior or a bound is reached.

Command line (prints ``VALUE NEXT``; ``NEXT`` is ``-`` when the grid brackets the choice)::

    python -m causaltraj.eval.grid_choice runs/zoo/search gru
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

from causaltraj.experiment.record import RunRecord, load_records


@dataclass(frozen=True)
class GridChoice:
    """``value``: the chosen axis value, as the sweep wrote it; ``score``: its mean ``val_score``;
    ``next_value``: the value to run next when the choice sits at an end of the grid, else ``None``;
    ``scores``: mean ``val_score`` per axis value, in increasing order of the value."""

    value: str
    score: float
    next_value: str | None
    scores: dict[str, float]


def choose(records: list[RunRecord], config: str, low: float = 1.25e-4, high: float = 1.6e-2) -> GridChoice:
    """The axis value of ``config`` (a config stem, e.g. ``gru``) with the lowest mean validation score.

    Raises ``ValueError`` naming the run when a run of the config has no finite ``val_score`` (it
    could not take part in a fair choice), or when no run of the config exists."""
    by_value: dict[str, list[float]] = {}
    for r in records:
        if Path(r.config).stem != config:
            continue
        if r.val_score is None or not math.isfinite(r.val_score):
            raise ValueError(
                f"run {r.folder or r.name} (axis {r.axis!r}, seed {r.seed}) has no finite val_score "
                f"({r.val_score!r}): rerun it; a choice on validation needs every run's score"
            )
        by_value.setdefault(r.axis, []).append(r.val_score)
    if not by_value:
        raise ValueError(f"no finished run of config {config!r} in the records")
    try:
        ordered = sorted(by_value, key=float)
    except ValueError as err:
        raise ValueError(f"config {config!r}: axis values {sorted(by_value)} are not numbers") from err
    scores = {v: sum(s) / len(s) for v, s in ((v, by_value[v]) for v in ordered)}
    best = min(ordered, key=lambda v: scores[v])
    nxt: float | None = None
    if len(ordered) == 1 or best == ordered[0]:
        nxt = float(best) / 2 if float(best) / 2 >= low else None
    if nxt is None and (len(ordered) == 1 or best == ordered[-1]):
        nxt = float(best) * 2 if float(best) * 2 <= high else None
    return GridChoice(best, scores[best], None if nxt is None else f"{nxt:g}", scores)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m causaltraj.eval.grid_choice",
        description="print the axis value of CONFIG with the lowest validation score in a sweep folder, "
        "and the next value to try when it sits at an end of the grid ('-' when none)",
    )
    parser.add_argument("out", help="the sweep's --out folder (holds CONFIG/VALUE/seedK/result.json)")
    parser.add_argument("config", help="config stem, e.g. gru")
    parser.add_argument("--low", type=float, default=1.25e-4, help="smallest value ever proposed")
    parser.add_argument("--high", type=float, default=1.6e-2, help="largest value ever proposed")
    parser.add_argument(
        "--final",
        metavar="V1,V2,...",
        default=None,
        help="the search's starting grid: fail unless every value of it has run and the choice needs no "
        "further value (what a table that uses the choice must check)",
    )
    args = parser.parse_args(argv)
    records = load_records(sorted(Path(args.out).glob(f"{args.config}/*/seed*/result.json")))
    try:
        choice = choose(records, args.config, args.low, args.high)
    except ValueError as err:
        parser.error(f"{args.out}: {err}")
    if args.final is not None:
        missing = [v for v in args.final.split(",") if v and not any(float(v) == float(s) for s in choice.scores)]
        if missing or choice.next_value is not None:
            todo = ", ".join(missing) if missing else choice.next_value
            parser.error(f"{args.out}: the search of {args.config} is not finished (still to run: lr {todo})")
    print(choice.value, choice.next_value or "-")


if __name__ == "__main__":
    main()
