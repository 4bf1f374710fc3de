"""A callback for the DDP test: each process writes the batch-size-weighted sum of its training losses
and its sample count per epoch, so that the test can check the logged epoch loss against the
all-process mean computed independently."""

from __future__ import annotations

import json
from pathlib import Path

import lightning.pytorch as pl


class TrainLossRecorder(pl.Callback):
    """Args: out_dir: folder that receives ``rank{r}_epoch{e}.json`` = {"sum": Σ loss·B, "count": Σ B}."""

    def __init__(self, out_dir: str) -> None:
        self.out_dir = Path(out_dir)
        self.total, self.count = 0.0, 0

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        self.total, self.count = 0.0, 0

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        self.total += float(outputs["loss"]) * batch.batch_size
        self.count += batch.batch_size

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        path = self.out_dir / f"rank{trainer.global_rank}_epoch{trainer.current_epoch}.json"
        path.write_text(json.dumps({"sum": self.total, "count": self.count}))
