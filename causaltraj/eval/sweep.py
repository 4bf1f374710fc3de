"""``causaltraj sweep``: train and test configs over seeds (and one data axis such as ETH/UCY scenes),
resumably, and tabulate the mean and spread.

Each run lives in its own folder ``OUT/<config>/<axis value>/seed<k>/``: its logs (``logs/``),
checkpoints (``checkpoints/``) and any relative output path of the config (caches) resolve there,
so runs never overwrite each other and nothing lands in the config's own ``runs/`` folders. A run
is *done* when its ``result.json`` exists; rerunning the same command skips done runs and resumes
an interrupted one from its ``last.ckpt`` (Lightning's ``ckpt_path="last"``), so a killed sweep
continues where it stopped. Each run keeps the settings it was made with (``settings.json``, and
in its record), and a call that would reuse a run made with other settings — another learning
rate, a changed config — stops before any run starts and names the setting; the data's location
and the training budget may change (:mod:`causaltraj.experiment.run_settings`).

Example (the ApolloScape table of docs/real_data.md)::

    causaltraj sweep --configs configs/apolloscape/gru.yaml configs/apolloscape/gru_causal.yaml \\
        --seeds 0 1 2 --max-time 00:00:06:00 --out runs/sweep/apolloscape \\
        -- --data.root data/apolloscape/prediction_train

Relative paths in the overrides after ``--`` and the config paths are resolved against the current
directory before the run changes into its own folder.

Output, over every finished run under ``OUT`` (several sweep calls may share one folder):
``OUT/results.csv`` (one row per run: config, axis value, seed, every test metric, epochs trained,
best epoch, fit seconds, and the validation metric that chose the tested checkpoint with its value —
choose learning rates and sizes on that column, never on the test metrics; the ``csv`` module's
quoting) and ``OUT/summary.md`` (mean ± sample
standard deviation over seeds per config and axis value, plus the average over axis values, plus
paired differences), both written atomically.

``--tde-from BASE`` does not train the configs: each must be a ``CausalWrapper`` with ``combine:
tde`` around BASE's model, which trains exactly as BASE does, so each run loads the finished BASE
run of the same axis value and seed (in the same ``--out``), calibrates α on validation and tests
(:mod:`causaltraj.experiment.tde_from_host`); its record names the run whose weights it used.
``--rescore-from BASE`` likewise does not train: each config is BASE's model with a mode-score refit
in its task (``mode_score_refit_epochs``), and each run refits the finished BASE run's mode-score
head on its frozen weights, keeping the epoch of lowest validation minADE_1, and tests
(:mod:`causaltraj.experiment.rescore_from_host`).
Paired differences compare two configs run by run — the same seed and axis value — which removes
the spread that seeds and scenes share (``X`` against ``X_causal`` automatically, other pairs with
``--pairs BASE:OTHER``): mean and standard deviation of ``OTHER − BASE``, how many pairs ``OTHER``
is lower in, and the two-sided sign-test p-value of that count (exact binomial, no distribution
assumed; with 15 pairs, 12 of 15 gives p = 0.035).
"""

from __future__ import annotations

import argparse
import math
import os
import re
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from causaltraj.eval.tables import atomic_write_text, markdown_table, write_csv
from causaltraj.experiment.factory import absolute_overrides, build
from causaltraj.experiment.host_weights import (
    check_same_weights,
    evaluate_on_host_weights,
    holds_weights,
    host_weights_digest,
)
from causaltraj.experiment.protocol import fit_or_resume, test_metrics
from causaltraj.experiment.record import RunRecord, code_commit, load_records
from causaltraj.experiment.rescore_from_host import MODE_SCORE_REFIT
from causaltraj.experiment.run_settings import check_reusable, keep_settings, run_settings, settings_difference
from causaltraj.experiment.tde_from_host import TDE_CALIBRATION
from causaltraj.tool_args import ToolParser

_QUIET = ["--trainer.enable_progress_bar", "false"]


