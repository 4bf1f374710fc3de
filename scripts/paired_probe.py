"""A probe's runs against the baseline runs they change, paired by seed, on validation and test.

A probe is a sweep of one config with one change (``--axis KEY=VALUE``) into its own folder; its
baseline is the same config's runs (or, with ``--base-config``, another config's) in another sweep
folder (e.g. a zoo table's). This pairs the
runs of ``BASE/<config>/<base axis>/seed<k>`` with ``PROBE/<config>/<probe axis>/seed<k>`` and prints

* the settings that differ between the two (from the records; the budget and data locations do not
  count, :mod:`causaltraj.experiment.run_settings`), so that a probe that changed more than it says
  is visible;
* one row per seed: each run's validation score (its early-stopping metric at the tested
  checkpoint: what a choice may look at), the test metrics and the epochs;
* the paired differences ``probe − base`` with their sign test (``val`` is the validation score).

    python scripts/paired_probe.py runs/zoo/apolloscape_decay runs/zoo/progressive_stages_apollo \
        --config causaltraj_host --metrics WSADE WSFDE

``--base-config`` pairs the probe with another config's runs (an ablation variant against the
model without the part it removes, say); the settings line then names the two configs, and the
differences of their contents where the records hold them.

Runs made on different machines differ by as much as a seed does (docs/real_data.md): pair runs
made on one machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path

from causaltraj.eval.sweep import paired_differences
from causaltraj.eval.tables import markdown_table
from causaltraj.experiment.record import RunRecord, load_records
from causaltraj.experiment.run_settings import settings_differences


def runs_of(folder: Path, config: str, axis: str | None) -> dict[int, RunRecord]:
    """The finished runs of ``config`` in the sweep folder ``folder`` by seed; ``axis`` names the
    axis value when the folder holds several (``SystemExit`` naming them otherwise)."""
    if not (folder / config).is_dir():
        made = sorted(p.name for p in folder.glob("*") if p.is_dir())
        raise SystemExit(f"{folder}: no runs of {config!r} (it holds {made})")
    values = sorted(p.name for p in (folder / config).glob("*") if p.is_dir())
    if axis is None:
        if len(values) != 1:
            raise SystemExit(
                f"{folder / config}: holds the axis values {values}; name one with --base-axis / --probe-axis"
            )
        axis = values[0]
    files = sorted((folder / config / axis).glob("seed*/result.json"))
    if not files:
        raise SystemExit(f"{folder / config / axis}: no finished run (seed*/result.json)")
    records = [r for r in load_records(files) if r.error is None]
    return {r.seed: r for r in records if r.seed is not None}


def setting_changes(base: Sequence[RunRecord], probe: Sequence[RunRecord]) -> list[str]:
    """Every settings difference between a base run and its probe (``base vs probe``) over the
    pairs, each once, or a note where a record holds no settings."""
    changes: list[str] = []
    for b, p in zip(base, probe, strict=True):
        if b.settings is None or p.settings is None:
            found = ["a record without settings (made before they were kept): not compared"]
        else:
            found = list(settings_differences(b.settings, p.settings)) or ["none"]
        changes += [f for f in found if f not in changes]
    return changes


def report(
    base_dir: Path,
    probe_dir: Path,
    config: str,
    metrics: Sequence[str],
    base_axis: str | None = None,
    probe_axis: str | None = None,
    base_config: str | None = None,
) -> str:
    base_config = base_config or config
    base, probe = runs_of(base_dir, base_config, base_axis), runs_of(probe_dir, config, probe_axis)
    seeds = sorted(set(base) & set(probe))
    if not seeds:
        raise SystemExit(
            f"no seed has a finished run in both {base_dir} ({sorted(base)}) and {probe_dir} ({sorted(probe)})"
        )
    for m in metrics:
        if not all(m in side[s].metrics for side in (base, probe) for s in seeds):
            known = sorted(set(base[seeds[0]].metrics) & set(probe[seeds[0]].metrics))
            raise SystemExit(f"test metric {m!r} is not in every paired run's record (they hold {known})")
    lines = [
        f"Base: {base_dir}/{base_config} (seeds {sorted(base)}); probe: {probe_dir}/{config} (seeds {sorted(probe)}); "
        f"paired over seeds {seeds}.",
        "",
        "Settings that differ (base vs probe): "
        + "; ".join(
            ([f"config: {base_config!r} vs {config!r}"] if base_config != config else [])
            + setting_changes([base[s] for s in seeds], [probe[s] for s in seeds])
        ),
        "",
    ]
    head = ["seed", "val (base)", "val (probe)"]
    for m in metrics:
        head += [f"{m} (base)", f"{m} (probe)"]
    head += ["epochs (best, from 0), base", "epochs (best, from 0), probe"]

    def cell(value: float | None) -> str:
        return "–" if value is None else f"{value:.3f}"

    rows = []
    for s in seeds:
        b, p = base[s], probe[s]
        row = [str(s), cell(b.val_score), cell(p.val_score)]
        for m in metrics:
            row += [cell(b.metrics.get(m)), cell(p.metrics.get(m))]
        row += [f"{b.epochs} ({b.best_epoch})", f"{p.epochs} ({p.best_epoch})"]
        rows.append(row)
    lines.append(markdown_table(head, rows))
    # the shared pairing code keys runs by config stem, axis and seed: relabel the two sides
    paired = []
    for label, side in (("base", base), ("probe", probe)):
        for s in seeds:
            r = side[s]
            extra = {"val": r.val_score} if r.val_score is not None else {}
            paired.append(dataclasses.replace(r, config=label, axis="", metrics={**r.metrics, **extra}))
    if len(seeds) < 2:
        lines += ["", "Paired differences need two paired seeds or more: one is not a comparison."]
    else:
        lines.append(paired_differences(paired, [("base", "probe")], ["val", *metrics]))
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("base", type=Path, help="the sweep folder of the baseline runs")
    parser.add_argument("probe", type=Path, help="the sweep folder of the probe's runs")
    parser.add_argument("--config", required=True, help="the probe's config (file stem); the base's too by default")
    parser.add_argument("--base-config", help="the base folder's config, when it is not --config")
    parser.add_argument("--metrics", nargs="+", required=True, help="test metrics, e.g. WSADE WSFDE")
    parser.add_argument("--base-axis", help="the base folder's axis value (when it holds several)")
    parser.add_argument("--probe-axis", help="the probe folder's axis value (when it holds several)")
    args = parser.parse_args(argv)
    print(report(args.base, args.probe, args.config, args.metrics, args.base_axis, args.probe_axis, args.base_config))
    return 0


if __name__ == "__main__":
    sys.exit(main())
