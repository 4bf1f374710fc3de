"""``causaltraj zoo``: the model-zoo table of a finished sweep folder — one row per model.

A user choosing a model wants, per dataset, one line per model: its test metrics averaged over the
dataset's splits (mean ± sample standard deviation over seeds), its size, how long it trained and
for how many epochs, and whether the causal plug-in changes it. ``causaltraj sweep`` stores one
record per run (``OUT/<config>/<axis value>/seed<k>/result.json``); this tool reads them and writes
that table. Nothing is trained or tested here.

Per config:

* metrics: for each seed that has a finished run on *every* axis value of the folder (every
  leave-one-out scene, say), the mean over those runs; then mean ± std over such seeds. A seed with
  a split still missing is left out and counted in the ``runs`` column, so a half-finished sweep
  never passes for a complete one;
* ``params``: trainable and frozen parameters of the predictor (from any record of the config that
  has them; ``–`` when none does);
* ``epochs``: mean epochs trained per run and mean best (tested) epoch, both counted from 1;
* ``fit min / run``: mean wall-clock minutes of one fit (over all processes of a resumed run, see
  :class:`causaltraj.tasks.TrajectoryTask`); ``–`` for runs that reused another run's weights;
* ``weights from``: the config whose trained runs a row reuses (a TDE wrapper evaluated on its
  host's weights, ``causaltraj sweep --tde-from``), with the mean α its calibration chose; or a
  mode-score refit on the host's weights (``--rescore-from``), with the mean refit epoch kept.

Then the paired differences of ``X_causal − X`` (and any ``--pairs BASE:OTHER``) over runs with the same seed
and axis value, with the sign test (:func:`causaltraj.eval.sweep.paired_differences`).

For TDE wrappers whose records hold their calibration (``tde_scores``), a last table says how the
validation error responds to removing the counterfactual's effect: per config, the mean over runs
of the validation minADE (all modes) at α = 0 (the host's own prediction) and its mean change at
each larger α, and in how many runs validation chose an α above 0.

For mode-score refits (``--rescore-from``) another table gives the validation minADE_1 before and
after the refit, and the epoch kept.

``--seeds`` keeps the runs of the seeds given (to compare models on the seeds they all have).
``--splits`` adds one row per model and split over the runs finished so far (mean ± std over their
seeds), for a table still being made.

Example::

    causaltraj zoo runs/zoo/ethucy --metrics minADE_20 minFDE_20 minADE_1 --out runs/zoo/ethucy/zoo.md
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from pathlib import Path

from causaltraj.eval.sweep import add_pairs_argument, default_pairs, paired_differences
from causaltraj.eval.tables import atomic_write_text, markdown_table
from causaltraj.experiment.record import RunRecord, load_records
from causaltraj.tool_args import ToolParser


def _mean_std(values: Sequence[float]) -> str:
    if not values:
        return "–"
    if len(values) == 1:
        return f"{values[0]:.3f}"
    return f"{statistics.mean(values):.3f} ± {statistics.stdev(values):.3f}"


def _params(value: int | None) -> str:
    if value is None:
        return "–"
    return f"{value / 1e6:.2f} M" if value >= 1e6 else f"{value / 1e3:.0f} k"


def complete_seed_means(records: Sequence[RunRecord], axis_values: Sequence[str], metric: str) -> list[float]:
    """Per seed with a run on every one of ``axis_values`` holding ``metric``: the mean over those
    runs (``records`` of one config)."""
    by_seed: dict[int | None, dict[str, float]] = {}
    for r in records:
        if metric in r.metrics:
            by_seed.setdefault(r.seed, {})[r.axis] = r.metrics[metric]
    return [
        statistics.mean(values[a] for a in axis_values)
        for _, values in sorted(by_seed.items(), key=lambda kv: (kv[0] is None, kv[0]))
        if all(a in values for a in axis_values)
    ]


def zoo_table(records: Sequence[RunRecord], metrics: Sequence[str], pairs: Sequence[tuple[str, str]] = ()) -> str:
    """Markdown: the per-model table, then the paired differences of every ``X_causal − X`` and of
    ``pairs`` (``(BASE, OTHER)`` config names), then the TDE response (see the module docstring)."""
    if not records:
        raise ValueError("no finished runs: nothing to tabulate")
    axis_values = sorted({r.axis for r in records})
    by_config: dict[str, list[RunRecord]] = {}
    for r in records:
        by_config.setdefault(Path(r.config).stem, []).append(r)
    head = ["model", "seeds", "runs", *metrics, "params", "epochs (best, from 1)", "fit min / run", "weights from"]
    rows = []
    for name, rs in by_config.items():
        per_metric = {m: complete_seed_means(rs, axis_values, m) for m in metrics}
        complete = max((len(v) for v in per_metric.values()), default=0)
        trained = [r for r in rs if r.weights_from is None and r.epochs]
        params = next((r.params for r in rs if r.params is not None), None)
        epochs = (
            f"{statistics.mean(r.epochs for r in trained):.0f} "
            f"({statistics.mean((r.best_epoch or 0) + 1 for r in trained):.0f})"
            if trained
            else "–"
        )
        fits = [r.fit_seconds / 60 for r in trained if r.fit_seconds is not None]
        source = "–"
        reused = [r for r in rs if r.weights_from is not None]
        if reused:
            host = sorted({Path(r.weights_from).parents[1].name for r in reused if r.weights_from})
            alphas = [r.tde_alpha for r in reused if r.tde_alpha is not None]
            refits = [r.rescore_epoch for r in reused if r.rescore_epoch is not None]
            source = "/".join(host) + (f" (α = {statistics.mean(alphas):.2f})" if alphas else "")
            source += f" (refit epoch {statistics.mean(refits):.1f})" if refits else ""
        rows.append(
            [
                name,
                str(complete),
                f"{len(rs)} of {len({r.seed for r in rs}) * len(axis_values)}",
                *(_mean_std(per_metric[m]) for m in metrics),
                _params(params),
                epochs,
                f"{statistics.mean(fits):.1f}" if fits else "–",
                source,
            ]
        )
    lines = [
        f"Splits ({len(axis_values)}): {', '.join(a or 'all' for a in axis_values)}. Metrics: mean over the "
        "splits per seed, then mean ± std over the seeds that have every split (`seeds`).",
        "",
        markdown_table(head, rows),
    ]
    differences = paired_differences(records, list(dict.fromkeys([*default_pairs(records), *pairs])), metrics)
    tde = tde_response_table(records)
    refit = refit_table(records)
    return "\n".join(lines) + "\n" + differences + (f"\n{tde}\n" if tde else "") + (f"\n{refit}\n" if refit else "")


def refit_table(records: Sequence[RunRecord]) -> str:
    """Markdown: per config with recorded mode-score refits (``rescore_scores``), the validation
    minADE_1 (m) as trained (epoch 0) and at the kept epoch (means over runs), the mean change, the
    mean epoch kept and in how many runs an epoch above 0 was kept; ``""`` when no record holds one."""
    by_config: dict[str, list[RunRecord]] = {}
    for r in records:
        if r.rescore_scores:
            by_config.setdefault(Path(r.config).stem, []).append(r)
    if not by_config:
        return ""
    rows = []
    for name, runs in by_config.items():
        before = [r.rescore_scores[0] for r in runs]
        after = [r.rescore_scores[r.rescore_epoch or 0] for r in runs]
        rows.append(
            [
                name,
                str(len(runs)),
                f"{statistics.mean(before):.3f}",
                f"{statistics.mean(after):.3f}",
                f"{statistics.mean(a - b for a, b in zip(after, before)):+.3f}",
                f"{statistics.mean(r.rescore_epoch or 0 for r in runs):.1f}",
                f"{sum(1 for r in runs if (r.rescore_epoch or 0) > 0)} of {len(runs)}",
            ]
        )
    head = ["model", "runs", "val minADE_1 as trained", "after the refit", "change", "epoch kept", "kept epoch > 0"]
    return "The mode-score refit on validation (each run's refit; mean over runs):\n\n" + markdown_table(head, rows)


def tde_response_table(records: Sequence[RunRecord]) -> str:
    """Markdown: per TDE config with recorded calibrations, the validation minADE (metres, all modes)
    at α = 0, its mean change at each other candidate α, and the runs whose choice was above 0;
    ``""`` when no record holds a calibration. Runs calibrated over other candidates are an error."""
    # per config: each calibrated run with its curve (α text → score)
    by_config: dict[str, list[tuple[RunRecord, dict[str, float]]]] = {}
    for r in records:
        if r.tde_scores:
            by_config.setdefault(Path(r.config).stem, []).append((r, r.tde_scores))
    if not by_config:
        return ""
    rows, alphas = [], None
    for name, runs in by_config.items():
        grid = sorted(runs[0][1], key=float)
        for r, scores in runs:
            if sorted(scores, key=float) != grid:
                raise ValueError(f"{r.folder}: calibrated over α {sorted(scores, key=float)}, others over {grid}")
        if alphas is None:
            alphas = grid
        elif grid != alphas:
            raise ValueError(f"{name}: calibrated over α {grid}, other configs over {alphas}")
        if float(grid[0]) != 0.0:
            raise ValueError(f"{name}: its candidates {grid} lack α = 0, the host's own prediction")
        base = [scores[grid[0]] for _, scores in runs]
        changes = [statistics.mean(scores[a] - b for (_, scores), b in zip(runs, base)) for a in grid[1:]]
        chosen = sum(1 for r, _ in runs if (r.tde_alpha or 0.0) > 0)
        rows.append(
            [
                name,
                str(len(runs)),
                f"{statistics.mean(base):.3f}",
                *(f"{c:+.3f}" for c in changes),
                f"{chosen} of {len(runs)}",
            ]
        )
    head = ["model", "runs", "val minADE at α = 0", *(f"change at α = {a}" for a in (alphas or [])[1:]), "chose α > 0"]
    return (
        "The counterfactual's removal on validation (the TDE calibration of each run; mean over runs):\n\n"
        + markdown_table(head, rows)
    )


def split_table(records: Sequence[RunRecord], metrics: Sequence[str]) -> str:
    """Markdown: one row per (model, split) over the runs finished so far — mean ± std over their
    seeds, epochs trained (best, from 1) — for a table still being made."""
    groups: dict[tuple[str, str], list[RunRecord]] = {}
    for r in records:
        groups.setdefault((Path(r.config).stem, r.axis), []).append(r)
    rows = [
        [
            name,
            axis or "all",
            " ".join(str(r.seed) for r in rs),
            *(_mean_std([r.metrics[m] for r in rs if m in r.metrics]) for m in metrics),
            ", ".join(f"{r.epochs} ({(r.best_epoch or 0) + 1})" if r.epochs else "–" for r in rs),
        ]
        for (name, axis), rs in sorted(groups.items())
    ]
    return markdown_table(["model", "split", "seeds", *metrics, "epochs (best, from 1)"], rows)


def main(argv: Sequence[str]) -> int:
    parser = ToolParser(prog="causaltraj zoo", description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", help="a causaltraj sweep --out folder")
    parser.add_argument("--metrics", nargs="+", required=True, help="test metrics to tabulate, e.g. minADE_20")
    parser.add_argument("--configs", nargs="*", default=None, help="only these configs (file stems), in this order")
    parser.add_argument(
        "--seeds", nargs="*", type=int, default=None, help="only the runs of these seeds (e.g. those every model has)"
    )
    parser.add_argument("--out", default=None, help="also write the table to this markdown file")
    add_pairs_argument(parser)
    parser.add_argument(
        "--splits", action="store_true", help="then one row per model and split, over the runs finished so far"
    )
    args = parser.parse_args(list(argv))
    folder = Path(args.folder)
    if not folder.is_dir():
        parser.error(f"{folder}: no such folder (a causaltraj sweep --out folder)")
    records = load_records(sorted(folder.glob("*/*/seed*/result.json")))
    if args.configs is not None:
        order = {name: i for i, name in enumerate(args.configs)}
        records = sorted((r for r in records if Path(r.config).stem in order), key=lambda r: order[Path(r.config).stem])
    if args.seeds is not None:
        records = [r for r in records if r.seed in set(args.seeds)]
    if not records:
        which = " of the seeds asked for" if args.seeds is not None else ""
        parser.error(f"{folder}: no finished run (no */*/seed*/result.json{which})")
    missing = [m for m in args.metrics if not any(m in r.metrics for r in records)]
    if missing:
        known = sorted({m for r in records for m in r.metrics})
        parser.error(f"{folder}: no run reports {missing}; the runs report {known}")
    try:
        text = zoo_table(records, args.metrics, args.pairs)
    except ValueError as err:
        parser.error(f"{folder}: {err}")
    if args.splits:
        text += "\nPer split, the runs finished so far:\n\n" + split_table(records, args.metrics) + "\n"
    if args.out:
        atomic_write_text(Path(args.out), text)
    print(text)
    return 0