def run_one(
    config: str,
    seed: int,
    folder: Path,
    overrides: list[str],
    max_time: str | None,
    test_overrides: list[str],
    axis: str = "",
    settings: dict[str, Any] | None = None,
) -> RunRecord:
    """Fit (or resume) and test one run in ``folder``; returns and stores its record
    (``folder/result.json``; a run whose record exists is returned as it is). ``settings``
    (:func:`~causaltraj.experiment.run_settings.run_settings`) are kept in ``folder/settings.json``
    before the fit starts and in the record, so a later call can tell whether it asks for this run."""
    from lightning.pytorch.callbacks import ModelCheckpoint

    result_file = folder / "result.json"
    if result_file.is_file():
        return RunRecord.load(result_file)
    folder.mkdir(parents=True, exist_ok=True)
    if settings is not None:
        settings = keep_settings(folder, settings)
    here = Path.cwd()
    os.chdir(folder)
    try:
        extra = list(overrides) + (["--trainer.max_time", max_time] if max_time else [])
        exp = build(config, extra + _QUIET, seed, run_dir=folder)
        ckpt = next((c for c in exp.trainer.checkpoint_callbacks if isinstance(c, ModelCheckpoint)), None)
        record = RunRecord(
            Path(config).stem, config, seed, axis=axis, folder=str(folder), commit=_COMMIT, settings=settings
        )
        record.params = sum(p.numel() for p in exp.task.model.parameters())
        # the test runs in a fresh CLI, so test-only overrides (e.g. another window stride) apply
        if not any(p.requires_grad for p in exp.task.model.parameters()):
            # nothing to train (constant velocity): test directly, with the test-only overrides
            tester = build(config, extra + test_overrides + _QUIET, seed, run_dir=folder)
            record.fit_seconds, record.epochs = 0.0, 0
            record.metrics = test_metrics(tester, None, drop_loss=False, verbose=True)
        else:
            if ckpt is None or not ckpt.dirpath:
                raise ValueError(f"{config}: sweep needs a ModelCheckpoint with a dirpath (for best/last checkpoints)")
            fit = fit_or_resume(exp)
            best = fit.checkpoint or str(Path(ckpt.dirpath) / "last.ckpt")
            tester = build(config, extra + test_overrides + _QUIET, seed, run_dir=folder)
            record.resumed, record.fit_seconds, record.epochs = fit.resumed, round(fit.seconds, 1), fit.epochs
            record.best_epoch, record.best_checkpoint = torch_load_epoch(best), best
            if ckpt.monitor and ckpt.best_model_score is not None:  # restored from last.ckpt on a resume
                record.val_monitor, record.val_score = ckpt.monitor, float(ckpt.best_model_score)
            record.metrics = test_metrics(tester, best, drop_loss=False, verbose=True)
    finally:
        os.chdir(here)
    record.save(result_file)
    return record


#: override keys that change how a run is trained or what data it sees (a --tde-from call may add
#: other keys: the wrapper's own options)
_TRAINING_KEYS = ("model.optimizer.", "model.lr_scheduler.", "data.", "seed_everything", "trainer.")


def checked_host(folder: Path, settings: dict[str, Any], flag: str = "--tde-from") -> RunRecord:
    """The finished host run in ``folder`` that a ``--tde-from`` (or ``--rescore-from``, ``flag``)
    run with ``settings`` evaluates:
    its record, after checking that it was trained with the same overrides (its config is the
    host's own, so only the overrides are compared, and the call may add the wrapper's options but
    no training or data setting; a record from before settings were kept is not checked). Raises
    ``ValueError`` naming the folder when it has no record or other overrides."""
    record_file = folder / "result.json"
    if not record_file.is_file():
        raise ValueError(f"{flag}: no finished host run {record_file}; run the host's sweep into the same --out first")
    host = RunRecord.load(record_file)
    if host.settings is not None:
        for part in ("overrides", "test_overrides"):
            given, trained = settings[part], host.settings.get(part) or {}
            # every override of the host's run must be given alike; the call may add the wrapper's
            # own options (e.g. tde_alphas), but no training or data setting the host did not have
            differs = settings_difference(trained, given, part, saved_only=True)
            added = [k for k in given if k not in trained and k.startswith(_TRAINING_KEYS)]
            if not differs and added:
                differs = f"{part}.{added[0]}: <unset> vs {given[added[0]]!r}"
            if differs:
                raise ValueError(
                    f"{flag}: the host run {folder} was trained with other settings than this call gives "
                    f"({differs}, host vs this call): its weights are not the ones these settings train"
                )
    return host


def asks_for_refit(settings: dict[str, Any]) -> bool:
    """Whether the run of ``settings`` (:func:`~causaltraj.experiment.run_settings.run_settings`)
    refits mode scores: ``mode_score_refit_epochs`` > 0 in its task, from an override or else from
    its config (the last config that sets it)."""
    given = settings["overrides"].get("model.mode_score_refit_epochs")
    if given is None:
        for config in settings["configs"]:
            init = (config.get("model") or {}).get("init_args") or {}
            given = init.get("mode_score_refit_epochs", given)
    try:
        return int(given or 0) > 0
    except (TypeError, ValueError):
        return False  # the task's own check names a bad value


