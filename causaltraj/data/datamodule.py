"""Base LightningDataModule: one place for loaders, collation and the "never load zero samples" rule."""

from __future__ import annotations

from typing import Literal

import lightning.pytorch as pl
from torch.utils.data import DataLoader, Dataset

from causaltraj.data.batch import AGENT_FEATURES, SampleCollator

Split = Literal["train", "val", "test", "predict"]


class TrajectoryDataModule(pl.LightningDataModule):
    """Subclasses implement :meth:`build_dataset`; everything else (loaders, collation with
    validation, empty-split errors) is shared.

    Args:
        batch_size: samples per batch.
        num_workers: DataLoader worker processes.
        pin_memory: pin host memory (useful on GPU machines).
    """

    #: metadata every datamodule exposes, so configs and predictors can agree on input sizes
    agent_features: tuple[str, ...] = AGENT_FEATURES
    map_features: tuple[str, ...] | None = None

    def __init__(self, batch_size: int = 64, num_workers: int = 0, pin_memory: bool = False) -> None:
        super().__init__()
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.pin_memory = pin_memory
        self.datasets: dict[str, Dataset] = {}

    def build_dataset(self, split: Split) -> Dataset:
        raise NotImplementedError

    def _dataset(self, split: Split) -> Dataset:
        if split not in self.datasets:
            ds = self.build_dataset(split)
            if len(ds) == 0:  # type: ignore[arg-type]
                raise ValueError(f"{type(self).__name__}: split {split!r} has 0 samples; check the data "
                                 "paths and filters in the config")
            self.datasets[split] = ds
        return self.datasets[split]

    def setup(self, stage: str) -> None:
        splits: dict[str, tuple[Split, ...]] = {
            "fit": ("train", "val"), "validate": ("val",), "test": ("test",), "predict": ("predict",)}
        for split in splits[stage]:
            self._dataset(split)

    def _loader(self, split: Split, shuffle: bool) -> DataLoader:
        return DataLoader(
            self._dataset(split),
            batch_size=self.batch_size,
            shuffle=shuffle,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            persistent_workers=self.num_workers > 0,
            collate_fn=SampleCollator(require_future=split != "predict"),
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)

    def predict_dataloader(self) -> DataLoader:
        return self._loader("predict", shuffle=False)
