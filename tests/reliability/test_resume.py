"""Resumable and deterministic runs, atomic checkpoints.

* Same seed → identical metrics (two fits in fresh processes-worth of state, bitwise equal).
* A fit SIGKILLed mid-epoch resumes with ``--ckpt_path last`` and ends with the same weights and
  test metrics as the uninterrupted run. Tolerance: exact. On CPU with one thread every operation
  runs in the same order in both runs: the training permutation of epoch e is seeded by seed + e
  (``ResumableDataLoader`` skips the batches already seen), the optimizer, scheduler and loop state
  come from the checkpoint, and ``RNGStateCheckpoint`` restores the global random state before the
  first resumed batch (the diffusion backdoor of gru_causal_v1 draws noise in every training step).
  Multi-threaded or GPU kernels may reduce in a different order; there compare with rtol ~1e-5.
* A truncated checkpoint is reported naming the file, never loaded.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch

from causaltraj.baselines import ConstantVelocity
from causaltraj.cli import main
from causaltraj.data import SyntheticDataModule
from causaltraj.io import AtomicCheckpointIO, CorruptFileError
from causaltraj.tasks import TrajectoryTask
from tests.reliability.cli_runs import CONFIGS, command, env, last_with, logged_metrics, run_cli

CONFIG = str(CONFIGS / "gru_causal_v1.yaml")  # its diffusion strata draw noise in every step
#: the checkpoints folder of the first run in a working directory
CKPTS = Path("runs") / "synthetic" / "gru_causal_v1" / "version_0" / "checkpoints"
SMALL = [
    "--data.num_train",
    "64",
    "--data.num_val",
    "16",
    "--data.num_test",
    "37",
    "--data.batch_size",
    "8",
    "--trainer.enable_progress_bar",
    "false",
    "--trainer.accelerator",
    "cpu",
    "--trainer.devices",
    "1",
]
#: 8 batches per epoch, 3 epochs = 24 steps; "last" is written every 4 steps (mid-epoch at 4, 12, 20)
RESUMABLE = """
trainer:
  max_epochs: 3
  plugins:
    - class_path: causaltraj.io.AtomicCheckpointIO
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {filename: "step{step}", every_n_train_steps: 4, save_last: true,
                  enable_version_counter: false}
    - class_path: causaltraj.io.RNGStateCheckpoint
"""
PAUSE = """
    - class_path: tests.reliability.pause_callback.PauseAtStep
      init_args: {{step: {step}, marker: {marker}}}
