"""The command-line overrides that shrink a synthetic-benchmark fit to seconds, in one place."""

from __future__ import annotations


def quick_fit_args(
    num_train: int,
    num_val: int,
    num_test: int,
    *,
    train_batches: int = 1,
    val_batches: int | None = None,
    epochs: int | None = 1,
    batch_size: int | None = None,
    progress_bar: bool | None = False,
) -> list[str]:
    """``--data.*`` sizes and ``--trainer.*`` limits for ``causaltraj fit|test`` (or a tool's
    ``-- …`` tail). ``None`` leaves that setting to the config."""
    args = ["--data.num_train", str(num_train), "--data.num_val", str(num_val), "--data.num_test", str(num_test)]
    if batch_size is not None:
        args += ["--data.batch_size", str(batch_size)]
    if epochs is not None:
        args += ["--trainer.max_epochs", str(epochs)]
    args += ["--trainer.limit_train_batches", str(train_batches)]
    if val_batches is not None:
        args += ["--trainer.limit_val_batches", str(val_batches)]
    if progress_bar is not None:
        args += ["--trainer.enable_progress_bar", str(progress_bar).lower()]
    return args


def quick_checkpoint(tmp_path, config: str, quick: list[str], run_name: str = "m"):
    """Fit the synthetic ``config`` (a file name in configs/synthetic/) with ``quick`` in
    ``tmp_path`` (the working directory must be ``tmp_path``) and return its config path and the
    path of a checkpoint it wrote."""
    from pathlib import Path

    from causaltraj.cli import main

    path = str(Path(__file__).resolve().parents[1] / "configs" / "synthetic" / config)
    assert main(["fit", "--config", path, *quick, "--run_name", run_name]) == 0
    return path, next((Path(tmp_path) / "runs").rglob(f"{run_name}/checkpoints/*.ckpt"))
