"""A config evaluated on a finished host run's trained weights, after one post-hoc step.

Two post-hoc steps need no training of their own: TDE's calibration of α
(:mod:`causaltraj.experiment.tde_from_host`, ``causaltraj sweep --tde-from``) and the refit of a
model's mode-score head (:mod:`causaltraj.experiment.rescore_from_host`, ``--rescore-from``). Both
load the host run's tested checkpoint, apply their step, store the result as a checkpoint of their
own folder and test it; :func:`evaluate_on_host_weights` is that common frame. Its record names the
host run (``weights_from``) and the SHA-256 of the weights it used, so a later call tells when the
host was trained again.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from causaltraj.experiment.factory import Experiment, build
from causaltraj.experiment.protocol import test_metrics
from causaltraj.experiment.record import RunRecord
from causaltraj.experiment.run_settings import keep_settings
from causaltraj.io_files import atomic_write_bytes
from causaltraj.runs import WEIGHTS_FROM_FILE

QUIET = ["--trainer.enable_progress_bar", "false"]

#: a post-hoc step: applied to the built experiment (its own initial weights), it loads the host's
#: weights (the checkpoint path given) and changes what it changes; it returns a function that gives
#: the record fields it sets (e.g. ``tde_alpha``), called after the validation (TDE chooses α there).
#: The step's and the validation's wall time become ``fit_seconds``.
PostHocStep = Callable[[Experiment, str], Callable[[], dict[str, Any]]]


@dataclass(frozen=True)
class PostHoc:
    """A post-hoc step as ``causaltraj sweep`` offers it: ``flag`` (its option, which opens its
    error messages), ``checkpoint`` (the file name of the model it stores) and ``step`` (given the
    config path, the :data:`PostHocStep` for it)."""

    flag: str
    checkpoint: str
    step: Callable[[str], PostHocStep]


def holds_weights(host: RunRecord) -> bool:
    """Whether this machine holds the host run's tested checkpoint (not so for a record restored
    without its weights, ``scripts/records.sh restore``)."""
    return host.best_checkpoint is not None and Path(host.best_checkpoint).is_file()


def host_weights_digest(host: RunRecord) -> str | None:
    """SHA-256 of the host run's tested checkpoint; ``None`` when this machine does not hold it
    (:func:`holds_weights`)."""
    if not holds_weights(host):
        return None
    from causaltraj.io import file_sha256

    return file_sha256(host.best_checkpoint)


def check_same_weights(folder: Path, host: RunRecord, digest: str | None, flag: str = "--tde-from") -> None:
    """A finished evaluation in ``folder`` is reused only for the weights it evaluated: a
    ``ValueError`` naming both when its record evaluated another host run, or when the host's tested
    checkpoint (``digest``, :func:`host_weights_digest`) is not the one it evaluated — the host was
    trained again, and the record would report weights that no longer exist. Records from before the
    digest was kept, and hosts restored without their checkpoint, are not checked. ``flag`` (the
    sweep option) opens the message."""
    result = folder / "result.json"
    if not result.is_file():
        return
    earlier = RunRecord.load(result)
    if earlier.weights_from and host.folder and Path(earlier.weights_from).parts[-3:] != Path(host.folder).parts[-3:]:
        raise ValueError(
            f"{flag}: {result} evaluated the weights of {earlier.weights_from}, not of the host run "
            f"{host.folder}: remove it to evaluate this host"
        )
    if earlier.weights_digest is not None and digest is not None and earlier.weights_digest != digest:
        raise ValueError(
            f"{flag}: the host run {host.folder} holds other weights than {result} evaluated (its "
            f"tested checkpoint {host.best_checkpoint} changed: trained again): remove {result} to "
            "evaluate the new weights"
        )


def evaluate_on_host_weights(
    config: str,
    seed: int,
    folder: Path,
    overrides: list[str],
    test_overrides: list[str],
    host: RunRecord,
    post_hoc: PostHoc,
    axis: str = "",
    commit: str | None = None,
    settings: dict[str, Any] | None = None,
) -> RunRecord:
    """Build ``config`` in ``folder``, apply ``post_hoc``'s step to it with the ``host`` run's tested
    checkpoint, validate, store the model as ``folder/checkpoints/<post_hoc.checkpoint>``, test it, and
    store the record as ``folder/result.json`` (returned as it is when that exists, after
    :func:`check_same_weights`). ``epochs`` and ``best_epoch`` are the host's, ``fit_seconds`` the
    step's and the validation's wall time, ``val_score`` the config's monitored validation metric
    after the step; ``settings`` (what ``causaltraj sweep`` asked for) are kept in the folder's
    ``settings.json`` and in the record.

    Raises ``ValueError`` when the host run has no tested checkpoint on this machine, and whatever
    the step raises (a config it does not apply to, weights that do not fit)."""
    checkpoint_name, flag = post_hoc.checkpoint, post_hoc.flag
    result_file = folder / "result.json"
    if result_file.is_file():
        check_same_weights(folder, host, host_weights_digest(host), flag)
        return RunRecord.load(result_file)
    # an evaluation interrupted before its record: nothing of it is reused (the step runs again),
    # so its checkpoint goes and the folder takes this call's settings
    for leftover in (checkpoint_name, checkpoint_name + ".sha256"):
        (folder / "checkpoints" / leftover).unlink(missing_ok=True)
    if not holds_weights(host):
        raise ValueError(
            f"host run {host.folder}: no tested checkpoint ({host.best_checkpoint!r}); a record restored "
            f"without its weights (scripts/records.sh restore): remove {Path(host.folder) / 'result.json'} "
            "to train the host again"
        )
    folder.mkdir(parents=True, exist_ok=True)
    digest = host_weights_digest(host)
    # tools (causaltraj curves) tell this folder from a training run's before its record exists
    atomic_write_bytes(folder / WEIGHTS_FROM_FILE, f"{host.folder}\n".encode())
    if settings is not None:
        settings = keep_settings(folder, settings)
    here = Path.cwd()
    os.chdir(folder)
    try:
        exp = build(config, list(overrides) + QUIET, seed, run_dir=folder)
        start = time.perf_counter()
        fields = post_hoc.step(config)(exp, str(host.best_checkpoint))
        exp.trainer.validate(exp.task, datamodule=exp.datamodule, verbose=False)
        extra = fields()
        seconds = time.perf_counter() - start
        monitor = getattr(exp.trainer.checkpoint_callback, "monitor", None)
        score = exp.trainer.callback_metrics.get(monitor) if monitor else None
        ckpt = folder / "checkpoints" / checkpoint_name
        exp.trainer.save_checkpoint(str(ckpt))
        tester = build(config, list(overrides) + list(test_overrides) + QUIET, seed, run_dir=folder)
        record = RunRecord(
            Path(config).stem,
            config,
            seed,
            axis=axis,
            folder=str(folder),
            commit=commit,
            epochs=host.epochs,
            best_epoch=host.best_epoch,
            best_checkpoint=str(ckpt),
            fit_seconds=round(seconds, 1),
            val_monitor=monitor if score is not None else None,
            val_score=float(score) if score is not None else None,
            weights_from=host.folder,
            params=sum(p.numel() for p in exp.task.model.parameters()),
            settings=settings,
            weights_digest=digest,
            **extra,
        )
        record.metrics = test_metrics(tester, str(ckpt), drop_loss=False, verbose=True)
    finally:
        os.chdir(here)
    record.save(result_file)
    return record
