"""Samples kept in memory (``keep_samples_in_memory``): each built once, and training unchanged bit for bit."""

from __future__ import annotations

import dataclasses

import lightning.pytorch as pl
import pytest
import torch
from ethucy_fixture import write_layout, write_scene

from causaltraj.baselines import GRUPredictor
from causaltraj.data import EthUcyDataModule
from causaltraj.data.sample_memory import SamplesInMemory
from causaltraj.data.transforms import RandomMirror, RandomRotation
from causaltraj.tasks import TrajectoryTask


class _Counting(torch.utils.data.Dataset):
    def __init__(self, n: int) -> None:
        self.n, self.calls = n, 0

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> dict:
        self.calls += 1
        return {"i": i, "x": torch.full((2,), float(i))}


def test_each_sample_is_built_once():
    inner = _Counting(5)
    kept = SamplesInMemory(inner)
    first = [kept[i] for i in range(5)]
    again = [kept[i] for i in (4, 0, 2, 1, 3, -1)]
    assert inner.calls == 5 and kept.loads == 5 and kept.kept == 5 and len(kept) == 5
    assert again[0] is first[4] and again[-1] is first[4]
    with pytest.raises(IndexError, match="index 5 out of range for a dataset of 5"):
        kept[5]


def _layout(tmp_path):
    root = write_layout(tmp_path / "ethucy")
    for k in range(1, 4):  # more training windows than one batch, so shuffling matters
        write_scene(root / "eth" / "train" / f"more_{k}.txt", frame0=780 + 1000 * k, ped_offset=1000 * k)
    return root


def _fields(batch) -> list:
    return [getattr(batch, f.name) for f in dataclasses.fields(batch)]


def _same(a, b) -> bool:
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b)
    return a == b


def test_the_loader_yields_the_same_batches_and_augmenting_them_leaves_the_samples_alone(tmp_path):
    root = _layout(tmp_path)
    transforms = [RandomRotation(), RandomMirror()]
    epochs: dict[bool, list] = {}
    for keep in (False, True):
        dm = EthUcyDataModule(root=str(root), scene="eth", batch_size=3, keep_samples_in_memory=keep)
        dm.setup("fit")
        for t in transforms:
            t.bind(dm.agent_features, dm.map_features, dm.dt)
        loader, generator, seen = dm.train_dataloader(), torch.Generator().manual_seed(0), []
        for epoch in range(3):
            loader.sampler.set_epoch(epoch)
            for batch in loader:
                seen.append(_fields(batch))
                for t in transforms:  # what on_after_batch_transfer does while training
                    batch = t(batch, generator)
                batch.target_history.mul_(0.0)  # even an in-place change of a batch must not reach a kept sample
        epochs[keep] = seen
        if keep:
            assert dm._kept["train"].loads == len(dm.datasets["train"]) == 16
    assert len(epochs[True]) == len(epochs[False]) == 18
    for fresh, kept in zip(epochs[False], epochs[True]):
        assert all(_same(a, b) for a, b in zip(fresh, kept))


def _fit(root, keep: bool, tmp_path) -> tuple[list[float], dict[str, torch.Tensor]]:
    pl.seed_everything(3, verbose=False)
    dm = EthUcyDataModule(
        root=str(root),
        scene="eth",
        batch_size=4,
        keep_samples_in_memory=keep,
        train_transforms=[RandomRotation(), RandomMirror()],
    )
    task = TrajectoryTask(model=GRUPredictor(num_modes=3, use_map=False, hidden_dim=16), eval_modes=[1, 3])
    scores: list[float] = []

    class Record(pl.Callback):
        def on_train_epoch_end(self, trainer, module):  # after the epoch's validation has logged
            scores.append(float(trainer.callback_metrics["val/minADE_3"]))

    trainer = pl.Trainer(
        max_epochs=3,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=[Record()],
        default_root_dir=str(tmp_path / f"keep{keep}"),
    )
    trainer.fit(task, datamodule=dm)
    return scores, {k: v.clone() for k, v in task.state_dict().items()}


def test_training_is_identical_with_the_samples_kept(tmp_path):
    root = _layout(tmp_path)
    scores_fresh, weights_fresh = _fit(root, False, tmp_path)
    scores_kept, weights_kept = _fit(root, True, tmp_path)
    assert len(scores_fresh) == 3 and scores_fresh == scores_kept
    assert weights_fresh.keys() == weights_kept.keys()
    assert all(torch.equal(weights_fresh[k], weights_kept[k]) for k in weights_fresh)
