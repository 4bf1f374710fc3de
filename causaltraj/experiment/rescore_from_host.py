"""A trained host's mode scores refit on its frozen weights (``causaltraj sweep --rescore-from``).

The config is the host's own model with ``mode_score_refit_epochs > 0`` in its task
(e.g. ``configs/ethucy/causaltraj_host_rescored.yaml``). :func:`rescore_from_host` loads the
finished host run's tested checkpoint into it (every key: the same model), refits the mode-score
head on the training split with everything else frozen, keeping the epoch of lowest validation
minADE_1 (:func:`causaltraj.tasks.refit_mode_scores`; epoch 0 is the host's head), stores the model
as ``checkpoints/rescored.ckpt`` and tests it. The trajectories are the host's, so the pair of
records measures what the ranking of the modes changes and nothing else.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from causaltraj.experiment.factory import Experiment
from causaltraj.experiment.host_weights import evaluate_on_host_weights
from causaltraj.experiment.record import RunRecord


def _refit(config: str) -> Callable[[Experiment, str], Callable[[], dict[str, Any]]]:
    def step(exp: Experiment, checkpoint: str) -> Callable[[], dict[str, Any]]:
        from causaltraj.io import load_task_weights
        from causaltraj.tasks.mode_score_refit import refit_mode_scores

        task = exp.task
        epochs = int(getattr(task, "mode_score_refit_epochs", 0) or 0)
        if epochs < 1:
            raise ValueError(
                f"{config}: --rescore-from needs a task with mode_score_refit_epochs > 0 (the refit's "
                "epochs); this config does not refit its mode scores"
            )
        load_task_weights(task, checkpoint, "the host checkpoint")
        dm = exp.datamodule
        dm.setup("fit")
        # the batches fit and validate would see (the datamodule's loaders, its train transforms)
        done = refit_mode_scores(
            task.model, dm.train_dataloader, dm.val_dataloader, epochs, lr=float(task.mode_score_refit_lr)
        )
        return lambda: {"rescore_epoch": done.epoch, "rescore_scores": [round(s, 6) for s in done.scores]}

    return step


def rescore_from_host(
    config: str,
    seed: int,
    folder: Path,
    overrides: list[str],
    test_overrides: list[str],
    host: RunRecord,
    axis: str = "",
    commit: str | None = None,
    settings: dict[str, Any] | None = None,
) -> RunRecord:
    """Refit the mode scores of the finished ``host`` run's weights as ``config`` asks and test
    the result (:func:`causaltraj.experiment.host_weights.evaluate_on_host_weights`: the record is
    ``folder/result.json``, reused when it exists). ``fit_seconds`` is the refit's wall time,
    ``rescore_epoch`` the refit epoch kept (0: the host's head validated best) and
    ``rescore_scores`` the validation minADE_1 (m) after each refit epoch, index 0 before the first.

    Raises ``ValueError`` when the config's task asks for no refit, when its model names no
    mode-score modules, when the host has no tested checkpoint or its weights do not fit."""
    return evaluate_on_host_weights(
        config,
        seed,
        folder,
        overrides,
        test_overrides,
        host,
        _refit(config),
        "rescored.ckpt",
        "--rescore-from",
        axis=axis,
        commit=commit,
        settings=settings,
    )