#: the commit of the code this process imported (what actually runs), recorded with every result
_COMMIT = code_commit()


def torch_load_epoch(path: str) -> int | None:
    """The epoch stored in the checkpoint at ``path``, None without one; a damaged or unsafe file
    raises (:func:`causaltraj.io.load_checkpoint`) rather than passing as "no epoch"."""
    from causaltraj.io import load_checkpoint

    try:
        return int(load_checkpoint(path, what="the sweep's best checkpoint")["epoch"])
    except (FileNotFoundError, KeyError, TypeError):
        return None


def _fmt(values: list[float]) -> str:
    if len(values) == 1:
        return f"{values[0]:.3f}"
    return f"{statistics.mean(values):.3f} ± {statistics.stdev(values):.3f}"


def summarise(records: Sequence[RunRecord], axis_name: str | None, metrics: Sequence[str] | None) -> str:
    """Markdown: one row per (config, axis value), mean ± std over seeds; then the axis average. The
    epochs column gives each run's epochs trained and, in brackets, its tested (best) epoch as the
    records and Lightning count it, from 0 (``causaltraj zoo`` counts it from 1)."""
    names = list(metrics) if metrics else sorted({m for r in records for m in r.metrics})
    groups: dict[tuple[str, str], list[RunRecord]] = {}
    for r in records:
        groups.setdefault((Path(r.config).stem, r.axis), []).append(r)
    head = (
        ["config"] + ([axis_name] if axis_name else []) + ["seeds"] + names + ["epochs (best, from 0)", "fit s", "val"]
    )
    rows = []
    for (cfg, axis), rs in groups.items():
        row = [cfg] + ([axis] if axis_name else []) + [",".join(str(r.seed) for r in rs)]
        row += [
            _fmt([r.metrics[m] for r in rs if m in r.metrics]) if any(m in r.metrics for r in rs) else "–"
            for m in names
        ]
        row += [", ".join(f"{r.epochs} ({r.best_epoch})" for r in rs), ", ".join(f"{r.fit_seconds:.0f}" for r in rs)]
        row.append(_val_cell(rs))
        rows.append(row)
    lines = [markdown_table(head, rows)]
    if axis_name:
        averages = []
        for cfg in dict.fromkeys(c for c, _ in groups):
            by_seed: dict[int | None, list[RunRecord]] = {}
            for r in records:
                if Path(r.config).stem == cfg:
                    by_seed.setdefault(r.seed, []).append(r)
            row = [cfg, ",".join(map(str, by_seed))]
            for m in names:
                per_seed = [
                    statistics.mean(r.metrics[m] for r in rs)
                    for rs in by_seed.values()
                    if all(m in r.metrics for r in rs)
                ]
                row.append(_fmt(per_seed) if per_seed else "–")
            averages.append(row)
        lines += [
            "",
            f"Average over {axis_name} values (per seed, then mean ± std over seeds):",
            "",
            markdown_table(["config", "seeds", *names], averages),
        ]
    return "\n".join(lines) + "\n"


def _val_cell(records: Sequence[RunRecord]) -> str:
    """``monitor: mean ± std`` of the runs' checkpoint-selecting validation scores ("–" without)."""
    scores = [r.val_score for r in records if r.val_score is not None]
    monitors = sorted({r.val_monitor for r in records if r.val_monitor})
    return f"{'/'.join(monitors)}: {_fmt(scores)}" if scores else "–"


def sign_test_p(wins: int, n: int) -> float:
    """Two-sided exact sign test: P(a count at least as far from n/2 as ``wins``) under Binomial(n, ½)."""
    if n == 0:
        return 1.0
    k = min(wins, n - wins)
    return min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2**n)


