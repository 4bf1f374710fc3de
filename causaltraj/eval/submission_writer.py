"""The shared part of the challenge submission writers (a Lightning ``BasePredictionWriter``).

A writer is configured under ``trainer.callbacks`` and is active only in ``causaltraj predict``. It
collects, batch by batch, each predicted agent's sample id, its K global trajectories (m) and their
probabilities, and when prediction ends writes one file on rank zero through its
:meth:`SubmissionWriter.write_file` — atomically, by way of :mod:`causaltraj.io` (a temporary file
beside the target, fsynced and renamed), so a submission is never half-written. What differs
between challenges is only the file format, which each subclass supplies.
"""

from __future__ import annotations

from abc import abstractmethod
from pathlib import Path
from typing import Any

import torch
from lightning.pytorch import LightningModule, Trainer
from lightning.pytorch.callbacks import BasePredictionWriter
from lightning.pytorch.utilities import rank_zero_info


class SubmissionWriter(BasePredictionWriter):
    """Args:
    output_path: the submission file to write; a relative path is taken inside the run folder
        (``trainer.default_root_dir``, which the CLI points at the run's own folder).
    """

    def __init__(self, output_path: str) -> None:
        super().__init__(write_interval="batch")
        self.output_path = Path(output_path)
        self._ids: list[str] = []
        self._trajectories: list[torch.Tensor] = []
        self._probs: list[torch.Tensor] = []

    @abstractmethod
    def write_file(self, sample_ids: list[str], trajectories_global: torch.Tensor, probs: torch.Tensor) -> str:
        """Write the submission onto ``self.output_path``, atomically.

        ``trajectories_global``: ``B × K × T_f × 2`` (m, the dataset's global frame, float64, CPU);
        ``probs``: ``B × K``; one row per entry of ``sample_ids``, in prediction order. Returns the
        line to log (what was written, how much, where)."""

    def on_predict_start(self, trainer: Trainer, pl_module: LightningModule) -> None:
        self._ids, self._trajectories, self._probs = [], [], []
        if not self.output_path.is_absolute():
            self.output_path = Path(trainer.default_root_dir) / self.output_path

    def write_on_batch_end(
        self,
        trainer: Trainer,
        pl_module: LightningModule,
        prediction: Any,
        batch_indices: Any,
        batch: Any,
        batch_idx: int,
        dataloader_idx: int,
    ) -> None:
        self._ids += list(prediction["sample_ids"])
        self._trajectories.append(prediction["trajectories_global"].detach().cpu().double())
        self._probs.append(prediction["probs"].detach().cpu().double())

    def on_predict_epoch_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        if not trainer.is_global_zero:
            return
        if not self._ids:
            raise RuntimeError(f"{type(self).__name__}: no prediction was made; nothing to write")
        rank_zero_info(self.write_file(self._ids, torch.cat(self._trajectories), torch.cat(self._probs)))
