"""Base LightningDataModule: one place for loaders, collation and the "never load zero samples" rule."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal

import lightning.pytorch as pl
import torch
from torch.utils.data import DataLoader, Dataset
from torch.utils.data.distributed import DistributedSampler

from causaltraj.data.batch import AGENT_FEATURES, SampleCollator, SceneBatch
from causaltraj.data.transforms import BatchTransform

Split = Literal["train", "val", "test", "predict"]


class EvenUnrepeatedDistributedSampler(DistributedSampler):
    """Evaluation sampler for multi-process runs: yields *batches* (lists of dataset indices) of
    this rank's share, such that every sample of the dataset appears exactly once over all ranks
    (no padding by repetition, no dropping) and every rank yields the same number of batches.

    Rank ``r`` of ``W`` gets indices ``r, r + W, r + 2W, ...`` (``⌊N/W⌋`` or ``⌈N/W⌉`` of them) and
    splits them into ``k = min(⌈⌈N/W⌉ / batch_size⌉, ⌊N/W⌋)`` near-equal batches, so batches hold
    at most ``batch_size`` samples (one more only when ``batch_size == 1`` and W does not divide N).
    It subclasses ``DistributedSampler`` so that Lightning keeps it instead of injecting its own
    (which pads the evaluation set by repeating samples).

    Args:
        dataset: a sized map-style dataset.
        batch_size: the loader's batch size.
        num_replicas, rank: world size and this process's global rank.
    """

    def __init__(self, dataset: Dataset, batch_size: int, num_replicas: int, rank: int) -> None:
        super().__init__(dataset, num_replicas=num_replicas, rank=rank, shuffle=False, drop_last=False)
        n = len(dataset)  # type: ignore[arg-type]
        if n < num_replicas:
            raise ValueError(f"evaluation set of {n} samples is smaller than the {num_replicas} processes: "
                             "every process needs at least one sample (use fewer devices)")
        self.batch_size = batch_size
        self.num_batches = min(math.ceil(math.ceil(n / num_replicas) / batch_size), n // num_replicas)
        self.num_samples = len(range(rank, n, num_replicas))
        self.total_size = n

    def __iter__(self):
        own = torch.arange(self.rank, self.total_size, self.num_replicas)
        return iter([chunk.tolist() for chunk in own.tensor_split(self.num_batches)])

    def __len__(self) -> int:
        return self.num_batches


class _IndexedBatches(Dataset):
    """``dataset[[i, j, ...]]`` → ``[dataset[i], dataset[j], ...]`` (for a sampler that yields batches)."""

    def __init__(self, dataset: Dataset) -> None:
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)  # type: ignore[arg-type]

    def __getitem__(self, indices: list[int]) -> list:
        return [self.dataset[i] for i in indices]


class TrajectoryDataModule(pl.LightningDataModule):
    """Subclasses implement :meth:`build_dataset`; everything else (loaders, collation with
    validation, empty-split errors) is shared.

    Args:
        batch_size: samples per batch.
        num_workers: DataLoader worker processes.
        pin_memory: pin host memory (useful on GPU machines).
        train_transforms: batch transforms applied while fitting (augmentation), in order.
        eval_transforms: batch transforms applied in validation, test and predict (test-time
            perturbations of the robustness protocol), in order.
        transform_seed: seed of the transforms' random generator (one stream for training, one for
            evaluation, each restarted at the start of every validation/test/predict run so that
            every evaluation sees the same perturbations).
    """

    #: metadata every datamodule exposes, so configs and predictors can agree on input sizes
    agent_features: tuple[str, ...] = AGENT_FEATURES
    map_features: tuple[str, ...] | None = None

    def __init__(self, batch_size: int = 64, num_workers: int = 0, pin_memory: bool = False,
                 train_transforms: Sequence[BatchTransform] | None = None,
                 eval_transforms: Sequence[BatchTransform] | None = None,
                 transform_seed: int = 0) -> None:
        super().__init__()
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.pin_memory = pin_memory
        self.datasets: dict[str, Dataset] = {}
        self.train_transforms = list(train_transforms or [])
        self.eval_transforms = list(eval_transforms or [])
        self.transform_seed = transform_seed
        self._generators: dict[str, tuple[tuple, torch.Generator]] = {}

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
        # feature names are known only now (some datamodules set them from their options)
        for transform in (*self.train_transforms, *self.eval_transforms):
            transform.bind(self.agent_features, self.map_features)

    def _generator(self, stream: str) -> torch.Generator:
        """The generator of ``stream``; the eval stream restarts whenever a new evaluation run begins
        (a change of trainer function, stage, epoch or global step), so each run sees the same draws."""
        key: tuple = (stream,)
        if stream == "eval" and self.trainer is not None:
            state = self.trainer.state
            key = (stream, state.fn, state.stage, self.trainer.current_epoch, self.trainer.global_step)
        if self._generators.get(stream, (None,))[0] != key:
            self._generators[stream] = (key, torch.Generator().manual_seed(self.transform_seed + (stream == "eval")))
        return self._generators[stream][1]

    def on_after_batch_transfer(self, batch: Any, dataloader_idx: int) -> Any:
        if not isinstance(batch, SceneBatch):
            return batch
        training = self.trainer is not None and self.trainer.training
        transforms = self.train_transforms if training else self.eval_transforms
        if not transforms:
            return batch
        generator = self._generator("train" if training else "eval")
        for transform in transforms:
            batch = transform(batch, generator)
        return batch

    def _loader(self, split: Split, shuffle: bool) -> DataLoader:
        """The loader of ``split``. On one process (or for ``train``/``predict``, where Lightning's own
        samplers are right: training may repeat samples, predict is unrepeated) it is a plain
        DataLoader. For ``val``/``test`` under a multi-process trainer it batches with
        :class:`EvenUnrepeatedDistributedSampler`, so every sample is evaluated exactly once and
        every rank runs the same number of batches (DDP broadcasts buffers in every forward, so
        uneven batch counts would deadlock models with buffers)."""
        dataset = self._dataset(split)
        collate = SampleCollator(require_future=split != "predict")
        common: dict[str, Any] = {"num_workers": self.num_workers, "pin_memory": self.pin_memory,
                                  "persistent_workers": self.num_workers > 0}
        trainer = self.trainer
        world = 1 if trainer is None else int(trainer.world_size)
        if split in ("val", "test") and world > 1 and trainer is not None:
            sampler = EvenUnrepeatedDistributedSampler(dataset, self.batch_size, num_replicas=world,
                                                       rank=int(trainer.global_rank))
            # batch_size=None: the sampler yields whole batches of indices, _IndexedBatches fetches them
            return DataLoader(_IndexedBatches(dataset), batch_size=None, sampler=sampler,
                              collate_fn=collate, **common)
        return DataLoader(dataset, batch_size=self.batch_size, shuffle=shuffle, collate_fn=collate, **common)

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)

    def predict_dataloader(self) -> DataLoader:
        return self._loader("predict", shuffle=False)
