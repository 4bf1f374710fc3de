"""Samples kept in memory after their first load, for datasets whose ``__getitem__`` is deterministic.

Building an ETH/UCY or ApolloScape sample (cut the window, rotate it into the target frame, derive
velocities and accelerations, pick the nearest neighbours) costs about 2 ms of one CPU core, the
same work every epoch. Augmentation happens per batch, after collation
(:meth:`~causaltraj.data.datamodule.TrajectoryDataModule.on_after_batch_transfer`), so the samples
themselves never change between epochs and keeping them is exact: the loader yields the same
batches, bit for bit, and training consumes the same random numbers. Collation copies every tensor
into new batch tensors, so nothing downstream can alter a kept sample.

Not for datasets that draw random numbers in ``__getitem__`` or whose samples are large (BEV
rasters, long map polylines); memory is about the samples' tensor bytes (ETH/UCY 3.2 kB, ApolloScape 3.9 kB a sample).
"""

from __future__ import annotations

from typing import Any

from torch.utils.data import Dataset


class SamplesInMemory(Dataset):
    """``dataset[i]`` loaded once, then returned from memory (same object) at every later access.

    Args:
        dataset: a sized map-style dataset whose ``__getitem__`` depends on the index only.
    """

    def __init__(self, dataset: Dataset) -> None:
        self.dataset = dataset
        self._samples: list[Any] = [None] * len(dataset)  # type: ignore[arg-type]
        self.loads = 0  # calls that reached the wrapped dataset (the first access of each index)

    def __len__(self) -> int:
        return len(self._samples)

    def __getitem__(self, index: int) -> Any:
        i = int(index)
        if not -len(self._samples) <= i < len(self._samples):
            raise IndexError(f"sample index {i} out of range for a dataset of {len(self._samples)} samples")
        sample = self._samples[i]
        if sample is None:
            sample = self.dataset[i]
            self._samples[i] = sample
            self.loads += 1
        return sample

    @property
    def kept(self) -> int:
        """How many samples are in memory."""
        return sum(s is not None for s in self._samples)
