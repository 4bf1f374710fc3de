"""``causaltraj compare``: train (or load) several configs on one dataset with the same seed and budget,
evaluate each on chosen test splits, and write a markdown table and a CSV.

Columns: every test metric, parameters (all, frozen ones included: they run at inference), latency
per scene on the CPU (batch 1, median of repeated forward passes, measured in this one process so
the models are comparable; torch's thread count applies), and for each wrapped
config ``X_causal.yaml`` the relative change against its host ``X.yaml`` when both are in the list.
A run that fails is reported in the table with its error, never dropped.

Resumable: each (config, split) result is stored as ``OUT/<name>/results/<split>.json`` when it is
finished (:func:`causaltraj.experiment.run_conditions`) and an interrupted training resumes from
its ``last.ckpt``; rerunning the same command skips what is done (a new ``--out`` starts over).

Example::

    causaltraj compare --configs configs/synthetic/gru.yaml configs/synthetic/gru_causal.yaml \\
        --splits iid shifted --max-epochs 8 --out runs/compare/synthetic

A run is a config path, or ``NAME::CONFIG::OVERRIDE ...`` for a variant of a config under its own
name, e.g. ``causaltraj_D::configs/synthetic/causaltraj.yaml::--model.init_args.model.init_args.variant=D``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from causaltraj.eval.tables import atomic_write_text, fmt, markdown_table, write_csv
from causaltraj.experiment.factory import parse_run
from causaltraj.experiment.protocol import TestCondition, checking_settings_only, run_conditions
from causaltraj.experiment.record import RunRecord
from causaltraj.tool_args import ToolParser


def split_condition(split: str, split_arg: str) -> TestCondition:
    """The test condition "the datamodule's ``split_arg`` is ``split``" (the test set is rebuilt;
    the datamodule validates the value)."""

    def apply(dm) -> None:
        if not hasattr(dm, split_arg):
            raise ValueError(
                f"{type(dm).__name__} has no attribute {split_arg!r} to select the test split (set --split-arg)"
            )
        setattr(dm, split_arg, split)
        dm.datasets.pop("test", None)

    return TestCondition(key=f"split={split}", fields={"split": split}, apply=apply)


def run_config(
    spec: str,
    splits: Sequence[str],
    split_arg: str,
    seed: int,
    overrides: Sequence[str],
    ckpt: str | None,
    latency_repeats: int,
    out_dir: Path,
) -> list[RunRecord]:
    """Train (or resume, or load ``ckpt``) one run spec in ``out_dir/<name>`` and test it on every
    split; the latency (ms per scene, CPU, batch 1) is measured once per run."""
    name, config, own = parse_run(spec)
    return run_conditions(
        name,
        config,
        [*own, *overrides],
        seed,
        out_dir / name,
        [split_condition(s, split_arg) for s in splits],
        ckpt=ckpt,
        latency_repeats=latency_repeats,
        extra_settings={"split_arg": split_arg},
    )


def relative_changes(results: Sequence[RunRecord], pairs: dict[str, str]) -> dict[tuple[str, str], dict[str, float]]:
    """For wrapped rows: (value − host value) / host value per metric, against the host of the same
    split. Hosts: ``pairs[name]`` if given, else ``X`` for a config named ``X_causal``."""
    by_key = {(r.name, r.split): r for r in results if r.error is None}
    rel = {}
    for (name, split), r in by_key.items():
        host_name = pairs.get(name, name.removesuffix("_causal") if name.endswith("_causal") else None)
        host = by_key.get((host_name, split)) if host_name else None
        if host is not None:
            rel[(name, split)] = {
                k: (v - host.metrics[k]) / host.metrics[k] for k, v in r.metrics.items() if host.metrics.get(k)
            }
    return rel


def write_tables(
    results: Sequence[RunRecord], out_dir: Path, primary: str, pairs: dict[str, str] | None = None
) -> tuple[Path, Path]:
    """``compare.md`` (one row per run × split, then the gap between the first and last split per
    model on ``primary``) and ``compare.csv`` (the same rows, unformatted)."""
    metric_names = sorted({k for r in results for k in r.metrics})
    rel = relative_changes(results, pairs or {})
    header = ["model", "split", *metric_names, "params", "latency_ms", "fit_s", f"Δ{primary} vs host", "error"]
    rows = []
    for r in results:
        change = rel.get((r.name, r.split), {}).get(primary)
        rows.append(
            [
                r.name,
                r.split,
                *[fmt(r.metrics.get(m)) for m in metric_names],
                "—" if r.params is None else f"{r.params:,}",
                fmt(r.latency_ms, 2),
                fmt(r.fit_seconds, 0),
                "—" if change is None else f"{100 * change:+.1f} %",
                r.error or "",
            ]
        )
    md = [markdown_table(header, rows)]
    splits = list(dict.fromkeys(r.split for r in results))
    if len(splits) >= 2:  # the generalisation gap per model on the primary metric
        gaps = []
        for name in dict.fromkeys(r.name for r in results):
            a = next((r for r in results if r.name == name and r.split == splits[0]), None)
            b = next((r for r in results if r.name == name and r.split == splits[-1]), None)
            if a and b and primary in a.metrics and primary in b.metrics:
                gap = b.metrics[primary] / a.metrics[primary] - 1
                gaps.append([name, f"{a.metrics[primary]:.3f}", f"{b.metrics[primary]:.3f}", f"{100 * gap:+.1f} %"])
        md += ["", markdown_table(["model", f"{primary} {splits[0]}", f"{primary} {splits[-1]}", "gap"], gaps)]
    md_path = atomic_write_text(out_dir / "compare.md", "\n".join(md) + "\n")
    csv_rows = []
    for r in results:
        change = rel.get((r.name, r.split), {}).get(primary)
        csv_rows.append(
            [
                r.name,
                r.split,
                *[r.metrics.get(m, "") for m in metric_names],
                r.params or "",
                r.latency_ms or "",
                r.fit_seconds or "",
                "" if change is None else change,
                r.error or "",
            ]
        )
    csv_path = write_csv(
        out_dir / "compare.csv",
        ["model", "split", *metric_names, "params", "latency_ms", "fit_s", f"rel_{primary}", "error"],
        csv_rows,
    )
    return md_path, csv_path


def main(argv: list[str] | None = None) -> int:
    parser = ToolParser(prog="causaltraj compare", description=__doc__.split("\n")[0])
    parser.add_argument("--configs", nargs="+", required=True, help="YAML configs to compare")
    parser.add_argument("--splits", nargs="+", default=["iid"], help="values of the datamodule's split argument")
    parser.add_argument("--split-arg", default="test_split", help="datamodule attribute that selects the test split")
    parser.add_argument("--ckpts", nargs="*", default=None, help="evaluate these checkpoints instead of training")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-epochs", type=int, default=None, help="same training budget for every config")
    parser.add_argument("--primary", default="minADE_5", help="metric for the relative change and the gap")
    parser.add_argument(
        "--pair",
        nargs="*",
        default=[],
        metavar="WRAPPED=HOST",
        help="host of a wrapped config, by config name (default: X for X_causal)",
    )
    parser.add_argument("--latency-repeats", type=int, default=30)
    parser.add_argument("--out", default="runs/compare")
    parser.add_argument("overrides", nargs="*", help="extra CLI overrides for every config, after --")
    args = parser.parse_args(argv)
    if args.ckpts is not None and len(args.ckpts) != len(args.configs):
        parser.error("--ckpts needs one checkpoint per config")
    overrides = list(args.overrides)
    if args.max_epochs is not None:
        overrides += ["--trainer.max_epochs", str(args.max_epochs)]
    results: list[RunRecord] = []
    # every run folder is checked against its settings before the first run starts
    with checking_settings_only():
        for i, config in enumerate(args.configs):
            ckpt = args.ckpts[i] if args.ckpts else None
            run_config(config, args.splits, args.split_arg, args.seed, overrides, ckpt, 0, Path(args.out))
    for i, config in enumerate(args.configs):
        print(f"[compare] {i + 1}/{len(args.configs)}: {config}", flush=True)
        ckpt = args.ckpts[i] if args.ckpts else None
        results += run_config(
            config, args.splits, args.split_arg, args.seed, overrides, ckpt, args.latency_repeats, Path(args.out)
        )
    pairs = dict(p.split("=", 1) for p in args.pair)
    md_path, csv_path = write_tables(results, Path(args.out), args.primary, pairs)
    print(md_path.read_text())
    print(f"[compare] wrote {md_path} and {csv_path}")
    return 1 if all(r.error for r in results) else 0
