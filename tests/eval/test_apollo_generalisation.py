"""scripts/apollo_generalisation.py: a checkpoint's WSADE on its config's training files, in process."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
import torch

from causaltraj.experiment.factory import build
from causaltraj.experiment.record import RunRecord
from tests.data.apolloscape_fixture import EXPECTED, write_sequence

REPO = Path(__file__).resolve().parents[2]
CV = REPO / "configs" / "apolloscape" / "cv.yaml"


def _script():
    spec = importlib.util.spec_from_file_location(
        "apollo_generalisation", REPO / "scripts" / "apollo_generalisation.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_train_file_wsade_of_constant_velocity_equals_the_hand_computed_value(tmp_path: Path, capsys) -> None:
    root = tmp_path / "prediction_train"
    # val and test hold a pedestrian standing still (CV error 0); the training files the fixture
    # sequence, whose constant-velocity WSADE is known by hand
    for name in ("val.txt", "test.txt"):
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text("\n".join(f"{f} 7 3 1.000 2.000 38.0 0.5 0.5 1.5 0.0" for f in range(12)) + "\n")
    write_sequence(root / "a.txt")
    write_sequence(root / "b.txt", id_offset=100)
    # only windows with a whole future: the one window (frames 0-11) whose errors the fixture states
    split = [
        "--data.val_files",
        "[val.txt]",
        "--data.test_files",
        "[test.txt]",
        "--data.allow_truncated_future",
        "false",
    ]
    run = tmp_path / "runs" / "cv" / "all" / "seed0"
    (run / "checkpoints").mkdir(parents=True)
    ckpt = run / "checkpoints" / "best.ckpt"
    torch.save({"state_dict": build(CV, split).task.state_dict()}, ckpt)
    RunRecord("cv", str(CV), 0, val_score=0.5, folder=str(run)).save(run / "result.json")

    gen = _script()
    assert gen.train_files(root, {"val.txt", "test.txt"}, CV) == ["a.txt", "b.txt"]
    kept = tmp_path / "out" / "cv.all.seed0.json"
    value = gen.train_wsade(CV, ckpt, root, 1, kept, split)
    assert value == pytest.approx(EXPECTED["WSADE"], abs=1e-5)
    assert json.loads(kept.read_text())["files"] == ["a.txt", "b.txt"]
    ckpt.rename(ckpt.with_suffix(".moved"))  # a kept result is read, not evaluated again
    assert gen.train_wsade(CV, ckpt, root, 1, kept, split) == value
    ckpt.with_suffix(".moved").rename(ckpt)

    out = tmp_path / "out2"
    argv = [str(tmp_path / "runs"), str(root), "--configs", "cv", "--config-dir", str(CV.parent)]
    assert gen.main([*argv, "--stride", "1", "--out", str(out), "--", *split]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("| cv"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "1" and float(cells[2]) == pytest.approx(EXPECTED["WSADE"], abs=1e-3)
    assert float(cells[3]) == 0.5 and float(cells[4]) == pytest.approx(0.5 - EXPECTED["WSADE"], abs=1e-3)

    with pytest.raises(SystemExit, match="no training sequence file"):
        gen.train_files(root, {"val.txt", "test.txt", "a.txt", "b.txt"}, CV)
