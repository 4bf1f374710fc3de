"""How well each trained ApolloScape model fits its own training files, beside its validation score.

For every finished run ``RUNS/<config>/<axis>/seed<k>`` with a best checkpoint, this evaluates the
checkpoint on the training files of its config (every sequence file of the data root that is neither
a validation nor a test file; no augmentation, every ``--stride``-th window, as the table's validation)
with ``causaltraj validate``, and prints, per config, the mean ± std over seeds of the training-file
WSADE, the recorded validation WSADE (the run's early-stopping score) and their difference, the
generalisation gap. A model that fits the training files better but validates worse than another
generalises worse; one whose gap is small and both scores high underfits.

    OMP_NUM_THREADS=1 python scripts/apollo_generalisation.py runs/zoo/apolloscape data/apolloscape/prediction_train \
        --configs gru cslstm causaltraj_host causaltraj

A probe trained with overrides takes them after ``--`` (e.g. ``-- --model.init_args.model.init_args.dim 32``).
Each evaluation's output is kept in ``--out`` (default ``runs/eval/apollo_generalisation``), one file
per run, written atomically; a run whose file exists is not evaluated again.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

import yaml

_WSADE = re.compile(r"val/WSADE\s*│\s*([0-9.]+)")


def train_files(config: Path, root: Path) -> list[str]:
    """The sequence files of ``root`` that ``config`` lists neither for validation nor for test."""
    data = yaml.safe_load(config.read_text())["data"]["init_args"]
    held = set(data.get("val_files") or []) | set(data.get("test_files") or [])
    files = sorted(p.name for p in root.glob("*.txt") if p.name not in held)
    if not files:
        raise SystemExit(f"{root}: no training sequence file (*.txt) outside {config}'s val and test files")
    return files


def train_wsade(config: Path, ckpt: Path, root: Path, stride: int, log: Path, overrides: Sequence[str] = ()) -> float:
    """WSADE of ``ckpt`` on ``config``'s training files (``causaltraj validate`` with them as val;
    ``overrides``: further CLI overrides, those the run was trained with)."""
    if not log.is_file():
        files = train_files(config, root)
        data = yaml.safe_load(config.read_text())["data"]["init_args"]
        # the datamodule refuses a file in two splits: one validation file stands in as "train"
        stand_in = (data.get("val_files") or [])[:1]
        cmd = [
            "causaltraj", "validate", "--config", str(config), "--ckpt_path", str(ckpt),
            "--data.root", str(root), "--data.window_stride", str(stride),
            "--data.val_files", f"[{','.join(files)}]", "--data.train_files", f"[{','.join(stand_in)}]",
            "--trainer.logger", "false", "--trainer.default_root_dir", str(log.parent / (log.stem + ".root")),
            *overrides,
        ]  # fmt: skip
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise SystemExit(f"{ckpt}: causaltraj validate failed:\n{done.stderr[-2000:]}")
        tmp = log.with_suffix(".tmp")
        tmp.write_text(done.stdout)
        os.replace(tmp, log)
    match = _WSADE.search(log.read_text())
    if match is None:
        raise SystemExit(f"{log}: no val/WSADE in the output of causaltraj validate")
    return float(match.group(1))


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
            record = json.loads(result.read_text())
            ckpt = result.parent / "checkpoints" / "best.ckpt"
            if record.get("weights_from") or record.get("val_score") is None or not ckpt.is_file():
                continue
            axis = result.parent.parent.name
            log = args.out / f"{name}.{axis}.{result.parent.name}.txt"
            config = args.config_dir / f"{name}.yaml"
            train, val = by_axis.setdefault(axis, ([], []))
            train.append(train_wsade(config, ckpt, args.root, args.stride, log, overrides))
            val.append(float(record["val_score"]))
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