"""


def _fragment(directory: Path, text: str) -> str:
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "resumable.yaml"
    path.write_text(text)
    return str(path)


def _test_metrics(directory: Path, ckpt: Path) -> dict[str, float]:
    run_cli(directory, "test", "--config", CONFIG, *SMALL, "--ckpt_path", str(ckpt))
    return last_with(logged_metrics(directory / "runs"), "test/minADE_5")


def test_same_seed_gives_identical_metrics(tmp_path, monkeypatch):
    results = []
    for name in ("a", "b"):
        run = tmp_path / name
        run.mkdir()
        monkeypatch.chdir(run)
        args = ["--config", CONFIG, *SMALL, "--trainer.max_epochs", "1"]
        assert main(["fit", *args]) == 0
        ckpt = run / "runs" / "synthetic" / "gru_causal_v1" / "last.ckpt"
        assert main(["test", *args, "--ckpt_path", str(ckpt)]) == 0
        results.append(last_with(logged_metrics(run / "runs"), "test/minADE_5"))
    assert results[0] == results[1]
    assert "test/minFDE_5" in results[0]


@pytest.mark.slow
def test_killed_mid_epoch_run_resumes_to_the_uninterrupted_result(tmp_path):
    straight = tmp_path / "straight"
    run_cli(straight, "fit", "--config", CONFIG, "--config", _fragment(straight, RESUMABLE), *SMALL)
    straight_last = torch.load(straight / CKPTS / "last.ckpt", weights_only=True)
    assert straight_last["global_step"] == 24

    killed = tmp_path / "killed"
    marker = killed / "paused"
    fragment = _fragment(killed, RESUMABLE + PAUSE.format(step=14, marker=marker))
    proc = subprocess.Popen(
        command("fit", "--config", CONFIG, "--config", fragment, *SMALL),
        cwd=killed,
        env=env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 240
    while not marker.exists():
        assert proc.poll() is None, f"the run ended before pausing: {proc.stderr.read().decode()[-3000:]}"
        assert time.monotonic() < deadline, "the run did not reach step 14 in time"
        time.sleep(0.1)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert marker.read_text().split() == ["1", "5"]  # killed in epoch 1 after its 6th batch
    interrupted = torch.load(killed / CKPTS / "last.ckpt", weights_only=True)
    assert interrupted["global_step"] == 12  # mid-epoch: epoch 1, batch 4 of 8
    assert interrupted["loops"]["fit_loop"]["state_dict"]["combined_loader"] == [{"epoch": 1, "batches": 4}]
    assert not list((killed / CKPTS).glob("*.tmp"))

    run_cli(killed, "fit", "--config", CONFIG, "--config", _fragment(killed, RESUMABLE), *SMALL, "--ckpt_path", "last")
    resumed_last = torch.load(killed / CKPTS / "last.ckpt", weights_only=True)
    assert resumed_last["global_step"] == 24
    for key, value in straight_last["state_dict"].items():
        assert torch.equal(resumed_last["state_dict"][key], value), key
    straight_metrics = _test_metrics(tmp_path / "test_straight", straight / CKPTS / "last.ckpt")
    resumed_metrics = _test_metrics(tmp_path / "test_resumed", killed / CKPTS / "last.ckpt")
    assert resumed_metrics == straight_metrics


def test_truncated_checkpoint_is_reported_with_its_file_name(tmp_path):
    dm = SyntheticDataModule(num_train=16, num_val=8, num_test=8, batch_size=8)
    task = TrajectoryTask(ConstantVelocity(future_steps=12), eval_modes=[1])
    trainer = pl.Trainer(
        accelerator="cpu",
        devices=1,
        max_epochs=1,
        logger=False,
        enable_progress_bar=False,
        enable_checkpointing=False,
        plugins=[AtomicCheckpointIO()],
        default_root_dir=tmp_path,
    )
    trainer.fit(task, datamodule=dm)
    good = tmp_path / "good.ckpt"
    trainer.save_checkpoint(good)
    assert not list(tmp_path.glob(".good.ckpt.*.tmp"))
    data = good.read_bytes()
    assert torch.load(good, weights_only=True)["state_dict"].keys() == task.state_dict().keys()
    for cut in (0, 1, len(data) // 2, len(data) - 1):
        bad = tmp_path / f"cut{cut}.ckpt"
        bad.write_bytes(data[:cut])
        with pytest.raises(CorruptFileError, match=rf"{bad.name}.*{cut} bytes on disk"):
            trainer.test(task, datamodule=dm, ckpt_path=str(bad))


@pytest.mark.parametrize("workers", [0, 2])
def test_resumable_loader_continues_the_epoch_it_was_saved_in(workers):
    dm = SyntheticDataModule(num_train=37, num_val=8, num_test=8, batch_size=5, num_workers=workers)
    dm.setup("fit")

    def epoch_ids(loader, epoch):
        loader.sampler.set_epoch(epoch)
        return [b.sample_ids for b in loader]

    first = dm.train_dataloader()
    full = epoch_ids(first, 3)
    assert len(full) == 8 and sorted(i for b in full for i in b) == sorted(
        dm.datasets["train"][i].sample_id for i in range(37)
    )
    assert full != epoch_ids(first, 4)  # a new permutation every epoch...
    assert full == epoch_ids(dm.train_dataloader(), 3)  # ...the same one for the same (seed, epoch)
    it = iter(first)
    first.sampler.set_epoch(3)
    seen = [next(it).sample_ids for _ in range(3)]
    state = first.state_dict()
    assert state == {"epoch": 3, "batches": 3} and seen == full[:3]
    resumed = dm.train_dataloader()  # a fresh process: new loader, state from the checkpoint
    resumed.load_state_dict(state)
    assert [b.sample_ids for b in resumed] == full[3:]
    assert resumed.state_dict() == {"epoch": 3, "batches": 8}
    assert epoch_ids(resumed, 4) == epoch_ids(first, 4)  # later epochs are whole again
