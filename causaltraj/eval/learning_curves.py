"""``causaltraj curves``: the validation learning curves of a sweep folder, as a table.

A converged table must say how converged it is. For every config and axis value (a held-out scene,
a learning rate) this reads each run's logged validation metric per epoch and prints the best value
reached within the first k epochs, for several k (mean over seeds), then:

* ``best``: the best value of the whole run (mean over seeds; the value its tested checkpoint had);
* ``last-10 gain``: how much the best value improved over the run's last 10 epochs (mean over
  seeds, metres for a distance metric). Near zero: the run had converged (early stopping waits
  ``patience`` epochs without a better value). Clearly positive with ``at cap`` runs: the epoch
  limit stopped a run that was still improving, and a larger budget would lower the metric;
* ``at cap``: runs that trained the full ``--cap`` epochs (the config's ``max_epochs``).

A run folder is ``FOLDER/<config>/<axis value>/seed<k>`` as ``causaltraj sweep`` writes it. Its
curve comes from every logger file it holds, in version order: ``logs/version_N/metrics.csv`` in a
run folder, ``curves/version_N.csv`` in a record folder (``scripts/records.sh keep``). A resumed fit
continues in a new version; the test's version has no validation rows. A run still training shows
``–`` beyond its last epoch; a finished one (``result.json``) that stopped early keeps its best value.
A run evaluated on another run's weights (``causaltraj sweep --tde-from``: its record names them in
``weights_from``) trained nothing, so it has no curve of its own; the table leaves it out and says so.
Without ``--metric`` the curve is the metric the runs stopped early on, as their records name it
(``val_monitor`` in ``result.json``: ``val/minADE_20`` on ETH/UCY, ``val/WSADE`` on ApolloScape);
``val/minADE_20`` while no run has finished.

Example::

    causaltraj curves records/zoo/ethucy --at 10 20 30 40 50 60
"""

from __future__ import annotations

import csv
import math
import re
import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from causaltraj.eval.tables import atomic_write_text, markdown_table
from causaltraj.experiment.record import RunRecord
from causaltraj.runs import WEIGHTS_FROM_FILE
from causaltraj.tool_args import ToolParser

_VERSION = re.compile(r"version_(\d+)")


@dataclass(frozen=True)
class RunCurve:
    """One run's validation curve: ``values[e]`` is the metric after epoch ``e`` (0-based);
    ``finished``: the run has its ``result.json`` (it will train no further)."""

    config: str
    axis: str
    seed: str
    values: dict[int, float]
    finished: bool

    @property
    def epochs(self) -> int:
        """Epochs with a validation value (counted from 1: the last epoch index + 1)."""
        return max(self.values) + 1 if self.values else 0


def _version(path: Path) -> int:
    match = _VERSION.search(path.as_posix())
    return int(match.group(1)) if match else -1


def read_curve(run: Path, metric: str) -> dict[int, float]:
    """Epoch (0-based) → ``metric`` from every logger file of ``run``, in version order (a later
    version's value for an epoch replaces an earlier one). Raises ``ValueError`` naming the file and
    line of a value that is not a finite number."""
    files = sorted([*run.glob("logs/version_*/metrics.csv"), *run.glob("curves/version_*.csv")], key=_version)
    values: dict[int, float] = {}
    for file in files:
        with file.open(newline="") as handle:
            for line, row in enumerate(csv.DictReader(handle), start=2):
                cell = row.get(metric)
                if not cell:
                    continue
                try:
                    value = float(cell)
                except ValueError:
                    value = math.nan  # not a number: reported below with its file and line
                if not math.isfinite(value) or not row.get("epoch"):
                    raise ValueError(f"{file}, line {line}: {metric} = {cell!r} at epoch {row.get('epoch')!r}")
                values[int(row["epoch"])] = value
    return values


def best_within(values: dict[int, float], epochs: int, finished: bool) -> float | None:
    """The lowest value over epochs ``0 … epochs-1``; ``None`` when a run still training has not
    reached ``epochs`` yet (a finished run that stopped earlier keeps its best)."""
    if not values or (not finished and max(values) + 1 < epochs):
        return None
    seen = [v for e, v in values.items() if e < epochs]
    return min(seen) if seen else None


def reuses_weights(run: Path) -> bool:
    """Whether the run at ``run`` is evaluated on another run's weights instead of training: its
    folder has the sweep's marker (:data:`~causaltraj.runs.WEIGHTS_FROM_FILE`, while it runs) or its
    ``result.json`` names ``weights_from`` (a record); a damaged record is an error naming the file."""
    if (run / WEIGHTS_FROM_FILE).is_file():
        return True
    result = run / "result.json"
    return result.is_file() and bool(RunRecord.load(result).weights_from)


DEFAULT_METRIC = "val/minADE_20"