def paired_differences(records: Sequence[RunRecord], pairs: Sequence[tuple[str, str]], metrics: Sequence[str]) -> str:
    """Markdown table of ``OTHER − BASE`` over runs with the same seed and axis value, for metrics where
    lower is better (displacement errors, miss rates); ``relative`` is the mean difference over the
    base's mean ("–" where that mean is 0). Empty if no pair has two matched runs."""
    by_key = {(Path(r.config).stem, r.axis, r.seed): r.metrics for r in records}
    rows = []
    for base, other in pairs:
        for m in metrics:
            matched = [
                (v[m], by_key[(other, axis, seed)][m])
                for (cfg, axis, seed), v in by_key.items()
                if cfg == base and m in v and m in by_key.get((other, axis, seed), {})
            ]
            if len(matched) < 2:
                continue
            diffs = [o - b for b, o in matched]
            untied = [d for d in diffs if d != 0]  # the sign test drops ties
            wins = sum(d < 0 for d in untied)
            mean_base = statistics.mean(b for b, _ in matched)
            relative = f"{100 * statistics.mean(diffs) / mean_base:+.1f} %" if mean_base > 0 else "–"
            rows.append(
                [
                    f"{other} − {base}",
                    m,
                    str(len(diffs)),
                    f"{statistics.mean(diffs):+.3f}",
                    f"{statistics.stdev(diffs):.3f}",
                    relative,
                    f"{wins} / {len(untied)}",
                    f"{sign_test_p(wins, len(untied)):.3g}",
                ]
            )
    if not rows:
        return ""
    head = ["pair", "metric", "pairs", "mean difference", "sd", "relative", "OTHER lower in", "sign-test p"]
    return (
        "\n".join(
            [
                "",
                "Paired differences over runs with the same seed and axis value (negative: OTHER is lower):",
                "",
                markdown_table(head, rows),
            ]
        )
        + "\n"
    )


def add_pairs_argument(
    parser: argparse.ArgumentParser,
    help_text: str = "config pairs to compare run by run, besides every X / X_causal pair",
) -> None:
    """``--pairs BASE:OTHER ...``, as ``causaltraj sweep`` and ``causaltraj zoo`` take it: each is
    read with :func:`parse_pair` while the arguments are parsed, so ``args.pairs`` holds
    ``(BASE, OTHER)`` tuples and a malformed pair is a usage error before anything runs. ``help_text``
    says what the pairs add to in the caller's command."""

    def pair(spec: str) -> tuple[str, str]:
        try:
            return parse_pair(spec)
        except ValueError as err:  # argparse keeps an ArgumentTypeError's own message
            raise argparse.ArgumentTypeError(str(err)) from None

    parser.add_argument(
        "--pairs",
        nargs="*",
        type=pair,
        default=[],
        metavar="BASE:OTHER",
        help=help_text,
    )


def parse_pair(spec: str) -> tuple[str, str]:
    """``"BASE:OTHER"`` (two config names, file stems) → ``(BASE, OTHER)``; anything else is an error."""
    base, sep, other = spec.partition(":")
    if not sep or not base or not other or ":" in other:
        raise ValueError(f"expected BASE:OTHER, two config names (file stems), got {spec!r}")
    return base, other


def default_pairs(records: Sequence[RunRecord]) -> list[tuple[str, str]]:
    """``(X, X_causal)`` for every config ``X_causal`` whose ``X`` also has runs."""
    names = {Path(r.config).stem for r in records}
    return [(n[: -len("_causal")], n) for n in sorted(names) if n.endswith("_causal") and n[: -len("_causal")] in names]


