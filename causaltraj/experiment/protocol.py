"""Fit or resume a config, then test it under conditions, one stored record per condition.

:func:`run_conditions` is the loop every protocol shares (``compare``, ``eval ablation``, ``eval
robustness``, ``eval generalisation``): build the config (:func:`~causaltraj.experiment.build`)
with its logs and checkpoints in ``run_dir``, train it or resume its interrupted training
(:func:`fit_or_resume`), and for each :class:`TestCondition` set the datamodule up, run
``trainer.test`` (:func:`test_metrics`), and store the :class:`~causaltraj.experiment.RunRecord` as
``run_dir/results/<condition key>.json``. A condition whose record exists is not run again, and a
run whose conditions all have records is not even built: rerunning a command after an
interruption continues where it stopped. (To start over, delete the folder or use another
``--out``; a folder made with other settings — another config or override — is refused, naming
the setting.) A failure is a record with its ``error`` — a row of the table — and is not stored, so
the next run tries it again.
"""

from __future__ import annotations

import re
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from causaltraj.experiment.factory import Experiment, build
from causaltraj.experiment.record import RunRecord
from causaltraj.experiment.run_settings import check_reusable, keep_settings, run_settings


@dataclass
class FitResult:
    """What :func:`fit_or_resume` did: the ``checkpoint`` to test (the best one, or the given one;
    ``None``: the weights in memory), wall ``seconds`` of the fit (of every process that trained it,
    for a resumed fit of a task that keeps the time in its checkpoints), whether it ``resumed`` from
    ``last.ckpt``, and the ``epochs`` trained (``None`` when nothing was trained)."""

    checkpoint: str | None
    seconds: float
    resumed: bool = False
    epochs: int | None = None


def fit_or_resume(
    exp: Experiment, run_dir: str | Path | None = None, ckpt: str | None = None, resume: bool = True
) -> FitResult:
    """Train ``exp``'s task on its datamodule, unless ``ckpt`` (a trained checkpoint) is given.

    With ``run_dir``, every ``ModelCheckpoint`` writes under it (``run_dir/checkpoints`` for one
    that would not). With ``resume``, a ``last.ckpt`` in a checkpoint folder means an earlier fit
    of this run was interrupted (or finished): Lightning continues it (``ckpt_path="last"``), to
    the weights an uninterrupted fit reaches.
    """
    trainer = exp.trainer
    if run_dir is not None:
        for cb in trainer.checkpoint_callbacks:  # a CLI built without run_dir: still keep them in run_dir
            if not str(cb.dirpath).startswith(str(run_dir)):
                cb.dirpath = str(Path(run_dir) / "checkpoints")
    start = time.perf_counter()
    if ckpt is not None:
        return FitResult(ckpt, time.perf_counter() - start)
    resumed = resume and any(
        cb.dirpath and (Path(cb.dirpath) / "last.ckpt").is_file() for cb in trainer.checkpoint_callbacks
    )
    trainer.fit(exp.task, datamodule=exp.datamodule, ckpt_path="last" if resumed else None)
    best = getattr(trainer.checkpoint_callback, "best_model_path", None) or None
    # a resumed fit: the task adds the time stored in the checkpoint to this process's time
    seconds = getattr(exp.task, "fit_seconds", None) if resumed else None
    return FitResult(
        best, time.perf_counter() - start if seconds is None else seconds, resumed, int(trainer.current_epoch)
    )


def test_metrics(
    exp: Experiment, ckpt: str | None, seed: int | None = None, drop_loss: bool = True, verbose: bool = False
) -> dict[str, float]:
    """One ``trainer.test`` run of ``exp``'s task and datamodule as they are now: the ``test/``
    metrics, prefix removed (``drop_loss``: without the test loss, an NLL that is no error measure).

    With ``seed``, torch's global generator is seeded first, so models that sample at inference
    (the diffusion backdoor's strata) give the same draws in every run: the result is a function of
    checkpoint, data and seed.
    """
    import torch

    if seed is not None:
        torch.manual_seed(seed)
    out = exp.trainer.test(exp.task, datamodule=exp.datamodule, ckpt_path=ckpt, verbose=verbose)[0]
    return {k.removeprefix("test/"): float(v) for k, v in out.items() if not (drop_loss and k == "test/loss")}


def failure_message(exc: BaseException) -> str:
    """One line for a table cell (at most 300 characters), after printing the traceback."""
    traceback.print_exc()
    return f"{type(exc).__name__}: {exc}".replace("\n", " ")[:300]


def _no_op(dm: Any) -> None:
    return None


@dataclass
class TestCondition:
    """One test condition of a run.

    ``key``: unique within the run, names the stored record (``results/<key>.json``); ``fields``:
    the record's coordinates (e.g. ``{"split": "shifted"}``); ``apply(datamodule)`` sets the
    condition up before the test, ``restore(datamodule)`` undoes it afterwards (also after a failure).
    """

    __test__ = False  # not a pytest class

    key: str
    fields: dict[str, Any] = field(default_factory=dict)
    apply: Callable[[Any], None] = _no_op
    restore: Callable[[Any], None] = _no_op


