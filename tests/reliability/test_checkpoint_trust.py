"""Checkpoints never run code and never pass damaged: a booby-trapped checkpoint (a pickle payload
that would create a marker file) is refused through every path that reads a checkpoint, naming the
file and without advising ``weights_only=False``; flipped bytes in a weight fail the load, naming
the file; checkpoints written by the project carry a SHA-256 sidecar, removed with them."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from causaltraj.cli import main
from causaltraj.io import (
    HASH_SUFFIX,
    AtomicCheckpointIO,
    CorruptFileError,
    UnsafeCheckpointError,
    load_checkpoint,
    verify_checkpoint,
)
from tests.quick_fit import quick_fit_args
from tests.reliability.cli_runs import CONFIGS

GRU = str(CONFIGS / "gru.yaml")
SMALL = ["--data.num_train", "32", "--data.num_val", "24", "--data.num_test", "24"]
QUICK = quick_fit_args(32, 24, 24, val_batches=1)


class _Trap:
    """Unpickling this calls ``exec``, which writes ``marker``: what a malicious checkpoint does."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('code ran')",))


def _gru_state() -> dict[str, torch.Tensor]:
    from causaltraj.experiment import build

    return build(GRU, SMALL, seed=0).task.state_dict()


@pytest.fixture(scope="module")
def gru_state() -> dict[str, torch.Tensor]:
    return _gru_state()


def _trapped(path: Path, marker: Path, state: dict[str, torch.Tensor]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"state_dict": state, "epoch": 0, "global_step": 0, "trap": _Trap(marker)}, path)
    return path


def _refused(err: pytest.ExceptionInfo, name: str) -> None:
    message = str(err.value)
    assert name in message and "exec" in message, message
    assert "weights_only=False" not in message and "weights_only` set to `False" not in message
    assert err.value.__cause__ is None and err.value.__suppress_context__  # torch's advice not chained


def test_the_trap_runs_when_unpickled_without_weights_only(tmp_path, gru_state):
    # control: the payload is live, so "the marker is absent" below means the loader refused it
    marker = tmp_path / "marker"
    torch.load(_trapped(tmp_path / "t.ckpt", marker, gru_state), weights_only=False)
    assert marker.read_text() == "code ran"


def test_trapped_checkpoint_is_refused_by_every_loader(tmp_path, gru_state):
    from causaltraj.eval.sweep import torch_load_epoch
    from causaltraj.io import load_task_weights
    from causaltraj.tasks.trajectory import TrajectoryTask
    from causaltraj.viz import render

    marker = tmp_path / "marker"
    trap = _trapped(tmp_path / "trapped.ckpt", marker, gru_state)
    task = TrajectoryTask.__new__(TrajectoryTask)  # only its load methods run before the refusal
    torch.nn.Module.__init__(task)
    loaders = {
        "Lightning's load (AtomicCheckpointIO, --ckpt_path last)": lambda: AtomicCheckpointIO().load_checkpoint(trap),
        "init_weights": lambda: TrajectoryTask._load_weights(task, str(trap)),
        "export --ckpt": lambda: load_task_weights(task, trap),
        "sweep best epoch": lambda: torch_load_epoch(str(trap)),
        "viz --ckpt": lambda: render(GRU, str(trap), tmp_path / "png", num=1, overrides=SMALL),
    }
    for name, load in loaders.items():
        with pytest.raises(UnsafeCheckpointError) as err:
            load()
        _refused(err, "trapped.ckpt")
        assert not marker.exists(), f"{name}: the checkpoint's code ran"


def test_trapped_checkpoint_is_refused_through_the_cli(tmp_path, monkeypatch, gru_state):
    monkeypatch.chdir(tmp_path)
    marker = tmp_path / "marker"
    trap = _trapped(tmp_path / "trapped.ckpt", marker, gru_state)
    runs = {
        "test --ckpt_path FILE": ["test", "--config", GRU, "--ckpt_path", str(trap), *QUICK],
        "fit --model.init_args.init_weights FILE": [
            "fit",
            "--config",
            GRU,
            f"--model.init_args.init_weights={trap}",
            *QUICK,
        ],
        "export --ckpt FILE": [
            "export",
            "--config",
            GRU,
            "--ckpt",
            str(trap),
            "--format",
            "torchscript",
            "--out",
            str(tmp_path / "m.pt"),
            "--repeats",
            "0",
            "--",
            *SMALL,
        ],
        "viz --ckpt FILE": [
            "viz",
            "--config",
            GRU,
            "--ckpt",
            str(trap),
            "--out",
            str(tmp_path / "png"),
            "--num",
            "1",
            "--",
            *SMALL,
        ],
    }
    for name, argv in runs.items():
        with pytest.raises(UnsafeCheckpointError) as err:
            main(argv)
        _refused(err, "trapped.ckpt")
        assert not marker.exists(), f"{name}: the checkpoint's code ran"
    # a resume: the run folder's last.ckpt replaced by a trapped one (Lightning resolves "last")
    # (run folders: "last" resolves to the newest run's checkpoints/last.ckpt)
    _trapped(tmp_path / "runs" / "synthetic" / "gru" / "version_0" / "checkpoints" / "last.ckpt", marker, gru_state)
    with pytest.raises(UnsafeCheckpointError) as err:
        main(["fit", "--config", GRU, "--ckpt_path", "last", *QUICK])
    _refused(err, "version_0/checkpoints/last.ckpt")
    assert not marker.exists(), "fit --ckpt_path last: the checkpoint's code ran"


