"""A callback for the kill-and-resume test: at a given global step it writes a marker file and
blocks, so that the test can SIGKILL the process at a known point (mid-epoch, after a checkpoint)."""

from __future__ import annotations

import time
from pathlib import Path

import lightning.pytorch as pl


class PauseAtStep(pl.Callback):
    """Args: step: global step after which to block; marker: file written when blocking starts."""

    def __init__(self, step: int, marker: str) -> None:
        self.step, self.marker = step, Path(marker)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if trainer.global_step == self.step:
            self.marker.write_text(f"{trainer.current_epoch} {batch_idx}\n")
            while True:  # wait for SIGKILL
                time.sleep(0.05)
