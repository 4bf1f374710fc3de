"""scripts/apollo_generalisation.py: a checkpoint's WSADE on its config's training files, in process."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from causaltraj.data.apolloscape import MAX_SPEED, ApolloScapeDataset, read_sequence_file
from causaltraj.data.batch import collate_samples
from causaltraj.experiment.factory import build
from causaltraj.experiment.record import RunRecord
from tests.data.apolloscape_fixture import EXPECTED, write_sequence
from tests.module_from_file import load_script

REPO = Path(__file__).resolve().parents[2]
CONFIGS = REPO / "configs" / "apolloscape"
# only windows with a whole future: the one window (frames 0-11) of each file, whose constant-velocity
# errors the fixture states
SPLIT = ["--data.val_files", "[val.txt]", "--data.test_files", "[test.txt]", "--data.allow_truncated_future", "false"]


def _script():
    return load_script("apollo_generalisation")


def _root(tmp_path: Path) -> Path:
    """val.txt / test.txt: a pedestrian standing still (every error 0); a.txt, b.txt (the training
    files): the fixture sequence."""
    root = tmp_path / "prediction_train"
    root.mkdir()
    for name in ("val.txt", "test.txt"):
        (root / name).write_text("\n".join(f"{f} 7 3 1.000 2.000 38.0 0.5 0.5 1.5 0.0" for f in range(12)) + "\n")
    write_sequence(root / "a.txt")
    write_sequence(root / "b.txt", id_offset=100)
    return root


def _run(tmp_path: Path, name: str, state: dict, hparams: dict | None = None) -> Path:
    run = tmp_path / "runs" / name / "all" / "seed0"
    (run / "checkpoints").mkdir(parents=True)
    ckpt = run / "checkpoints" / "best.ckpt"
    torch.save({"state_dict": state, **({"hyper_parameters": hparams} if hparams else {})}, ckpt)
    RunRecord(name, str(CONFIGS / f"{name}.yaml"), 0, val_score=0.5, folder=str(run)).save(run / "result.json")
    return ckpt


def test_train_file_wsade_of_constant_velocity_equals_the_hand_computed_value(tmp_path: Path, capsys) -> None:
    root, gen, cv = _root(tmp_path), _script(), CONFIGS / "cv.yaml"
    _run(tmp_path, "cv", build(cv, SPLIT).task.state_dict())
    assert gen.train_files(root, {"val.txt", "test.txt"}, cv) == ["a.txt", "b.txt"]
    argv = [str(tmp_path / "runs"), str(root), "--configs", "cv", "--config-dir", str(CONFIGS)]
    assert gen.main([*argv, "--stride", "1", "--out", str(tmp_path / "out"), "--", *SPLIT]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("| cv"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "1" and float(cells[2]) == pytest.approx(EXPECTED["WSADE"], abs=1e-3)
    assert float(cells[3]) == 0.5 and float(cells[4]) == pytest.approx(0.5 - EXPECTED["WSADE"], abs=1e-3)
    kept = json.loads((tmp_path / "out" / "cv.all.seed0.json").read_text())
    assert kept["files"] == ["a.txt", "b.txt"] and kept["train_WSADE"] == pytest.approx(EXPECTED["WSADE"], abs=1e-5)
    with pytest.raises(SystemExit, match="no training sequence file"):
        gen.train_files(root, {"val.txt", "test.txt", "a.txt", "b.txt"}, cv)


def test_a_trained_checkpoint_is_evaluated_with_its_weights_and_settings(tmp_path: Path) -> None:
    root, gen, gru = _root(tmp_path), _script(), CONFIGS / "gru.yaml"
    task = build(gru, SPLIT).task
    torch.manual_seed(1)
    with torch.no_grad():
        for p in task.parameters():
            p.normal_(0.0, 0.3)
    ckpt = _run(tmp_path, "gru", task.state_dict(), dict(task.hparams))

    def direct_wsade(model_task) -> float:  # the training files' windows, without the CLI or a trainer
        seqs = [read_sequence_file(root / n, MAX_SPEED["apolloscape"]) for n in ("a.txt", "b.txt")]
        ds = ApolloScapeDataset(seqs, 6, 6, 1, allow_truncated_future=False, max_neighbours=16)
        batch = collate_samples([ds[i] for i in range(len(ds))], require_future=True)
        model_task.eval()
        model_task.test_metrics.reset()
        with torch.no_grad():
            model_task.test_metrics.update(**model_task._metric_inputs(model_task(batch), batch))
        return float(model_task.test_metrics.compute()["test/WSADE"])

    kept = tmp_path / "out" / "gru.all.seed0.json"
    value = gen.train_wsade(gru, ckpt, root, 1, kept, SPLIT)
    assert value == pytest.approx(direct_wsade(task), abs=1e-5)
    assert abs(value - direct_wsade(build(gru, SPLIT).task)) > 1e-3  # not a freshly initialised model
    # a kept result is read while the checkpoint, stride and overrides are the same, not otherwise
    kept.write_text(json.dumps({**json.loads(kept.read_text()), "train_WSADE": 123.0}))
    assert gen.train_wsade(gru, ckpt, root, 1, kept, SPLIT) == 123.0
    assert gen.train_wsade(gru, ckpt, root, 2, kept, SPLIT) != 123.0
    kept.write_text('{"train_WSADE": ')
    with pytest.raises(SystemExit, match=r"gru\.all\.seed0\.json: not a kept evaluation"):
        gen.train_wsade(gru, ckpt, root, 1, kept, SPLIT)
    # a model setting that changes no weight shape still has to be the checkpoint's
    other = tmp_path / "out" / "other.json"
    with pytest.raises(SystemExit, match=r"model\.init_args\.input_scale: 0\.1 vs 0\.2"):
        gen.train_wsade(gru, ckpt, root, 1, other, [*SPLIT, "--model.init_args.model.init_args.input_scale", "0.2"])
    with pytest.raises(SystemExit, match="--stride"):
        gen.train_wsade(gru, ckpt, root, 1, other, [*SPLIT, "--data.window_stride", "3"])
