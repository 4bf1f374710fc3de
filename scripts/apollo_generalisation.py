"""How well each trained ApolloScape model fits its own training files, beside its validation score.

For every finished run ``RUNS/<config>/<axis>/seed<k>`` with a best checkpoint, this evaluates the
checkpoint on the training files of its config (every sequence file of the data root that is neither
a validation nor a test file; no augmentation, every ``--stride``-th window, as the table's validation)
in this process (the config's task and datamodule with those files as validation, the checkpoint's
weights loaded weights-only, ``Trainer.validate``), and prints, per config, the mean ± std over
seeds of the training-file WSADE, the recorded validation WSADE (the run's early-stopping score)
and their difference, the generalisation gap. A model that fits the training files better but
validates worse than another generalises worse; one whose gap is small and both scores high
underfits.

    OMP_NUM_THREADS=1 python scripts/apollo_generalisation.py runs/zoo/apolloscape data/apolloscape/prediction_train \
        --configs gru cslstm causaltraj_host causaltraj

A probe trained with overrides takes them after ``--`` (e.g. ``-- --model.init_args.model.init_args.dim 32``).
Each evaluation's result is kept in ``--out`` (default ``runs/eval/apollo_generalisation``), one JSON
file per run, written atomically; a run whose file exists is not evaluated again unless its
checkpoint, the stride or the overrides changed.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path

from causaltraj.eval.tables import atomic_write_text
from causaltraj.experiment.record import RunRecord
from causaltraj.experiment.run_settings import settings_difference


def train_files(root: Path, held: set[str], config: Path) -> list[str]:
    """The sequence files (``*.txt``) of ``root`` outside ``held`` (a config's val and test files)."""
    files = sorted(p.name for p in root.glob("*.txt") if p.name not in held)
    if not files:
        raise SystemExit(f"{root}: no training sequence file (*.txt) outside {config}'s val and test files")
    return files


#: the task settings that change what a checkpoint predicts (the optimiser and loss only train it)
EVALUATED_SETTINGS = ("model", "eval_modes", "miss_threshold")


def train_wsade(
    config: Path, ckpt: Path, root: Path, stride: int, result: Path, overrides: Sequence[str] = ()
) -> float:
    """WSADE (m) of ``ckpt`` on ``config``'s training files, evaluated as validation (``overrides``:
    further CLI overrides, those the run was trained with; the model they build must be the one the
    checkpoint was trained as, else ``SystemExit`` naming the first setting that differs).

    Kept in ``result`` (JSON) with what it was computed from (the checkpoint's SHA-256, the stride,
    the overrides); an existing ``result`` is read instead of evaluating again when those agree."""
    from causaltraj.io import file_sha256, load_checkpoint, load_task_weights

    if any(a.split("=")[0] == "--data.window_stride" for a in overrides):
        raise SystemExit("give the window stride as --stride, not as an override after --")
    identity = {"checkpoint": str(ckpt), "checkpoint_sha256": file_sha256(ckpt), "stride": stride}
    identity["overrides"] = list(overrides)
    if result.is_file():
        try:
            kept = json.loads(result.read_text())
            value = float(kept["train_WSADE"])
        except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
            raise SystemExit(f"{result}: not a kept evaluation ({type(err).__name__}: {err}); delete it") from err
        if all(kept.get(k) == v for k, v in identity.items()):
            return value  # else the checkpoint, stride or overrides changed: evaluate again
    from causaltraj.experiment.factory import build

    data_args = ["--data.root", str(root), "--data.window_stride", str(stride), *overrides]
    split = build(config, data_args, seed=0).datamodule  # only its file lists: nothing is read yet
    files = train_files(root, set(split.val_files or []) | set(split.test_files or []), config)
    # the datamodule refuses a file in two splits: one validation file stands in as "train"
    stand_in = list(split.val_files or [])[:1]
    exp = build(
        config,
        [
            *data_args,
            "--data.val_files", f"[{','.join(files)}]", "--data.train_files", f"[{','.join(stand_in)}]",
            "--trainer.logger", "false",
            "--trainer.enable_progress_bar", "false", "--trainer.enable_model_summary", "false",
        ],
        seed=0,
    )  # fmt: skip
    saved = load_checkpoint(ckpt, what="a run's best checkpoint").get("hyper_parameters") or {}
    for key in EVALUATED_SETTINGS:
        if key in saved:
            differs = settings_difference(saved[key], exp.task.hparams.get(key), key, saved_only=True)
            if differs:
                raise SystemExit(
                    f"{ckpt}: trained with other settings than {config} with the given overrides builds "
                    f"({differs}); give the run's overrides after --"
                )
    load_task_weights(exp.task, ckpt)
    (metrics,) = exp.trainer.validate(exp.task, datamodule=exp.datamodule, verbose=False)
    if "val/WSADE" not in metrics:
        raise SystemExit(f"{config}: its validation logs no val/WSADE (got {sorted(metrics)}): not an ApolloScape task")
    value = float(metrics["val/WSADE"])
    result.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(result, json.dumps({**identity, "files": files, "train_WSADE": value}) + "\n")
    return value


def _mean_std(values: list[float]) -> str:
    return f"{statistics.mean(values):.3f}" + (f" ± {statistics.stdev(values):.3f}" if len(values) > 1 else "")


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", type=Path, help="a causaltraj sweep --out folder of ApolloScape runs")
    parser.add_argument("root", type=Path, help="the ApolloScape prediction_train folder")
    parser.add_argument("--configs", nargs="+", required=True, help="config stems, in this order")
    parser.add_argument("--config-dir", type=Path, default=Path("configs/apolloscape"))
    parser.add_argument("--stride", type=int, default=2, help="every n-th window (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=Path("runs/eval/apollo_generalisation"))
    # after --: CLI overrides the runs were trained with (e.g. a width), passed to every evaluation
    overrides = argv[argv.index("--") + 1 :] if "--" in argv else []
    args = parser.parse_args(argv[: argv.index("--")] if "--" in argv else argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in args.configs:
        # one row per axis value (a sweep's axis folder; "all" where there is none)
        by_axis: dict[str, tuple[list[float], list[float]]] = {}
        for result in sorted(args.runs.glob(f"{name}/*/seed*/result.json")):
            record = RunRecord.load(result)
            ckpt = result.parent / "checkpoints" / "best.ckpt"
            if record.weights_from or record.val_score is None or not ckpt.is_file():
                continue
            axis = result.parent.parent.name
            kept = args.out / f"{name}.{axis}.{result.parent.name}.json"
            config = args.config_dir / f"{name}.yaml"
            train, val = by_axis.setdefault(axis, ([], []))
            train.append(train_wsade(config, ckpt, args.root, args.stride, kept, overrides))
            val.append(record.val_score)
        if not by_axis:
            raise SystemExit(f"{args.runs}: no finished run of {name!r} with a best checkpoint")
        for axis, (train, val) in by_axis.items():
            gaps = [v - t for t, v in zip(train, val)]
            label = name if axis == "all" else f"{name} ({axis})"
            rows.append(f"| {label} | {len(train)} | {_mean_std(train)} | {_mean_std(val)} | {_mean_std(gaps)} |")
    print("| model | seeds | train-file WSADE | val WSADE | gap (val − train) |\n|---|---|---|---|---|")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
