"""The experiment layer: what every tool that builds, trains, tests or times a config shares.

* :mod:`~causaltraj.experiment.factory` — :func:`build` (config files + overrides → task,
  datamodule, trainer, exactly as ``causaltraj fit`` builds them), :func:`parse_run` (the
  ``NAME::CONFIG::OVERRIDES`` run specs), :func:`absolute_overrides`, :func:`datamodule_dt`;
* :mod:`~causaltraj.experiment.record` — :class:`RunRecord`, the one record of a run on one test
  condition (JSON round-trip; ``result.json`` files of earlier ``causaltraj sweep`` calls load too);
* :mod:`~causaltraj.experiment.protocol` — :func:`fit_or_resume`, :func:`test_metrics` and
  :func:`run_conditions` (build, fit or resume, test under each condition, store each record; a
  condition whose record exists is skipped, so every protocol resumes where it stopped);
* :mod:`~causaltraj.experiment.run_settings` — :func:`run_settings` (what a sweep run was made
  with) and :func:`check_reusable` (a run folder is reused only for the same settings);
* :mod:`~causaltraj.experiment.timing` — latency with :class:`torch.utils.benchmark.Timer` and the
  size/latency/throughput figures of a model (:func:`measure_model`), its training step
  (:func:`measure_training_step`).

Loading a checkpoint's weights into a task is :func:`causaltraj.io.load_task_weights`.

Nothing here imports torch or Lightning at import time: the tools' ``--help`` stays fast.
"""

from __future__ import annotations

from causaltraj.experiment.factory import (
    Experiment,
    absolute_overrides,
    build,
    datamodule_dt,
    parse_run,
)
from causaltraj.experiment.protocol import (
    FitResult,
    TestCondition,
    failure_message,
    fit_or_resume,
    record_path,
    run_conditions,
    test_metrics,
)
from causaltraj.experiment.record import RunRecord, load_records
from causaltraj.experiment.timing import (
    latency_per_scene_ms,
    measure_model,
    measure_training_step,
    median_ms,
)

__all__ = [
    "Experiment",
    "FitResult",
    "RunRecord",
    "TestCondition",
    "absolute_overrides",
    "build",
    "datamodule_dt",
    "failure_message",
    "fit_or_resume",
    "latency_per_scene_ms",
    "load_records",
    "measure_model",
    "measure_training_step",
    "median_ms",
    "parse_run",
    "record_path",
    "run_conditions",
    "test_metrics",
]