def record_path(run_dir: str | Path, key: str) -> Path:
    """Where the record of condition ``key`` of the run in ``run_dir`` is stored."""
    return Path(run_dir) / "results" / f"{re.sub(r'[^A-Za-z0-9_.=-]+', '_', key)}.json"


_CHECK_ONLY: ContextVar[bool] = ContextVar("causaltraj_protocol_check_only", default=False)


@contextmanager
def checking_settings_only() -> Iterator[None]:
    """Within this block :func:`run_conditions` only checks each run folder's settings (raising
    :class:`~causaltraj.errors.SettingsMismatchError` for a folder made with other ones) and runs
    nothing: a tool runs its loop once inside it, then again to run."""
    token = _CHECK_ONLY.set(True)
    try:
        yield
    finally:
        _CHECK_ONLY.reset(token)


def protocol_settings(
    config: str, overrides: Sequence[str], seed: int, ckpt: str | None, extra: dict[str, Any] | None = None
) -> dict[str, Any] | None:
    """What a protocol run is made with (:func:`~causaltraj.experiment.run_settings.run_settings`
    plus its ``seed``, the checkpoint it tests and a tool's own ``extra`` options); ``None`` for a
    config that cannot be read (the build makes that the run's error row)."""
    try:
        settings = run_settings([config], overrides)
    except (OSError, ValueError):
        return None
    settings["seed"] = seed
    settings["weights"] = str(Path(ckpt).resolve()) if ckpt is not None else None
    if extra:
        settings["tool"] = dict(extra)
    return settings


def run_conditions(
    name: str,
    config: str,
    overrides: Sequence[str],
    seed: int,
    run_dir: str | Path,
    conditions: Sequence[TestCondition],
    ckpt: str | None = None,
    prepare: Callable[[Experiment], None] | None = None,
    latency_repeats: int | None = None,
    extra_settings: dict[str, Any] | None = None,
) -> list[RunRecord]:
    """Fit (or resume, or load ``ckpt``) the config ``config`` with ``overrides`` and ``seed`` in
    ``run_dir``, then test it under every condition; one record per condition, in order.

    ``prepare(exp)`` runs after the build and before the fit (e.g. choose the training domain).
    ``latency_repeats``: also time the predictor on that many test scenes of the first condition
    (:func:`~causaltraj.experiment.latency_per_scene_ms`, on the CPU, where ``trainer.test`` leaves
    it), once per run. Records already stored are returned as they are (nothing is rebuilt when all
    are); a failed build, fit or test is a record with its ``error`` (and is not stored). The run's
    settings (:func:`protocol_settings`: the config, overrides, seed, the ``ckpt`` it tests and a
    tool's ``extra_settings`` such as a perturbation's step offset) are kept in
    ``run_dir/settings.json``; a ``run_dir`` made with other settings raises
    :class:`~causaltraj.errors.SettingsMismatchError` before anything runs. Inside
    :func:`checking_settings_only` nothing runs: the settings are checked and ``[]`` is returned,
    so a tool checks every folder of a command before its first run starts.
    """
    from causaltraj.experiment.timing import latency_per_scene_ms

    run_dir = Path(run_dir)
    paths = [record_path(run_dir, c.key) for c in conditions]
    if len(set(paths)) != len(paths):
        raise ValueError(f"{name}: two test conditions share a record file: {[c.key for c in conditions]}")
    # a folder made with other settings is an error, not a row: its records would pass for this run's
    settings = protocol_settings(config, overrides, seed, ckpt, extra_settings)
    if settings is not None:
        check_reusable(run_dir, settings)
    if _CHECK_ONLY.get():
        return []
    records = [
        RunRecord.load(p) if p.is_file() else RunRecord(name, config, seed, **c.fields)
        for p, c in zip(paths, conditions, strict=True)
    ]
    todo = [i for i, p in enumerate(paths) if not p.is_file()]
    if not todo:
        return records
    if settings is not None:
        settings = keep_settings(run_dir, settings)
    try:
        exp = build(config, overrides, seed, run_dir=run_dir)
        if prepare is not None:
            prepare(exp)
        fit = fit_or_resume(exp, run_dir, ckpt)
        params = sum(p.numel() for p in exp.task.model.parameters())  # frozen parts run at inference too
        latency = None
        for i in todo:
            record, condition = records[i], conditions[i]
            try:
                condition.apply(exp.datamodule)
                record.metrics = test_metrics(exp, fit.checkpoint, seed)
                if latency_repeats and latency is None:
                    latency = latency_per_scene_ms(exp.task.model.cpu(), exp.datamodule, latency_repeats)
                record.params, record.fit_seconds, record.latency_ms = params, fit.seconds, latency
                record.epochs, record.best_checkpoint, record.resumed = fit.epochs, fit.checkpoint, fit.resumed
                record.folder, record.settings = str(run_dir), settings
                record.save(paths[i])
            except Exception as exc:  # noqa: BLE001 - one failed condition is one error cell
                record.error = failure_message(exc)
            finally:
                condition.restore(exp.datamodule)
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - a failed run (bad config: the parser exits)
        message = failure_message(exc)  # is a row of errors, not a crash
        for i in todo:
            records[i].error = records[i].error or message
    return records
