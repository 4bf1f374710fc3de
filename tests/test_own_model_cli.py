"""The README's "Your model through the CLI": its predictor module and its ten-line YAML, run as written."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

from causaltraj.cli import main
from tests.quick_fit import quick_fit_args

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()
QUICK = quick_fit_args(64, 32, 32, train_batches=2, val_batches=1)


def _block(language: str, containing: str) -> str:
    blocks = re.findall(rf"```{language}\n(.*?)```", README, flags=re.S)
    return next(b for b in blocks if containing in b)


def test_readme_own_model_trains_through_the_cli(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "my_predictor.py").write_text(_block("python", "class TinyPredictor"))
    (tmp_path / "my_model.yaml").write_text(_block("yaml", "my_predictor.TinyPredictor"))
    assert len(_block("yaml", "my_predictor.TinyPredictor").strip().splitlines()) <= 12
    assert main(["fit", "--config", "my_model.yaml", *QUICK]) == 0
    run = tmp_path / "runs" / "mine" / "tiny" / "version_0"
    best = torch.load(run / "checkpoints" / "best.ckpt", weights_only=False)
    # the checkpoint the CLI added monitors the task's default, minADE at the model's 3 modes
    state = next(v for k, v in best["callbacks"].items() if k.startswith("ModelCheckpoint"))
    assert "val/minADE_3" in next(k for k in best["callbacks"] if k.startswith("ModelCheckpoint"))
    assert state["best_model_path"].endswith("best.ckpt")
    assert (run / "checkpoints" / "last.ckpt").is_file()
    assert main(["test", "--ckpt_path", "runs/mine/tiny/best.ckpt"]) == 0
    assert "test/minADE_3" in capsys.readouterr().out


def test_a_monitor_the_task_never_logs_fails_before_training(tmp_path, monkeypatch, capsys):
    """gru.yaml monitors val/minADE_5; with a 3-mode GRU that key is never logged: refused at once."""
    monkeypatch.chdir(tmp_path)
    config = Path(__file__).resolve().parents[1] / "configs" / "synthetic" / "gru.yaml"
    with pytest.warns(UserWarning, match=r"eval_modes \[5\] exceed the model's num_modes=3"):
        code = main(["fit", "--config", str(config), *QUICK, "--model.init_args.model.init_args.num_modes", "3"])
    assert code == 2
    err = capsys.readouterr().err
    assert "ModelCheckpoint(monitor='val/minADE_5'): this task never logs that key" in err
    assert "val/minADE_1" in err and "num_modes=3" in err
    assert not list(tmp_path.rglob("*.ckpt"))  # nothing was trained