def recorded_monitor(folder: Path) -> str | None:
    """The validation metric the finished runs under ``folder`` stopped early on (their records'
    ``val_monitor``); ``None`` when no record names one, an error when they name different ones."""
    monitors: dict[str, Path] = {}
    for result in sorted(folder.glob("*/*/seed*/result.json")):
        monitor = RunRecord.load(result).val_monitor
        if monitor:
            monitors.setdefault(str(monitor), result)
    if len(monitors) > 1:
        found = ", ".join(f"{m} ({path})" for m, path in monitors.items())
        raise ValueError(f"{folder}: its runs stopped early on different metrics (val_monitor): {found}; give --metric")
    return next(iter(monitors), None)


def collect(folder: Path, metric: str, reused: set[str] | None = None) -> list[RunCurve]:
    """Every run folder under ``folder`` (``<config>/<axis>/seed<k>``) that trained and has a value
    of ``metric``; runs on another run's weights (:func:`reuses_weights`) are left out, their
    configs added to ``reused`` when given."""
    curves = []
    for run in sorted(folder.glob("*/*/seed*")):
        if not run.is_dir():
            continue
        if reuses_weights(run):
            if reused is not None:
                reused.add(run.parent.parent.name)
            continue
        values = read_curve(run, metric)
        if values:
            config, axis = run.parent.parent.name, run.parent.name
            curves.append(
                RunCurve(config, axis, run.name.removeprefix("seed"), values, (run / "result.json").is_file())
            )
    return curves


def _mean(values: Sequence[float | None]) -> str:
    known = [v for v in values if v is not None]
    if not known:
        return "–"
    return f"{statistics.mean(known):.3f}" + ("" if len(known) == len(values) else f" ({len(known)})")


def curves_table(curves: Sequence[RunCurve], at: Sequence[int], cap: int) -> str:
    """One row per (config, axis value): the mean over seeds of the best value within each of
    ``at`` epochs (``(n)`` when only n seeds have got that far), the best, the last-10-epoch gain,
    and the runs that trained ``cap`` epochs."""
    groups: dict[tuple[str, str], list[RunCurve]] = {}
    for curve in curves:
        groups.setdefault((curve.config, curve.axis), []).append(curve)
    head = ["config", "axis", "seeds", *(f"≤ {k} ep" for k in at), "best", "last-10 gain", "at cap"]
    rows = []
    for (config, axis), runs in groups.items():
        gains = [
            best_within(r.values, r.epochs - 10, True) - min(r.values.values()) if r.epochs > 10 else None for r in runs
        ]
        rows.append(
            [
                config,
                axis,
                " ".join(r.seed + ("" if r.finished else "*") for r in runs),
                *(_mean([best_within(r.values, k, r.finished) for r in runs]) for k in at),
                _mean([min(r.values.values()) for r in runs]),
                _mean(gains),
                f"{sum(r.epochs >= cap for r in runs)} of {len(runs)}",
            ]
        )
    note = (
        "Best validation value within the first k epochs, mean over seeds (`(n)`: only n seeds got that far; "
        "`*`: a run still training)."
    )
    return note + "\n\n" + markdown_table(head, rows)


def main(argv: Sequence[str]) -> int:
    parser = ToolParser(prog="causaltraj curves", description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", help="a causaltraj sweep --out folder, or its records (scripts/records.sh keep)")
    parser.add_argument(
        "--metric",
        default=None,
        help="the logged validation metric (default: the early-stopping metric their records name)",
    )
    parser.add_argument("--at", type=int, nargs="+", default=[10, 20, 30, 40, 50, 60], help="epoch budgets (from 1)")
    parser.add_argument("--cap", type=int, default=60, help="the configs' max_epochs (default: %(default)s)")
    parser.add_argument("--out", default=None, help="also write the table to this markdown file")
    args = parser.parse_args(list(argv))
    folder = Path(args.folder)
    if not folder.is_dir():
        parser.error(f"{folder}: no such folder (a causaltraj sweep --out folder)")
    if any(k < 1 for k in args.at):
        parser.error(f"--at {args.at}: epoch budgets count from 1")
    try:
        metric = args.metric or recorded_monitor(folder) or DEFAULT_METRIC
        skipped: set[str] = set()
        curves = collect(folder, metric, skipped)
    except ValueError as err:
        parser.error(str(err))
    reused = sorted(skipped)
    if not curves:
        only = f" (only runs on other runs' weights: {', '.join(reused)})" if reused else ""
        parser.error(f"{folder}: no trained run folder (*/*/seed*) logged {metric}{only}; another metric: --metric")
    text = curves_table(curves, args.at, args.cap)
    if reused:
        note = "evaluated on another run's weights, `--tde-from`; see that run's row"
        text += f"\n\nNot shown: {', '.join(reused)} ({note})."
    if args.out:
        atomic_write_text(Path(args.out), text)
    print(text)
    return 0
