"""A trained host's mode scores refit on its frozen weights (``causaltraj sweep --rescore-from``).

The config is the host's own model with ``mode_score_refit_epochs > 0`` in its task
(e.g. ``configs/ethucy/causaltraj_host_rescored.yaml``). :data:`MODE_SCORE_REFIT` (run by
:func:`causaltraj.experiment.host_weights.evaluate_on_host_weights`) loads the
finished host run's tested checkpoint into it (every key: the same model), refits the mode-score
head on the training split with everything else frozen, keeping the epoch of lowest validation
minADE_1 (:func:`causaltraj.tasks.refit_mode_scores`; epoch 0 is the host's head), stores the model
as ``checkpoints/rescored.ckpt`` and tests it. The trajectories are the host's, so the pair of
records measures what the ranking of the modes changes and nothing else. The record's
``fit_seconds`` is the refit's wall time, ``rescore_epoch`` the refit epoch kept (0: the host's head
validated best) and ``rescore_scores`` the validation minADE_1 (m) after each refit epoch, index 0
before the first. A config whose task asks for no refit, or whose model names no mode-score
modules, is a ``ValueError``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from causaltraj.experiment.factory import Experiment
from causaltraj.experiment.host_weights import PostHoc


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
        # the batches fit and validate would see: the datamodule's loaders and transforms
        # (training augmentation for the refit, evaluation transforms for choosing its epoch)
        done = refit_mode_scores(
            task.model,
            dm.train_dataloader,
            dm.val_dataloader,
            epochs,
            lr=float(task.mode_score_refit_lr),
            transform=getattr(dm, "transformed", None),
        )
        return lambda: {"rescore_epoch": done.epoch, "rescore_scores": [round(s, 6) for s in done.scores]}

    return step


#: ``causaltraj sweep --rescore-from``: the refit, stored as ``rescored.ckpt``
MODE_SCORE_REFIT = PostHoc("--rescore-from", "rescored.ckpt", _refit)