def _flip_inside_weight(path: Path, nbytes: int = 16) -> None:
    """Flip ``nbytes`` bytes in the middle of the largest tensor record of a torch.save archive."""
    import struct
    import zipfile

    with zipfile.ZipFile(path) as archive:
        info = max((i for i in archive.infolist() if "/data/" in i.filename), key=lambda i: i.file_size)
    raw = bytearray(path.read_bytes())
    name_len, extra_len = struct.unpack("<HH", raw[info.header_offset + 26 : info.header_offset + 30])
    start = info.header_offset + 30 + name_len + extra_len + info.file_size // 2
    for k in range(nbytes):
        raw[start + k] ^= 0xFF
    path.write_bytes(bytes(raw))


def test_project_checkpoints_carry_a_sha256_sidecar_and_flipped_weights_fail(tmp_path):
    io = AtomicCheckpointIO()
    ckpt = tmp_path / "best.ckpt"
    io.save_checkpoint({"state_dict": {"w": torch.arange(4096.0)}, "epoch": 3}, ckpt)
    sidecar = Path(str(ckpt) + HASH_SUFFIX)
    import hashlib

    assert sidecar.read_text() == f"{hashlib.sha256(ckpt.read_bytes()).hexdigest()}  best.ckpt\n"  # sha256sum -c
    assert io.load_checkpoint(ckpt)["epoch"] == 3
    _flip_inside_weight(ckpt)
    with pytest.raises(CorruptFileError, match=r"best.ckpt: damaged checkpoint: its SHA-256 .* restore it"):
        io.load_checkpoint(ckpt)
    # without the sidecar (copied alone, or written by plain Lightning) the zip CRC-32s still catch it
    sidecar.unlink()
    with pytest.raises(CorruptFileError, match=r"best.ckpt: damaged checkpoint: entry .* CRC-32"):
        load_checkpoint(ckpt)
    io.remove_checkpoint(ckpt)
    assert not ckpt.exists()


def test_removing_a_checkpoint_removes_its_sidecar_and_a_crash_never_leaves_a_stale_one(tmp_path, monkeypatch):
    io = AtomicCheckpointIO()
    ckpt = tmp_path / "epoch=1.ckpt"
    io.save_checkpoint({"state_dict": {"w": torch.ones(3)}}, ckpt)
    io.remove_checkpoint(ckpt)
    assert list(tmp_path.iterdir()) == []
    io.save_checkpoint({"state_dict": {"w": torch.ones(3)}}, ckpt)
    import causaltraj.io as cio

    def crash(path, data=None):
        raise KeyboardInterrupt  # killed between the checkpoint and its sidecar

    monkeypatch.setattr(cio, "write_hash_sidecar", crash)
    with pytest.raises(KeyboardInterrupt):
        io.save_checkpoint({"state_dict": {"w": torch.zeros(3)}}, ckpt)
    monkeypatch.undo()
    assert not Path(str(ckpt) + HASH_SUFFIX).exists()  # no old hash beside the new file
    assert torch.equal(io.load_checkpoint(ckpt)["state_dict"]["w"], torch.zeros(3))  # CRC-verified


def test_a_flipped_weight_in_a_cli_checkpoint_stops_test_and_resume(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["fit", "--config", GRU, *QUICK]) == 0
    folder = tmp_path / "runs" / "synthetic" / "gru" / "version_0" / "checkpoints"  # the first run's folder
    assert (folder / ("best.ckpt" + HASH_SUFFIX)).is_file() and (folder / ("last.ckpt" + HASH_SUFFIX)).is_file()
    verify_checkpoint(folder / "best.ckpt")
    for name in ("best.ckpt", "last.ckpt"):
        _flip_inside_weight(folder / name)
    with pytest.raises(CorruptFileError, match="best.ckpt: damaged checkpoint"):
        main(["test", "--config", GRU, "--ckpt_path", str(folder / "best.ckpt"), *QUICK])
    with pytest.raises(CorruptFileError, match="last.ckpt: damaged checkpoint"):
        main(["fit", "--config", GRU, "--ckpt_path", "last", *QUICK])
