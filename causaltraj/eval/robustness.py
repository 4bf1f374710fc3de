"""``causaltraj eval robustness``: accuracy under test-time perturbations (paper Table 5).

For each model (a config, trained here or loaded with ``--ckpts``) and each condition, the test loop
runs with the condition's transform appended to the datamodule's ``eval_transforms`` (seeded by the
datamodule's ``transform_seed``). The draws are keyed by sample id
(:class:`~causaltraj.data.random_source.SampleKeyedRandom`), so every model sees exactly the same
perturbed inputs, whatever its batch size or number of processes, and the conditions of one kind
share their random numbers (α = 16 is α = 8's noise doubled): the differences between cells are the
models' and the strengths', not sampling noise of the perturbation.

* ``clean``: the test split as it is;
* ``noise:A``: :class:`~causaltraj.data.transforms.CurvatureNoise` with α = A (paper: 8, 16),
  velocities/accelerations re-derived from the noisy positions; ``noise:A:positions`` perturbs the
  positions only;
* ``drop:F``: :class:`~causaltraj.data.transforms.DropFrames` with fraction F (paper: 0.2, 0.4).

Resumable: each (model, condition) result is stored under ``OUT/<name>/results/`` when finished and
skipped when the command is rerun (:func:`causaltraj.experiment.run_conditions`).

Writes ``robustness.md`` (``minADE_5/minFDE_5`` per model × condition as in the paper, then the
change of the first metric against ``clean``) and ``robustness.csv`` (one row per model × condition,
every test metric). Example::

    causaltraj eval robustness --configs configs/synthetic/gru.yaml configs/synthetic/causaltraj.yaml \\
        --ckpts runs/synthetic/gru/checkpoints/best.ckpt runs/synthetic/causaltraj/checkpoints/best.ckpt \\
        --out runs/eval/robustness
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from causaltraj.eval.tables import atomic_write_text, fmt, markdown_table, write_csv
from causaltraj.experiment.factory import datamodule_dt, parse_run
from causaltraj.experiment.protocol import TestCondition, checking_settings_only, run_conditions
from causaltraj.experiment.record import RunRecord
from causaltraj.tool_args import ToolParser

if TYPE_CHECKING:  # the transforms (torch) are imported where used: `--help` starts fast
    from causaltraj.data.transforms import BatchTransform

DEFAULT_CONDITIONS = ("clean", "noise:8", "noise:16", "drop:0.2", "drop:0.4")


@dataclass
class Condition:
    """A named test-time perturbation (``transform`` ``None`` = clean)."""

    spec: str
    label: str
    transform: BatchTransform | None


def parse_condition(spec: str, delta: int = 1, dt: float | None = None) -> Condition:
    """``clean`` | ``noise:ALPHA`` | ``noise:ALPHA:positions`` | ``drop:FRACTION`` → :class:`Condition`
    (``:positions``: noisy positions, clean velocity/acceleration columns)."""
    from causaltraj.data.transforms import CurvatureNoise, DropFrames

    kind, _, value = spec.partition(":")
    try:
        if kind == "clean" and not value:
            return Condition(spec, "clean", None)
        if kind == "noise":
            alpha_text, _, mode = value.partition(":")
            if mode not in ("", "positions"):
                raise ValueError(f"unknown noise mode {mode!r} (only 'positions')")
            alpha = float(alpha_text)
            label = f"noise α={alpha:g}" + (" (positions only)" if mode else "")
            return Condition(spec, label, CurvatureNoise(alpha=alpha, delta=delta, dt=dt, rederive_kinematics=not mode))
        if kind == "drop":
            fraction = float(value)
            return Condition(spec, f"drop {100 * fraction:g} %", DropFrames(fraction))
    except ValueError as exc:
        raise ValueError(f"condition {spec!r}: {exc}") from exc
    raise ValueError(f"condition {spec!r}: expected clean, noise:ALPHA[:positions] or drop:FRACTION")


def perturbation(spec: str, delta: int = 1) -> TestCondition:
    """The test condition of ``spec``: its transform appended to the datamodule's
    ``eval_transforms`` for the test (the datamodule's own step length ``dt`` feeds the curvature
    noise), the original list restored afterwards."""
    saved: dict[str, list] = {}

    def apply(dm) -> None:
        saved["base"] = list(dm.eval_transforms)
        cond = parse_condition(spec, delta, datamodule_dt(dm))
        dm.eval_transforms = saved["base"] + ([cond.transform] if cond.transform is not None else [])

    def restore(dm) -> None:
        if "base" in saved:
            dm.eval_transforms = saved.pop("base")

    return TestCondition(key=f"condition={spec}", fields={"condition": spec}, apply=apply, restore=restore)


def run_model(
    spec: str, conditions: list[str], seed: int, overrides: list[str], ckpt: str | None, out_dir: Path, delta: int = 1
) -> list[RunRecord]:
    """Train (or resume, or load) one model in ``out_dir/<name>`` and test it under every
    condition; failures become error rows, finished conditions are stored and skipped on a rerun."""
    name, config, own = parse_run(spec)
    return run_conditions(
        name,
        config,
        [*own, *overrides],
        seed,
        out_dir / name,
        [perturbation(c, delta) for c in conditions],
        ckpt=ckpt,
        extra_settings={"delta": delta},
    )


def label(spec: str) -> str:
    """The table heading of condition ``spec`` (the spec itself if it does not parse)."""
    try:
        return parse_condition(spec).label
    except ValueError:
        return spec


def write_tables(results: list[RunRecord], out_dir: Path, metrics: list[str]) -> tuple[Path, Path]:
    """``robustness.md`` (wide: model × condition, ``m1/m2/...`` cells, then % change of ``metrics[0]``
    against ``clean``) and ``robustness.csv`` (long: one row per model × condition, all metrics)."""
    models = list(dict.fromkeys(r.name for r in results))
    conditions = list(dict.fromkeys(r.condition for r in results))
    labels = {c: label(c) for c in conditions}
    cell = {(r.name, r.condition): r for r in results}

    def value(r: RunRecord) -> str:
        if r.error:
            return "error"
        return "/".join(fmt(r.metrics.get(m)) for m in metrics)

    wide = [[m, *[value(cell[(m, c)]) for c in conditions]] for m in models]
    md = [
        f"{'/'.join(metrics)} per model and test condition",
        "",
        markdown_table(["model", *[labels[c] for c in conditions]], wide),
    ]
    primary = metrics[0]
    if "clean" in conditions and len(conditions) > 1:
        rows = []
        for m in models:
            clean = cell[(m, "clean")].metrics.get(primary)
            row = [m]
            for c in conditions:
                if c == "clean":
                    continue
                v = cell[(m, c)].metrics.get(primary)
                row.append("—" if v is None or not clean else f"{100 * (v / clean - 1):+.1f} %")
            rows.append(row)
        md += [
            "",
            f"change of {primary} against clean",
            "",
            markdown_table(["model", *[labels[c] for c in conditions if c != "clean"]], rows),
        ]
    errors = [f"- {r.name} / {labels[r.condition]}: {r.error}" for r in results if r.error]
    if errors:
        md += ["", "errors:", *errors]
    out_dir.mkdir(parents=True, exist_ok=True)
    md_path = atomic_write_text(out_dir / "robustness.md", "\n".join(md) + "\n")
    names = sorted({k for r in results for k in r.metrics})
    csv_path = write_csv(
        out_dir / "robustness.csv",
        ["model", "config", "condition", *names, "error"],
        [[r.name, r.config, r.condition, *[r.metrics.get(k) for k in names], r.error] for r in results],
    )
    return md_path, csv_path


def main(argv: list[str] | None = None) -> int:
    parser = ToolParser(prog="causaltraj eval robustness", description=__doc__.split("\n")[0])
    parser.add_argument(
        "--configs",
        nargs="+",
        required=True,
        help="configs (or NAME::CONFIG::OVERRIDES run specs, as `causaltraj compare`)",
    )
    parser.add_argument("--ckpts", nargs="*", default=None, help="one checkpoint per config (else train)")
    parser.add_argument(
        "--conditions",
        nargs="+",
        default=list(DEFAULT_CONDITIONS),
        help="clean, noise:ALPHA[:positions], drop:FRACTION (default: the paper's five)",
    )
    parser.add_argument("--metrics", nargs="+", default=["minADE_5", "minFDE_5"], help="metrics in the cells")
    parser.add_argument("--delta", type=int, default=1, help="step offset δ of the curvature term")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-epochs", type=int, default=None, help="training budget when training here")
    parser.add_argument("--out", default="runs/eval/robustness")
    parser.add_argument("overrides", nargs="*", help="extra CLI overrides for every config, after --")
    args = parser.parse_args(argv)
    if args.ckpts is not None and len(args.ckpts) != len(args.configs):
        parser.error("--ckpts needs one checkpoint per config")
    for c in args.conditions:
        try:
            parse_condition(c)
        except ValueError as exc:
            parser.error(str(exc))
    overrides = list(args.overrides)
    if args.max_epochs is not None:
        overrides += ["--trainer.max_epochs", str(args.max_epochs)]
    out = Path(args.out)
    results: list[RunRecord] = []
    with checking_settings_only():  # every run folder against its settings, before the first run
        for i, spec in enumerate(args.configs):
            ckpt = args.ckpts[i] if args.ckpts else None
            run_model(spec, args.conditions, args.seed, overrides, ckpt, out, args.delta)
    for i, spec in enumerate(args.configs):
        print(f"[robustness] {i + 1}/{len(args.configs)}: {spec}", flush=True)
        results += run_model(
            spec, args.conditions, args.seed, overrides, args.ckpts[i] if args.ckpts else None, out, args.delta
        )
    md_path, csv_path = write_tables(results, out, args.metrics)
    print(md_path.read_text())
    print(f"[robustness] wrote {md_path} and {csv_path}")
    return 1 if all(r.error for r in results) else 0
