"""Samples kept in memory (``keep_samples_in_memory``): each built once, and training unchanged bit for bit."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch
from apolloscape_fixture import write_sequence
from ethucy_fixture import write_layout, write_scene

from causaltraj.baselines import GRUPredictor
from causaltraj.data import ApolloScapeDataModule, EthUcyDataModule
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


def _ethucy(tmp_path: Path, keep: bool) -> EthUcyDataModule:
    root = tmp_path / "ethucy"
    if not root.exists():
        write_layout(root)
        for k in range(1, 4):  # more training windows than one batch, so shuffling matters
            write_scene(root / "eth" / "train" / f"more_{k}.txt", frame0=780 + 1000 * k, ped_offset=1000 * k)
    return EthUcyDataModule(root=str(root), scene="eth", batch_size=3, keep_samples_in_memory=keep)


def _apolloscape(tmp_path: Path, keep: bool) -> ApolloScapeDataModule:
    root = tmp_path / "apolloscape"
    if not root.exists():
        for k, name in enumerate(("a.txt", "b.txt", "c.txt", "d.txt")):
            write_sequence(root / name, id_offset=100 * k)
    return ApolloScapeDataModule(
        root=str(root), val_files=["c.txt"], test_files=["d.txt"], batch_size=3, keep_samples_in_memory=keep
    )


def _fields(batch) -> list:
    """Every field of a batch, tensors cloned (the originals are zeroed in place below)."""
    values = [getattr(batch, f.name) for f in dataclasses.fields(batch)]
    return [v.clone() if isinstance(v, torch.Tensor) else v for v in values]


def _same(a, b) -> bool:
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.shape == b.shape and torch.equal(a, b)
    return a == b


def _same_sample(a, b) -> bool:
    return all(_same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))


@pytest.mark.parametrize("make", [_ethucy, _apolloscape], ids=["ethucy", "apolloscape"])
def test_the_loaders_yield_the_same_batches_and_nothing_alters_a_kept_sample(tmp_path: Path, make) -> None:
    transforms = [RandomRotation(), RandomMirror()]
    epochs: dict[bool, list] = {}
    for keep in (False, True):
        dm = make(tmp_path, keep)
        dm.setup("fit")
        for t in transforms:
            t.bind(dm.agent_features, dm.map_features, dm.dt)
        train, generator, seen = dm.train_dataloader(), torch.Generator().manual_seed(0), []
        for epoch in range(3):
            train.sampler.set_epoch(epoch)
            for batch in [*train, *dm.val_dataloader()]:
                seen.append(_fields(batch))
                for value in vars(batch).values():  # an in-place change of a batch must not reach a kept sample
                    if isinstance(value, torch.Tensor) and value.is_floating_point():
                        value.mul_(0.0)
                for t in transforms:  # what on_after_batch_transfer does while training
                    batch = t(batch, generator)
        epochs[keep] = seen
        if keep:
            for split in ("train", "val"):
                kept, raw = dm._kept[split], dm.datasets[split]
                assert kept.dataset is raw and kept.loads == len(raw) == kept.kept  # each built once
                assert all(_same_sample(kept[i], raw[i]) for i in range(len(raw)))  # and unaltered
    assert len(epochs[True]) == len(epochs[False]) > 3
    for fresh, kept in zip(epochs[False], epochs[True]):
        assert len(fresh) == len(kept) and all(_same(a, b) for a, b in zip(fresh, kept))


def test_a_resumed_epoch_reads_the_kept_samples(tmp_path: Path) -> None:
    dm = _ethucy(tmp_path, True)
    dm.setup("fit")
    train = dm.train_dataloader()
    train.sampler.set_epoch(0)
    full = [_fields(b) for b in train]
    loads = dm._kept["train"].loads
    train.load_state_dict({"epoch": 0, "batches": 2})  # as after a checkpoint two batches into epoch 0
    rest = [_fields(b) for b in train]
    assert dm._kept["train"].loads == loads  # the skip path loads through the same kept samples
    assert len(rest) == len(full) - 2
    assert all(_same(a, b) for x, y in zip(full[2:], rest) for a, b in zip(x, y))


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
    root = _ethucy(tmp_path, False).root
    scores_fresh, weights_fresh = _fit(root, False, tmp_path)
    scores_kept, weights_kept = _fit(root, True, tmp_path)
    assert len(scores_fresh) == 3 and scores_fresh == scores_kept
    assert weights_fresh.keys() == weights_kept.keys()
    assert all(torch.equal(weights_fresh[k], weights_kept[k]) for k in weights_fresh)
