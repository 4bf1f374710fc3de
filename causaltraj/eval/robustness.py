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

Writes ``robustness.md`` (``minADE_5/minFDE_5`` per model × condition as in the paper, then the
change of the first metric against ``clean``) and ``robustness.csv`` (one row per model × condition,
every test metric). Example::

    causaltraj eval robustness --configs configs/synthetic/gru.yaml configs/synthetic/causaltraj.yaml \\
        --ckpts runs/synthetic/gru/checkpoints/best.ckpt runs/synthetic/causaltraj/checkpoints/best.ckpt \\
        --out runs/eval/robustness
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from causaltraj.eval.compare import _build, evaluate_test, failure_message, fit_or_load, parse_run
from causaltraj.eval.tables import atomic_write_text, fmt, markdown_table, write_csv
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
            return Condition(spec, label, CurvatureNoise(alpha=alpha, delta=delta, dt=dt,
                                                         rederive_kinematics=not mode))
        if kind == "drop":
            fraction = float(value)
            return Condition(spec, f"drop {100 * fraction:g} %", DropFrames(fraction))
    except ValueError as exc:
        raise ValueError(f"condition {spec!r}: {exc}") from exc
    raise ValueError(f"condition {spec!r}: expected clean, noise:ALPHA[:positions] or drop:FRACTION")


@dataclass
class RobustnessResult:
    name: str
    config: str
    condition: str
    label: str
    metrics: dict[str, float] = field(default_factory=dict)
    error: str | None = None


def datamodule_dt(dm) -> float | None:
    """The datamodule's step length in seconds where it exposes one (``dt`` or ``config.dt``)."""
    for holder in (dm, getattr(dm, "config", None)):
        value = getattr(holder, "dt", None)
        if isinstance(value, (int, float)) and value > 0:
            return float(value)
    return None


def run_model(spec: str, conditions: list[str], seed: int, overrides: list[str], ckpt: str | None,
              out_dir: Path, delta: int = 1) -> list[RobustnessResult]:
    """Train (or load) one model and test it under every condition; failures become error rows."""
    name, config, own = parse_run(spec)
    results = [RobustnessResult(name, config, c, c) for c in conditions]
    try:
        cli = _build(config, seed, [*own, *overrides], run_dir=out_dir / name)
        dm = cli.datamodule
        ckpt, _ = fit_or_load(cli, name, out_dir, ckpt)
        base = list(dm.eval_transforms)
        dt = datamodule_dt(dm)
        for r in results:
            try:
                cond = parse_condition(r.condition, delta, dt)
                r.label = cond.label
                dm.eval_transforms = base + ([cond.transform] if cond.transform is not None else [])
                r.metrics = evaluate_test(cli, ckpt, seed)
            except Exception as exc:  # noqa: BLE001 - one failed condition is one error cell
                r.error = failure_message(exc)
            finally:
                dm.eval_transforms = base
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - a failed model (bad config: the parser exits)
        # is a row of errors, not a crash
        message = failure_message(exc)
        for r in results:
            r.error = r.error or message
    return results


def write_tables(results: list[RobustnessResult], out_dir: Path, metrics: list[str]) -> tuple[Path, Path]:
    """``robustness.md`` (wide: model × condition, ``m1/m2/...`` cells, then % change of ``metrics[0]``
    against ``clean``) and ``robustness.csv`` (long: one row per model × condition, all metrics)."""
    models = list(dict.fromkeys(r.name for r in results))
    conditions = list(dict.fromkeys(r.condition for r in results))
    labels = {c: parse_condition(c).label for c in conditions}
    cell = {(r.name, r.condition): r for r in results}

    def value(r: RobustnessResult) -> str:
        if r.error:
            return "error"
        return "/".join(fmt(r.metrics.get(m)) for m in metrics)

    wide = [[m, *[value(cell[(m, c)]) for c in conditions]] for m in models]
    md = [f"{'/'.join(metrics)} per model and test condition", "",
          markdown_table(["model", *[labels[c] for c in conditions]], wide)]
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
        md += ["", f"change of {primary} against clean", "",
               markdown_table(["model", *[labels[c] for c in conditions if c != "clean"]], rows)]
    errors = [f"- {r.name} / {r.label}: {r.error}" for r in results if r.error]
    if errors:
        md += ["", "errors:", *errors]
    out_dir.mkdir(parents=True, exist_ok=True)
    md_path = atomic_write_text(out_dir / "robustness.md", "\n".join(md) + "\n")
    names = sorted({k for r in results for k in r.metrics})
    csv_path = write_csv(out_dir / "robustness.csv", ["model", "config", "condition", *names, "error"],
                         [[r.name, r.config, r.condition, *[r.metrics.get(k) for k in names], r.error]
                          for r in results])
    return md_path, csv_path


def main(argv: list[str] | None = None) -> int:
    parser = ToolParser(prog="causaltraj eval robustness", description=__doc__.split("\n")[0])
    parser.add_argument("--configs", nargs="+", required=True,
                        help="configs (or NAME::CONFIG::OVERRIDES run specs, as `causaltraj compare`)")
    parser.add_argument("--ckpts", nargs="*", default=None, help="one checkpoint per config (else train)")
    parser.add_argument("--conditions", nargs="+", default=list(DEFAULT_CONDITIONS),
                        help="clean, noise:ALPHA[:positions], drop:FRACTION (default: the paper's five)")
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
    results: list[RobustnessResult] = []
    for i, spec in enumerate(args.configs):
        print(f"[robustness] {i + 1}/{len(args.configs)}: {spec}", flush=True)
        results += run_model(spec, args.conditions, args.seed, overrides,
                             args.ckpts[i] if args.ckpts else None, out, args.delta)
    md_path, csv_path = write_tables(results, out, args.metrics)
    print(md_path.read_text())
    print(f"[robustness] wrote {md_path} and {csv_path}")
    return 1 if all(r.error for r in results) else 0