def main(argv: Sequence[str]) -> int:
    argv = list(argv)
    common: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, common = argv[:i], argv[i + 1 :]
    parser = ToolParser(prog="causaltraj sweep", description=__doc__.split("\n\n")[0])
    parser.add_argument("--configs", nargs="+", required=True)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument(
        "--axis",
        default=None,
        metavar="KEY=V1,V2,...",
        help="one config key swept over values, e.g. data.scene=eth,hotel,univ,zara1,zara2",
    )
    parser.add_argument("--max-time", default=None, help="Lightning max_time per fit, DD:HH:MM:SS")
    parser.add_argument("--test-overrides", nargs="*", default=[], help="extra overrides for the test run only")
    parser.add_argument("--metrics", nargs="*", default=None, help="test metrics to tabulate (default: all)")
    add_pairs_argument(parser)
    parser.add_argument(
        "--tde-from",
        default=None,
        metavar="BASE",
        help="evaluate the configs (TDE wrappers of BASE's model) on the finished BASE runs' weights in OUT, "
        "same axis value and seed, with α calibrated on validation, instead of training them "
        "(a TDE wrapper trains exactly as its host)",
    )
    parser.add_argument(
        "--rescore-from",
        default=None,
        metavar="BASE",
        help="refit the mode scores of the finished BASE runs' weights in OUT (same axis value and seed) as "
        "the configs ask (mode_score_refit_epochs), everything else frozen, instead of training them",
    )
    parser.add_argument("--out", default="runs/sweep")
    args = parser.parse_args(argv)
    if args.tde_from is not None and args.rescore_from is not None:
        parser.error("--tde-from and --rescore-from: one post-hoc step per call")
    base = args.tde_from if args.tde_from is not None else args.rescore_from
    post_hoc = TDE_CALIBRATION if args.tde_from is not None else MODE_SCORE_REFIT
    flag = post_hoc.flag
    pairs: list[tuple[str, str]] = args.pairs
    axis_name, values = None, [""]
    if args.axis:
        if "=" not in args.axis:
            parser.error(f"--axis must look like KEY=V1,V2, got {args.axis!r}")
        axis_name, raw = args.axis.split("=", 1)
        values = [v for v in raw.split(",") if v]
    out = Path(args.out).resolve()
    common = absolute_overrides(common)
    test_overrides = absolute_overrides(args.test_overrides)
    runs = []
    for config in args.configs:
        cfg = str(Path(config).resolve())
        for value in values:
            for seed in args.seeds:
                folder = out / Path(config).stem / (re.sub(r"[^\w.-]", "_", value) or "all") / f"seed{seed}"
                overrides = common + ([f"--{axis_name}={value}"] if axis_name else [])
                runs.append((cfg, value, seed, folder, overrides))
    # every folder this call would reuse is checked before any run starts, so a sweep never trains
    # for hours and then stops at a run that was made with other settings
    wanted: dict[Path, dict[str, Any]] = {}
    hosts: dict[Path, RunRecord] = {}
    without_weights: list[str] = []  # hosts whose record was restored without its checkpoint
    for cfg, _, _, folder, overrides in runs:
        try:
            settings = run_settings([cfg], overrides, test_overrides)
            if folder in wanted and wanted[folder] != settings:
                parser.error(f"two runs of this call would share the folder {folder} (configs with one name?)")
            wanted[folder] = settings
            check_reusable(folder, settings)
            refits = asks_for_refit(settings)
            if refits and args.rescore_from is None:
                raise ValueError(
                    f"{cfg}: it refits the mode scores of a trained host (mode_score_refit_epochs > 0): run it "
                    "with --rescore-from HOST"
                )
            if args.rescore_from is not None and not refits:
                raise ValueError(f"{cfg}: --rescore-from needs a config with mode_score_refit_epochs > 0")
            if base is not None:
                host_folder = out / base / folder.parent.name / folder.name
                host = checked_host(host_folder, settings, flag)
                if (folder / "result.json").is_file():  # hash the host's weights only for a record to reuse
                    check_same_weights(folder, host, host_weights_digest(host), flag)
                elif not holds_weights(host):
                    without_weights.append(str(host_folder / "result.json"))
                hosts[folder] = host
        except ValueError as err:
            parser.error(str(err))
    if without_weights:  # named all at once, before any evaluation starts
        parser.error(
            f"{flag} {base}: {len(without_weights)} host run(s) hold a record but not its tested "
            "checkpoint (restored without its weights, scripts/records.sh restore), so they cannot be evaluated: "
            f"{', '.join(without_weights)}. Remove those result.json files to train the hosts again, or leave "
            "their axis values out of --axis"
        )
    for cfg, value, seed, folder, overrides in runs:
        if base is None:
            run_one(cfg, seed, folder, overrides, args.max_time, test_overrides, value, settings=wanted[folder])
            continue
        evaluate_on_host_weights(
            cfg,
            seed,
            folder,
            overrides,
            test_overrides,
            hosts[folder],
            post_hoc,
            value,
            commit=_COMMIT,
            settings=wanted[folder],
        )
    # the tables cover every finished run under OUT, so several sweep calls can share one folder
    records = load_records(sorted(out.glob("*/*/seed*/result.json")))
    names = args.metrics
    rows = [
        {
            "config": Path(r.config).stem,
            "axis": r.axis,
            "seed": r.seed,
            **r.metrics,
            "epochs": r.epochs,
            "best_epoch": r.best_epoch,
            "fit_seconds": r.fit_seconds,
            "val_monitor": r.val_monitor,
            "val_score": r.val_score,
        }
        for r in records
    ]
    keys = list(dict.fromkeys(k for row in rows for k in row))
    write_csv(out / "results.csv", keys, [[row.get(k) for k in keys] for row in rows])
    summary = summarise(records, axis_name, names)
    # the test loss (an NLL, can be negative) is a diagnostic, not a lower-is-better error: not paired
    metric_names = list(names) if names else sorted({m for r in records for m in r.metrics} - {"loss"})
    summary += paired_differences(records, list(dict.fromkeys(default_pairs(records) + pairs)), metric_names)
    atomic_write_text(out / "summary.md", summary)
    print(summary)
    return 0
