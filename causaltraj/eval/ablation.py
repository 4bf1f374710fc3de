"""``causaltraj eval ablation``: variants A–E of the native model on one dataset (paper Tables 7–8).

Each variant is the config with ``--model.init_args.model.init_args.variant=V`` (``--variant-arg``
changes the key), trained with the same seed and budget and tested on every ``--splits`` value, through
the machinery of ``causaltraj compare`` (failed runs are rows with their error; finished variants
and splits are stored under ``OUT/<variant>/results/`` and skipped when the command is rerun). Variants
(:class:`causaltraj.models.CausalTraj`): A = no BEV encoder, B = single-stage anchor fusion,
C = no dual-scale fusion, D = no causal inference (no backdoor, no counterfactual, no dual scale),
E = the full model.

Writes ``ablation.md`` (one row per variant, the chosen metrics per split, and each variant's change
against E) and ``ablation.csv`` (one row per variant × split, every metric). Example::

    causaltraj eval ablation --config configs/synthetic/causaltraj.yaml --splits iid shifted \\
        --max-epochs 6 --out runs/eval/ablation
"""

from __future__ import annotations

from pathlib import Path

from causaltraj.eval.compare import run_config
from causaltraj.eval.tables import atomic_write_text, fmt, markdown_table, write_csv
from causaltraj.experiment.protocol import checking_settings_only
from causaltraj.experiment.record import RunRecord
from causaltraj.tool_args import ToolParser

VARIANTS: dict[str, str] = {
    "A": "no BEV encoder",
    "B": "single-stage anchor",
    "C": "no dual-scale fusion",
    "D": "no causal inference",
    "E": "full model",
}


def variant_spec(config: str, variant: str, variant_arg: str) -> str:
    """The ``compare`` run spec of one variant."""
    return f"{variant}::{config}::{variant_arg}={variant}"


def write_tables(
    results: list[RunRecord], out_dir: Path, metrics: list[str], reference: str = "E"
) -> tuple[Path, Path]:
    variants = list(dict.fromkeys(r.name for r in results))
    splits = list(dict.fromkeys(r.split for r in results))
    by = {(r.name, r.split): r for r in results}
    header = ["variant", "components", *[f"{m} {s}" for s in splits for m in metrics], "params"]
    rows = []
    for v in variants:
        cells = [by[(v, s)] for s in splits]
        rows.append(
            [
                v,
                VARIANTS.get(v, ""),
                *[("error" if c.error else fmt(c.metrics.get(m))) for c in cells for m in metrics],
                "—" if cells[0].params is None else f"{cells[0].params:,}",
            ]
        )
    md = [markdown_table(header, rows)]
    if reference in variants:
        primary = metrics[0]
        rel_rows = []
        for v in variants:
            row = [v]
            for s in splits:
                a, b = by[(v, s)].metrics.get(primary), by[(reference, s)].metrics.get(primary)
                row.append("—" if a is None or not b else f"{100 * (a / b - 1):+.1f} %")
            rel_rows.append(row)
        md += [
            "",
            f"change of {primary} against variant {reference}",
            "",
            markdown_table(["variant", *splits], rel_rows),
        ]
    errors = [f"- {r.name} / {r.split}: {r.error}" for r in results if r.error]
    if errors:
        md += ["", "errors:", *errors]
    md_path = atomic_write_text(out_dir / "ablation.md", "\n".join(md) + "\n")
    names = sorted({k for r in results for k in r.metrics})
    csv_path = write_csv(
        out_dir / "ablation.csv",
        ["variant", "split", *names, "params", "fit_s", "error"],
        [[r.name, r.split, *[r.metrics.get(k) for k in names], r.params, r.fit_seconds, r.error] for r in results],
    )
    return md_path, csv_path


def main(argv: list[str] | None = None) -> int:
    parser = ToolParser(prog="causaltraj eval ablation", description=__doc__.split("\n")[0])
    parser.add_argument("--config", required=True, help="config of the native model")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), help="default: A B C D E")
    parser.add_argument("--variant-arg", default="--model.init_args.model.init_args.variant")
    parser.add_argument("--splits", nargs="+", default=["iid"], help="values of the datamodule's split argument")
    parser.add_argument("--split-arg", default="test_split")
    parser.add_argument("--metrics", nargs="+", default=["minADE_5", "minFDE_5"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-epochs", type=int, default=None)
    parser.add_argument("--out", default="runs/eval/ablation")
    parser.add_argument("overrides", nargs="*", help="extra CLI overrides for every variant, after --")
    args = parser.parse_args(argv)
    overrides = list(args.overrides)
    if args.max_epochs is not None:
        overrides += ["--trainer.max_epochs", str(args.max_epochs)]
    out = Path(args.out)
    results: list[RunRecord] = []
    with checking_settings_only():  # every run folder against its settings, before the first run
        for v in args.variants:
            spec = variant_spec(args.config, v, args.variant_arg)
            run_config(spec, args.splits, args.split_arg, args.seed, overrides, None, 0, out)
    for i, v in enumerate(args.variants):
        print(f"[ablation] {i + 1}/{len(args.variants)}: variant {v}", flush=True)
        results += run_config(
            variant_spec(args.config, v, args.variant_arg),
            args.splits,
            args.split_arg,
            args.seed,
            overrides,
            None,
            3,
            out,
        )
    md_path, csv_path = write_tables(results, out, args.metrics)
    print(md_path.read_text())
    print(f"[ablation] wrote {md_path} and {csv_path}")
    return 1 if all(r.error for r in results) else 0
