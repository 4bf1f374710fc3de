"""``causaltraj compare``: train (or load) several configs on one dataset with the same seed and budget,
evaluate each on chosen test splits, and write a markdown table and a CSV.

Columns: every test metric, parameters (all, frozen ones included: they run at inference), latency
per scene on the CPU (batch 1, median of repeated forward passes, measured in this one process so
the models are comparable; torch's thread count applies), and for each wrapped
config ``X_causal.yaml`` the relative change against its host ``X.yaml`` when both are in the list.
A run that fails is reported in the table with its error, never dropped.

Example::

    causaltraj compare --configs configs/synthetic/gru.yaml configs/synthetic/gru_causal.yaml \\
        --splits iid shifted --max-epochs 8 --out runs/compare/synthetic

A run is a config path, or ``NAME::CONFIG::OVERRIDE ...`` for a variant of a config under its own
name, e.g. ``causaltraj_D::configs/synthetic/causaltraj.yaml::--model.init_args.model.init_args.variant=D``.
"""

from __future__ import annotations

import statistics
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from causaltraj.eval.tables import atomic_write_text as _atomic_write
from causaltraj.eval.tables import write_csv
from causaltraj.tool_args import ToolParser

if TYPE_CHECKING:  # torch is imported where it is used, so that `causaltraj compare --help` starts fast
    import torch


@dataclass
class RunResult:
    name: str
    config: str
    split: str
    metrics: dict[str, float] = field(default_factory=dict)
    params: int | None = None
    latency_ms: float | None = None
    fit_seconds: float | None = None
    error: str | None = None


def _build(config: str, seed: int, overrides: list[str], run_dir: Path | None = None):
    """The CLI's classes for ``config`` without running a subcommand. ``run_dir``: the folder that
    this run's logs and checkpoints go to (tools that train or test pass one under their ``--out``);
    without it nothing may be written (building only)."""
    from causaltraj.data.datamodule import TrajectoryDataModule
    from causaltraj.tasks.trajectory import TrajectoryTask
    from causaltraj.trainer_cli import CausalTrajCLI

    args = ["--config", config, "--seed_everything", str(seed), *overrides]
    return CausalTrajCLI(TrajectoryTask, TrajectoryDataModule, subclass_mode_model=True,
                         subclass_mode_data=True, run=False, args=args, save_config_callback=None,
                         auto_configure_optimizers=False, run_dir=run_dir)


def _latency_ms(model: torch.nn.Module, datamodule, repeats: int) -> float:
    """Median wall time of one forward pass on one scene (ms), over ``repeats`` test scenes."""
    import torch

    from causaltraj.data.batch import collate_samples

    dataset = datamodule.datasets["test"]
    model.eval()
    times = []
    warmup = min(3, len(dataset) - 1)
    with torch.no_grad():
        for i in range(min(repeats + warmup, len(dataset))):
            batch = collate_samples([dataset[i]])
            start = time.perf_counter()
            model(batch)
            if i >= warmup:  # the first calls warm up allocators and kernels
                times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def parse_run(spec: str) -> tuple[str, str, list[str]]:
    """``CONFIG`` or ``NAME::CONFIG::OVERRIDE ...`` → (name, config, overrides)."""
    if "::" not in spec:
        return Path(spec).stem, spec, []
    parts = spec.split("::")
    if len(parts) != 3 or not parts[0] or not parts[1]:
        raise ValueError(f"run spec {spec!r}: expected NAME::CONFIG::OVERRIDES")
    return parts[0], parts[1], parts[2].split()


def fit_or_load(cli, name: str, out_dir: Path, ckpt: str | None) -> tuple[str | None, float]:
    """Train the CLI's task unless ``ckpt`` is given. The CLI must have been built with
    ``run_dir=out_dir / name`` (:func:`_build`): checkpoints then go to ``out_dir/name/checkpoints``
    and logs to ``out_dir/name/logs``, never into the config's own run folders. Returns
    (checkpoint to evaluate, fit seconds)."""
    trainer = cli.trainer
    for cb in trainer.checkpoint_callbacks:  # a CLI built without run_dir: still keep them in out_dir
        if not str(cb.dirpath).startswith(str(out_dir / name)):
            cb.dirpath = str(out_dir / name / "checkpoints")
    start = time.perf_counter()
    if ckpt is None:
        trainer.fit(cli.model, datamodule=cli.datamodule)
        ckpt = getattr(trainer.checkpoint_callback, "best_model_path", None) or None
    return ckpt, time.perf_counter() - start


def evaluate_test(cli, ckpt: str | None, seed: int | None = None) -> dict[str, float]:
    """One ``trainer.test`` run of the CLI's task and datamodule as they are now: ``test/`` metrics
    (prefix removed, the loss left out). With ``seed``, torch's global generator is seeded first, so
    models that sample at inference (the diffusion backdoor's strata) give the same draws in every
    run and the result is a function of checkpoint, data and seed."""
    import torch

    if seed is not None:
        torch.manual_seed(seed)
    out = cli.trainer.test(cli.model, datamodule=cli.datamodule, ckpt_path=ckpt, verbose=False)[0]
    return {k.removeprefix("test/"): float(v) for k, v in out.items() if k != "test/loss"}


def failure_message(exc: BaseException) -> str:
    """One line for a table cell, after printing the traceback."""
    traceback.print_exc()
    return f"{type(exc).__name__}: {exc}".replace("\n", " ")[:300]


