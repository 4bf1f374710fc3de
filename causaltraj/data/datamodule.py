"""Base LightningDataModule: one place for loaders, collation and the "never load zero samples" rule."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any, Literal

import lightning.pytorch as pl
import torch
from lightning.pytorch.utilities import rank_zero_info
from torch.utils.data import DataLoader, Dataset
from torch.utils.data.distributed import DistributedSampler

from causaltraj.data.batch import (
    AGENT_FEATURES,
    MAX_MAP_POLYLINES,
    MAX_NEIGHBOURS,
    MAX_POLYLINE_POINTS,
    SampleCollator,
    SceneBatch,
)
from causaltraj.data.random_source import SampleKeyedRandom
from causaltraj.data.sample_memory import SamplesInMemory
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
            raise ValueError(
                f"evaluation set of {n} samples is smaller than the {num_replicas} processes: "
                "every process needs at least one sample (use fewer devices)"
            )
        self.batch_size = batch_size
        self.num_batches = min(math.ceil(math.ceil(n / num_replicas) / batch_size), n // num_replicas)
        self.num_samples = len(range(rank, n, num_replicas))
        self.total_size = n

    def __iter__(self):
        own = torch.arange(self.rank, self.total_size, self.num_replicas)
        return iter([chunk.tolist() for chunk in own.tensor_split(self.num_batches)])

    def __len__(self) -> int:
        return self.num_batches


class ResumableDataLoader(DataLoader):
    """A DataLoader over a ``DistributedSampler`` (``drop_last=False``) with the ``state_dict`` /
    ``load_state_dict`` interface that Lightning stores in checkpoints: the epoch and the number
    of batches already yielded in it. After ``load_state_dict``, the next iteration of that epoch
    skips those batches (at the index level, no sample is loaded for nothing); ``len`` stays the
    full epoch length, as Lightning expects. Counting happens in the main process, so it is exact
    with worker processes too."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if not isinstance(self.sampler, DistributedSampler) or self.batch_size is None:
            raise TypeError("ResumableDataLoader needs a DistributedSampler and a batch_size")
        self._yielded = 0
        self._skip: tuple[int, int] | None = None  # (epoch, batches) to skip at the next iteration

    def __iter__(self):
        sampler: DistributedSampler = self.sampler  # type: ignore[assignment]
        skip = 0
        if self._skip is not None and self._skip[0] == sampler.epoch:
            skip = self._skip[1]
        self._skip = None
        self._yielded = skip
        if skip == 0:
            inner = super().__iter__()
        else:  # a loader over the remaining indices of this epoch's permutation
            rest = list(sampler)[skip * int(self.batch_size) :]
            inner = iter(
                DataLoader(
                    self.dataset,
                    batch_size=self.batch_size,
                    sampler=rest,
                    collate_fn=self.collate_fn,
                    num_workers=self.num_workers,
                    pin_memory=self.pin_memory,
                )
            )
        for batch in inner:
            self._yielded += 1
            yield batch

    def state_dict(self) -> dict[str, int]:
        return {"epoch": int(self.sampler.epoch), "batches": int(self._yielded)}  # type: ignore[attr-defined]

    def load_state_dict(self, state: dict[str, int]) -> None:
        epoch, batches = int(state["epoch"]), int(state["batches"])
        self.sampler.set_epoch(epoch)  # type: ignore[attr-defined]
        self._skip = (epoch, batches) if 0 < batches < len(self) else None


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
    validation, empty-split errors, transforms, saving the hyper-parameters) is shared.

    A subclass takes its own options and passes the rest on with ``**kwargs`` (the Lightning CLI
    and ``--help`` still see every option of this class)::

        class MyDataModule(TrajectoryDataModule):
            dt = 0.1                                   # s between observed steps (transforms read it)
            map_features = None                        # no map; else the names of the map point features

            def __init__(self, root: str = "data/mine", history_steps: int = 10, **kwargs: Any) -> None:
                super().__init__(**kwargs)             # saves root, history_steps and these options
                self.root, self.history_steps = Path(root), history_steps

            def build_dataset(self, split: Split) -> Dataset: ...

    Every ``__init__`` argument of the subclass chain is saved with ``save_hyperparameters`` here
    (checkpoints store them as ``datamodule_hyper_parameters``) except those in :attr:`hparams_ignore`.

    Args:
        batch_size: samples per batch.
        num_workers: DataLoader worker processes.
        pin_memory: pin host memory (useful on GPU machines).
        train_transforms: batch transforms applied while fitting (augmentation), in order.
        eval_transforms: batch transforms applied in validation, test and predict (test-time
            perturbations of the robustness protocol), in order.
        transform_seed: seed of the transforms' random numbers. Training draws from one
            ``torch.Generator`` stream per process seeded with it (plus an offset per DDP rank;
            saved in checkpoints, so a resumed run continues the stream). Evaluation draws are keyed per sample
            (:class:`~causaltraj.data.random_source.SampleKeyedRandom`, seed
            ``f"{transform_seed}/eval"``): a sample's perturbation depends on the seed and its id
            only — the same in every validation epoch and test run, whatever the batch size, loader
            order or number of DDP processes.
        keep_samples_in_memory: keep every training and validation sample after its first load
            (:class:`~causaltraj.data.sample_memory.SamplesInMemory`), so later epochs skip
            building it again. Exact only for datasets whose ``__getitem__`` is deterministic
            (augmentation is per batch, so it stays random); datamodules with small deterministic
            samples (ETH/UCY, ApolloScape) default to ``True``. With ``num_workers > 0`` each
            (persistent) worker keeps its own copy, and the main process one more where it reads a
            split itself (the TDE calibration's loader), so memory grows with the workers.
    """

    #: metadata every datamodule exposes, so configs and predictors can agree on input sizes
    agent_features: tuple[str, ...] = AGENT_FEATURES
    map_features: tuple[str, ...] | None = None
    #: seconds between observed steps where the dataset fixes it (transforms that derive kinematics use it)
    dt: float | None = None
    #: ``__init__`` arguments not saved as hyper-parameters
    hparams_ignore: tuple[str, ...] = ()

    def __init__(
        self,
        batch_size: int = 64,
        num_workers: int = 0,
        pin_memory: bool = False,
        train_transforms: Sequence[BatchTransform] | None = None,
        eval_transforms: Sequence[BatchTransform] | None = None,
        transform_seed: int = 0,
        keep_samples_in_memory: bool = False,
    ) -> None:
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
        self.keep_samples_in_memory = keep_samples_in_memory
        self._kept: dict[str, SamplesInMemory] = {}  # per split, across the loaders of a run
        self._train_generator: torch.Generator | None = None
        # scenes seen / cut by each collate cap since the stage started (logged once, at teardown)
        self._cap_counts = [0, 0, 0, 0]
        # the arguments of every __init__ of the subclass chain (Lightning walks up the calling frames)
        self.save_hyperparameters(ignore=list(self.hparams_ignore))

    def build_dataset(self, split: Split) -> Dataset:
        raise NotImplementedError

    def split_description(self, split: Split) -> str:
        """What ``split`` was built from (files read, the rule a sample must meet), for the error when
        it has no sample; datamodules that read files override it."""
        return ""

    def _dataset(self, split: Split) -> Dataset:
        if split not in self.datasets:
            ds = self.build_dataset(split)
            if len(ds) == 0:  # type: ignore[arg-type]
                detail = self.split_description(split)
                raise ValueError(
                    f"{type(self).__name__}: split {split!r} has 0 samples; check the data "
                    f"paths and filters in the config{f' ({detail})' if detail else ''}"
                )
            self.datasets[split] = ds
        return self.datasets[split]

    def setup(self, stage: str) -> None:
        splits: dict[str, tuple[Split, ...]] = {
            "fit": ("train", "val"),
            "validate": ("val",),
            "test": ("test",),
            "predict": ("predict",),
        }
        for split in splits[stage]:
            self._dataset(split)
        # feature names are known only now (some datamodules set them from their options)
        for transform in (*self.train_transforms, *self.eval_transforms):
            transform.bind(self.agent_features, self.map_features, self.dt)

    def _rank(self) -> int:
        return int(getattr(self.trainer, "global_rank", 0) or 0) if self.trainer is not None else 0

    def _generator(self) -> torch.Generator:
        """The training transforms' stream (created on first use). Each DDP process seeds its own
        (``transform_seed + 1000003 · rank``; rank 0, and so every single-process run, uses
        ``transform_seed``), so processes do not draw the same augmentation sequence."""
        if self._train_generator is None:
            self._train_generator = torch.Generator().manual_seed(self.transform_seed + 1000003 * self._rank())
        return self._train_generator

    def eval_random_source(self, batch: SceneBatch) -> SampleKeyedRandom:
        """The per-sample random source of an evaluation batch (one substream per transform)."""
        return SampleKeyedRandom.from_ids(batch.sample_ids, f"{self.transform_seed}/eval")

    def state_dict(self) -> dict[str, Any]:
        """The training transforms' random stream, saved in checkpoints so a resumed run continues it.
        Only rank 0's state reaches the checkpoint file: under DDP the other processes restart their
        own streams on resume (from their rank seeds) instead of copying rank 0's."""
        if self._train_generator is None:
            return {}
        return {"train_transform_generator": self._train_generator.get_state()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        if "train_transform_generator" in state_dict and self._rank() == 0:
            self._train_generator = torch.Generator()
            self._train_generator.set_state(state_dict["train_transform_generator"])

    def on_after_batch_transfer(self, batch: Any, dataloader_idx: int) -> Any:
        if not isinstance(batch, SceneBatch):
            return batch
        # counted here, in the trainer's process: collation may run in DataLoader workers
        self._cap_counts[0] += batch.batch_size
        for k, n in enumerate(batch.capped):
            self._cap_counts[k + 1] += int(n)
        return self.transformed(batch, training=self.trainer is not None and self.trainer.training)

    def transformed(self, batch: SceneBatch, training: bool) -> SceneBatch:
        """``batch`` after the training transforms (``training``: drawn from the training stream)
        or the evaluation transforms (per-sample streams) — what fit, validate and test apply to
        every batch after it reaches its device; for code that iterates the loaders itself."""
        transforms = self.train_transforms if training else self.eval_transforms
        if not transforms:
            return batch
        if training:
            generator = self._generator()
            for transform in transforms:
                batch = transform(batch, generator)
            return batch
        source = self.eval_random_source(batch)
        for i, transform in enumerate(transforms):
            batch = transform(batch, source.substream(i))
        return batch

    def capped_summary(self) -> str | None:
        """One line on the scenes the collate caps cut since the stage started (``None``: none was)."""
        seen, nb, pl_, pts = self._cap_counts
        if not (nb or pl_ or pts):
            return None
        parts = [
            f"{n} over {cap} {what}"
            for n, cap, what in (
                (nb, MAX_NEIGHBOURS, "neighbours"),
                (pl_, MAX_MAP_POLYLINES, "map polylines"),
                (pts, MAX_POLYLINE_POINTS, "points per polyline"),
            )
            if n
        ]
        return (
            f"{type(self).__name__}: the collate caps cut scenes this run (of {seen} scenes batched on this "
            f"process: {', '.join(parts)}); the nearest neighbours / polylines were kept and long polylines "
            "subsampled (causaltraj.data.batch.MAX_NEIGHBOURS)"
        )

    def teardown(self, stage: str) -> None:
        # once per run (fit includes its validation): how many scenes the caps changed
        summary = self.capped_summary()
        if summary is not None:
            rank_zero_info(summary)
        self._cap_counts = [0, 0, 0, 0]
        super().teardown(stage)

    def _loader(self, split: Split, shuffle: bool) -> DataLoader:
        """The loader of ``split``.

        * ``train``: a :class:`ResumableDataLoader` over a ``DistributedSampler`` (one replica on one
          process): the order of epoch ``e`` is a permutation seeded by ``seed_everything``'s seed
          + ``e``, independent of the global random state, and a run resumed from a mid-epoch
          checkpoint continues with the batches the interrupted run had not yet seen.
        * ``val``/``test`` under a multi-process trainer: batches of
          :class:`EvenUnrepeatedDistributedSampler`, so every sample is evaluated exactly once and
          every rank runs the same number of batches (DDP broadcasts buffers in every forward, so
          uneven batch counts would deadlock models with buffers).
        * otherwise (one process, or ``predict``, where Lightning's own sampler is unrepeated) a
          plain DataLoader.
        """
        dataset = self._dataset(split)
        if self.keep_samples_in_memory and split in ("train", "val"):  # test and predict read each sample once
            if split not in self._kept or self._kept[split].dataset is not dataset:
                self._kept[split] = SamplesInMemory(dataset)
            dataset = self._kept[split]
        collate = SampleCollator(require_future=split != "predict")
        common: dict[str, Any] = {
            "num_workers": self.num_workers,
            "pin_memory": self.pin_memory,
            "persistent_workers": self.num_workers > 0,
        }
        trainer = self.trainer
        world = 1 if trainer is None else int(trainer.world_size)
        rank = 0 if trainer is None else int(trainer.global_rank)
        if split == "train":
            sampler = DistributedSampler(
                dataset, num_replicas=world, rank=rank, shuffle=shuffle, seed=int(os.environ.get("PL_GLOBAL_SEED", "0"))
            )
            return ResumableDataLoader(
                dataset, batch_size=self.batch_size, sampler=sampler, collate_fn=collate, **common
            )
        if split in ("val", "test") and world > 1:
            batches = EvenUnrepeatedDistributedSampler(dataset, self.batch_size, num_replicas=world, rank=rank)
            # batch_size=None: the sampler yields whole batches of indices, _IndexedBatches fetches them
            return DataLoader(_IndexedBatches(dataset), batch_size=None, sampler=batches, collate_fn=collate, **common)
        return DataLoader(dataset, batch_size=self.batch_size, shuffle=shuffle, collate_fn=collate, **common)

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)

    def predict_dataloader(self) -> DataLoader:
        return self._loader("predict", shuffle=False)
