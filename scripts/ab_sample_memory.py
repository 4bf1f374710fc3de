"""A/B of ``keep_samples_in_memory`` in one process, without and with the kept samples (same config,
seed and data): the training loader alone, or a short fit.

    OMP_NUM_THREADS=1 python scripts/ab_sample_memory.py loader configs/ethucy/gru.yaml 2 -- \
        --data.root data/ethucy --data.scene eth --data.window_stride 3
    OMP_NUM_THREADS=1 python scripts/ab_sample_memory.py fit configs/ethucy/gru.yaml 3 -- \
        --data.root data/ethucy --data.scene eth --data.window_stride 3

``loader``: seconds to iterate the training loader (load + collate) per epoch, and whether every
batch is identical. ``fit``: seconds per training epoch (its validation included) and the val score
of every epoch. Both print the ratio over epochs 2.. (epoch 1 builds every sample in both settings).
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time

import lightning.pytorch as pl
import torch

from causaltraj.experiment.factory import Experiment, build


def _build(config: str, overrides: list[str], keep: bool, epochs: int, run_dir: str | None = None) -> Experiment:
    """The config's task, datamodule and trainer, built as ``causaltraj fit`` builds them."""
    quiet = ["--trainer.enable_progress_bar", "false", "--trainer.enable_model_summary", "false"]
    extra = ["--data.keep_samples_in_memory", str(keep).lower(), "--trainer.max_epochs", str(epochs)]
    extra += ["--trainer.num_sanity_val_steps", "0"]
    return build(config, [*overrides, *extra, *quiet], seed=0, run_dir=run_dir)


def _fields(batch) -> list:
    return [getattr(batch, f.name) for f in dataclasses.fields(batch)]


def _equal(x, y) -> bool:
    if isinstance(x, torch.Tensor):
        return isinstance(y, torch.Tensor) and x.dtype == y.dtype and x.shape == y.shape and torch.equal(x, y)
    return x == y


def _same(a: list, b: list) -> bool:
    return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))


def loader(config: str, overrides: list[str], epochs: int, keep: bool) -> tuple[list[float], list]:
    dm = _build(config, overrides, keep, epochs).datamodule
    dm.setup("fit")
    train = dm.train_dataloader()
    times, batches = [], []
    for epoch in range(epochs):
        train.sampler.set_epoch(epoch)
        start = time.perf_counter()
        batches += [_fields(b) for b in train]
        times.append(time.perf_counter() - start)
    return times, batches


def fit(config: str, overrides: list[str], epochs: int, keep: bool) -> tuple[list[float], list[float]]:
    with tempfile.TemporaryDirectory() as run_dir:  # the config's checkpoints and logs, thrown away
        exp = _build(config, overrides, keep, epochs, run_dir)
        task = exp.task
        monitor = getattr(task, "lr_monitor", None) or task.default_monitor[0]  # the configs' early-stopping metric
        times: list[float] = []
        scores: list[float] = []

        class Clock(pl.Callback):
            def on_train_epoch_start(self, trainer, module):
                self.start = time.perf_counter()

            def on_train_epoch_end(self, trainer, module):  # after the epoch's validation
                times.append(time.perf_counter() - self.start)
                scores.append(float(trainer.callback_metrics[monitor]))

        exp.trainer.callbacks.append(Clock())
        exp.trainer.fit(task, datamodule=exp.datamodule)
    return times, scores


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("mode", choices=("loader", "fit"))
    parser.add_argument("config")
    parser.add_argument("epochs", type=int)
    parser.add_argument("overrides", nargs="*", help="after --: overrides of the config, e.g. --data.root DIR")
    args = parser.parse_args()
    torch.set_num_threads(1)
    measure = loader if args.mode == "loader" else fit
    out = {keep: measure(args.config, args.overrides, args.epochs, keep) for keep in (False, True)}
    for keep, (times, values) in out.items():
        shown = f", val scores {values}" if args.mode == "fit" else f", {len(values)} batches"
        print(f"keep_samples_in_memory={keep}: epoch s {[round(t, 1) for t in times]}{shown}")
    later = [sum(out[k][0][1:]) / max(1, len(out[k][0]) - 1) for k in (False, True)]
    fresh, kept = out[False][1], out[True][1]
    if args.mode == "fit":
        same = fresh == kept
    else:
        same = len(fresh) == len(kept) and all(_same(a, b) for a, b in zip(fresh, kept))
    what = "val scores" if args.mode == "fit" else "batches"
    ratio = later[0] / later[1]
    print(f"epochs 2..{args.epochs}: {later[0]:.1f} s → {later[1]:.1f} s, {ratio:.2f}x; identical {what}: {same}")


if __name__ == "__main__":
    main()