def run_config(spec: str, splits: list[str], split_arg: str, seed: int, overrides: list[str],
               ckpt: str | None, latency_repeats: int, out_dir: Path) -> list[RunResult]:
    name, config, own = parse_run(spec)
    overrides = [*own, *overrides]
    results = [RunResult(name, config, s) for s in splits]
    try:
        cli = _build(config, seed, overrides, run_dir=out_dir / name)
        task, dm = cli.model, cli.datamodule
        ckpt, fit_seconds = fit_or_load(cli, name, out_dir, ckpt)
        params = sum(p.numel() for p in task.model.parameters())  # frozen parts run at inference too
        if not hasattr(dm, split_arg):
            raise ValueError(f"{type(dm).__name__} has no attribute {split_arg!r} to select the test split "
                             "(set --split-arg)")
        latency = None
        for r in results:
            setattr(dm, split_arg, r.split)
            dm.datasets.pop("test", None)  # rebuilt for the new split (the datamodule validates the value)
            r.metrics = evaluate_test(cli, ckpt, seed)
            if latency is None:  # on the CPU, where trainer.test leaves the model; once per config
                latency = _latency_ms(task.model.cpu(), dm, latency_repeats)
            r.params, r.fit_seconds, r.latency_ms = params, fit_seconds, latency
    except Exception as exc:  # noqa: BLE001 - a failed run is a row of the table, not a crash
        message = failure_message(exc)
        for r in results:
            r.error = message
    return results


def _relative(results: list[RunResult], pairs: dict[str, str]) -> dict[tuple[str, str], dict[str, float]]:
    """For wrapped rows: (value − host value) / host value per metric, against the host of the same
    split. Hosts: ``pairs[name]`` if given, else ``X`` for a config named ``X_causal``."""
    by_key = {(r.name, r.split): r for r in results if r.error is None}
    rel = {}
    for (name, split), r in by_key.items():
        host_name = pairs.get(name, name.removesuffix("_causal") if name.endswith("_causal") else None)
        host = by_key.get((host_name, split)) if host_name else None
        if host is not None:
            rel[(name, split)] = {k: (v - host.metrics[k]) / host.metrics[k] for k, v in r.metrics.items()
                                  if host.metrics.get(k)}
    return rel


def _fmt(v: float | None, digits: int = 3) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def write_tables(results: list[RunResult], out_dir: Path, primary: str,
                 pairs: dict[str, str] | None = None) -> tuple[Path, Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    metric_names = sorted({k for r in results for k in r.metrics})
    rel = _relative(results, pairs or {})
    header = ["model", "split", *metric_names, "params", "latency_ms", "fit_s", f"Δ{primary} vs host", "error"]
    rows = []
    for r in results:
        change = rel.get((r.name, r.split), {}).get(primary)
        rows.append([r.name, r.split, *[_fmt(r.metrics.get(m)) for m in metric_names],
                     "—" if r.params is None else f"{r.params:,}", _fmt(r.latency_ms, 2), _fmt(r.fit_seconds, 0),
                     "—" if change is None else f"{100 * change:+.1f} %", r.error or ""])
    md = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    md += ["| " + " | ".join(row) + " |" for row in rows]
    splits = list(dict.fromkeys(r.split for r in results))
    if len(splits) >= 2:  # the generalisation gap per model on the primary metric
        md += ["", f"| model | {primary} {splits[0]} | {primary} {splits[-1]} | gap |", "|---|---|---|---|"]
        for name in dict.fromkeys(r.name for r in results):
            a = next((r for r in results if r.name == name and r.split == splits[0]), None)
            b = next((r for r in results if r.name == name and r.split == splits[-1]), None)
            if a and b and primary in a.metrics and primary in b.metrics:
                gap = b.metrics[primary] / a.metrics[primary] - 1
                md.append(f"| {name} | {a.metrics[primary]:.3f} | {b.metrics[primary]:.3f} | {100 * gap:+.1f} % |")
    md_path, csv_path = out_dir / "compare.md", out_dir / "compare.csv"
    _atomic_write(md_path, "\n".join(md) + "\n")
    rows = []
    for r in results:
        change = rel.get((r.name, r.split), {}).get(primary)
        rows.append([r.name, r.split, *[r.metrics.get(m, "") for m in metric_names], r.params or "",
                     r.latency_ms or "", r.fit_seconds or "", "" if change is None else change, r.error or ""])
    write_csv(csv_path, ["model", "split", *metric_names, "params", "latency_ms", "fit_s", f"rel_{primary}", "error"],
              rows)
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
    parser.add_argument("--pair", nargs="*", default=[], metavar="WRAPPED=HOST",
                        help="host of a wrapped config, by config name (default: X for X_causal)")
    parser.add_argument("--latency-repeats", type=int, default=30)
    parser.add_argument("--out", default="runs/compare")
    parser.add_argument("overrides", nargs="*", help="extra CLI overrides for every config, after --")
    args = parser.parse_args(argv)
    if args.ckpts is not None and len(args.ckpts) != len(args.configs):
        parser.error("--ckpts needs one checkpoint per config")
    overrides = list(args.overrides)
    if args.max_epochs is not None:
        overrides += ["--trainer.max_epochs", str(args.max_epochs)]
    results: list[RunResult] = []
    for i, config in enumerate(args.configs):
        print(f"[compare] {i + 1}/{len(args.configs)}: {config}", flush=True)
        ckpt = args.ckpts[i] if args.ckpts else None
        results += run_config(config, args.splits, args.split_arg, args.seed, overrides, ckpt, args.latency_repeats,
                              Path(args.out))
    pairs = dict(p.split("=", 1) for p in args.pair)
    md_path, csv_path = write_tables(results, Path(args.out), args.primary, pairs)
    print(md_path.read_text())
    print(f"[compare] wrote {md_path} and {csv_path}")
    return 1 if all(r.error for r in results) else 0
