"""Run folders: every run writes into its own ``runs/<dataset>/<model>/<version>``, never into another
run's; ``best``/``last`` links; ``--run_name``; ``--ckpt_path last``; ``--trainer.default_root_dir``."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest
import torch
import yaml

from causaltraj import runs
from causaltraj.cli import main
from tests.quick_fit import quick_fit_args
from tests.reliability.cli_runs import command, env

CONFIG = str(Path(__file__).resolve().parents[1] / "configs" / "synthetic" / "gru.yaml")
QUICK = quick_fit_args(96, 48, 48, train_batches=2, val_batches=1)
BASE = Path("runs") / "synthetic" / "gru"
CRASH = """
import lightning.pytorch as pl

class CrashAtStep(pl.Callback):
    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        if trainer.global_step == 1:
            raise RuntimeError("crash for the test")
"""


def _snapshot(folder: Path) -> dict[str, tuple[bytes, int]]:
    """Every file under ``folder`` (links not followed): its bytes and modification time."""
    return {
        str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns)
        for p in folder.rglob("*")
        if p.is_file() and not p.is_symlink()
    }


def test_two_runs_of_one_config_keep_both_checkpoints(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["fit", "--config", CONFIG, *QUICK]) == 0
    first = _snapshot(tmp_path / BASE / "version_0")
    assert main(["fit", "--config", CONFIG, *QUICK, "--trainer.max_epochs", "2"]) == 0
    for version, epochs in (("version_0", 1), ("version_1", 2)):
        run = tmp_path / BASE / version
        assert {"config.yaml", "checkpoints/best.ckpt", "checkpoints/last.ckpt"} <= set(_snapshot(run))
        assert torch.load(run / "checkpoints" / "last.ckpt", weights_only=False)["epoch"] == epochs - 1
        assert list(run.glob("logs/version_0/metrics.csv"))
    assert _snapshot(tmp_path / BASE / "version_0") == first  # the second run left the first alone
    # the links point at the newest run
    for name in ("best", "last"):
        link = tmp_path / BASE / f"{name}.ckpt"
        assert link.is_symlink() and os.readlink(link) == f"version_1/checkpoints/{name}.ckpt"
    # nothing else was written: the run folders and the two links
    assert sorted(p.name for p in (tmp_path / BASE).iterdir()) == ["best.ckpt", "last.ckpt", "version_0", "version_1"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]


def test_a_typo_or_a_crash_does_not_touch_another_runs_files(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["fit", "--config", CONFIG, *QUICK]) == 0
    before = _snapshot(tmp_path / "runs")
    links = {n: os.readlink(tmp_path / BASE / f"{n}.ckpt") for n in ("best", "last")}
    # a typo in an option: rejected before anything is created (abbreviations are off, too)
    for typo in ("--trainer.max_epoch", "--trainer.max_epochz"):
        with pytest.raises(SystemExit) as info:
            main(["fit", "--config", CONFIG, *QUICK, typo, "1"])
        assert info.value.code == 2
        err = capsys.readouterr().err
        assert err.startswith("error:") and typo in err and len(err.splitlines()) <= 4  # message first, short
    assert sorted(p.name for p in (tmp_path / BASE).iterdir()) == ["best.ckpt", "last.ckpt", "version_0"]
    # a run that crashes in training keeps its config in its own folder and leaves the links alone
    (tmp_path / "crash_cb.py").write_text(CRASH)
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(RuntimeError, match="crash for the test"):
        main(["fit", "--config", CONFIG, *QUICK, "--trainer.callbacks+=crash_cb.CrashAtStep"])
    assert (tmp_path / BASE / "version_1" / "config.yaml").is_file()
    assert not (tmp_path / BASE / "version_1" / "checkpoints").exists()
    after = _snapshot(tmp_path / "runs")
    assert {k: v for k, v in after.items() if not k.startswith("synthetic/gru/version_1/")} == before
    assert {n: os.readlink(tmp_path / BASE / f"{n}.ckpt") for n in ("best", "last")} == links


def test_default_root_dir_moves_everything(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["fit", "--config", CONFIG, *QUICK, "--trainer.default_root_dir", "elsewhere/gru"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["elsewhere"]
    run = tmp_path / "elsewhere" / "gru" / "version_0"
    files = set(_snapshot(run))
    assert {"config.yaml", "checkpoints/best.ckpt", "checkpoints/last.ckpt", "logs/version_0/metrics.csv"} <= files
    assert (tmp_path / "elsewhere" / "gru" / "best.ckpt").resolve() == (run / "checkpoints" / "best.ckpt").resolve()


def test_run_name_and_resuming_the_last_run(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["fit", "--config", CONFIG, *QUICK, "--run_name", "first"]) == 0
    # a name already taken is refused, its files untouched
    before = _snapshot(tmp_path / BASE / "first")
    assert main(["fit", "--config", CONFIG, *QUICK, "--run_name", "first"]) == 2
    assert "already exists" in capsys.readouterr().err
    assert _snapshot(tmp_path / BASE / "first") == before
    # --ckpt_path last continues the run whose last.ckpt is newest, in its own folder
    assert main(["fit", "--config", CONFIG, *QUICK, "--trainer.max_epochs", "2", "--ckpt_path", "last"]) == 0
    assert sorted(p.name for p in (tmp_path / BASE).iterdir()) == ["best.ckpt", "first", "last.ckpt"]
    last = torch.load(tmp_path / BASE / "first" / "checkpoints" / "last.ckpt", weights_only=False)
    assert last["epoch"] == 1
    assert sorted(p.name for p in (tmp_path / BASE / "first" / "logs").iterdir()) == ["version_0", "version_1"]
    # ... or the run named by --run_name
    assert main(["fit", "--config", CONFIG, *QUICK]) == 0  # version_0: now the newest
    assert (
        main(
            [
                "fit",
                "--config",
                CONFIG,
                *QUICK,
                "--trainer.max_epochs",
                "3",
                "--ckpt_path",
                "last",
                "--run_name",
                "first",
            ]
        )
        == 0
    )
    assert torch.load(tmp_path / BASE / "first" / "checkpoints" / "last.ckpt", weights_only=False)["epoch"] == 2
    assert torch.load(tmp_path / BASE / "version_0" / "checkpoints" / "last.ckpt", weights_only=False)["epoch"] == 0
    # nothing to resume: a short error
    assert main(["fit", "--config", CONFIG, *QUICK, "--trainer.default_root_dir", "empty", "--ckpt_path", "last"]) == 2
    assert "no run under empty has a checkpoints/last.ckpt to resume" in capsys.readouterr().err
    # test --ckpt_path best: the newest best.ckpt of the config
    assert main(["test", "--config", CONFIG, *QUICK, "--ckpt_path", "best"]) == 0
    tested = yaml.safe_load((tmp_path / BASE / "version_1" / "config.yaml").read_text())
    assert tested["ckpt_path"].endswith("first/checkpoints/best.ckpt")


def test_bad_run_names_are_refused(tmp_path):
    for bad in ("../x", "a/b", ".hidden", ""):
        with pytest.raises(runs.RunDirectoryError):
            runs.claim_run_dir(tmp_path, bad)


def test_two_fits_of_one_config_started_together_keep_both_checkpoints(tmp_path):
    """Two processes at the same moment: atomic mkdir gives each its own version folder."""
    procs = [
        subprocess.Popen(
            command("fit", "--config", CONFIG, *QUICK),
            cwd=tmp_path,
            env=env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for _ in range(2)
    ]
    for proc in procs:
        out, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, out[-3000:]
        # no advertising tip, no deprecation noise from Lightning's own use of torch's pytree API
        assert "Tip" not in out and "litlogger" not in out and "LeafSpec" not in out, out[-3000:]
    for version in ("version_0", "version_1"):
        run = tmp_path / BASE / version
        for name in ("config.yaml", "checkpoints/best.ckpt", "checkpoints/last.ckpt", "logs/version_0/metrics.csv"):
            assert (run / name).is_file(), (version, name)
        assert torch.load(run / "checkpoints" / "best.ckpt", weights_only=False)["epoch"] == 0
    assert os.readlink(tmp_path / BASE / "best.ckpt") in {f"version_{i}/checkpoints/best.ckpt" for i in (0, 1)}
    assert not list((tmp_path / BASE).glob(".*tmp"))
