"""``causaltraj curves``: best-within-k-epochs tables from logger files, against hand-computed values."""

from __future__ import annotations

from pathlib import Path

import pytest

from causaltraj.cli import TOOLS
from causaltraj.eval.learning_curves import best_within, collect, main, read_curve, recorded_monitor
from causaltraj.runs import WEIGHTS_FROM_FILE

METRIC = "val/minADE_20"


def _log(file: Path, rows: list[tuple[int, float | str]]) -> None:
    """A CSVLogger-like file: training rows without the metric, one validation row per epoch."""
    file.parent.mkdir(parents=True, exist_ok=True)
    lines = [f"epoch,step,train/loss,{METRIC}"]
    for epoch, value in rows:
        lines += [f"{epoch},{10 * epoch},1.0,", f"{epoch},{10 * epoch + 9},,{value}"]
    file.write_text("\n".join(lines) + "\n")


def _folder(tmp_path: Path) -> Path:
    out = tmp_path / "sweep"
    finished = out / "gru" / "eth" / "seed0"
    # a fit resumed once (version_1 continues the epochs), then the test's own version
    _log(finished / "logs" / "version_0" / "metrics.csv", [(0, 0.5), (1, 0.4), (2, 0.45), (3, 0.3), (4, 0.35)])
    _log(finished / "logs" / "version_1" / "metrics.csv", [(5, 0.32), (6, 0.25)])
    (finished / "logs" / "version_2").mkdir(parents=True)
    (finished / "logs" / "version_2" / "metrics.csv").write_text("epoch,step,test/minADE_20\n0,0,0.3\n")
    (finished / "result.json").write_text("{}")
    running = out / "gru" / "eth" / "seed1"
    _log(running / "logs" / "version_0" / "metrics.csv", [(0, 0.6), (1, 0.2), (2, 0.3)])
    return out


def test_a_resumed_curve_joins_its_versions(tmp_path: Path) -> None:
    values = read_curve(_folder(tmp_path) / "gru" / "eth" / "seed0", METRIC)
    assert values == {0: 0.5, 1: 0.4, 2: 0.45, 3: 0.3, 4: 0.35, 5: 0.32, 6: 0.25}


def test_best_within_k_epochs() -> None:
    values = {0: 0.5, 1: 0.4, 2: 0.45, 3: 0.3}
    assert best_within(values, 1, finished=False) == 0.5
    assert best_within(values, 3, finished=False) == 0.4
    assert best_within(values, 4, finished=False) == 0.3
    assert best_within(values, 5, finished=False) is None  # still training: not there yet
    assert best_within(values, 60, finished=True) == 0.3  # stopped early: its best stands


def test_the_table_averages_seeds_and_marks_unfinished_ones(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = _folder(tmp_path)
    assert [(c.seed, c.finished, c.epochs) for c in collect(out, METRIC)] == [("0", True, 7), ("1", False, 3)]
    assert main([str(out), "--at", "2", "3", "7", "--cap", "7"]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("| gru"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    # ≤2: mean(0.4, 0.2); ≤3: mean(0.4, 0.2); ≤7: seed 0 only (0.25), seed 1 has 3 epochs
    # best: mean(0.25, 0.2); last-10 gain: neither run has more than 10 epochs; at cap: seed 0 (7 epochs)
    assert cells == ["gru", "eth", "0 1*", "0.300", "0.300", "0.250 (1)", "0.225", "–", "1 of 2"]


def test_the_last_ten_epochs_gain(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    run = tmp_path / "sweep" / "d" / "univ" / "seed0"
    values = [1.0 - 0.01 * e for e in range(15)]  # still improving by 0.01 m per epoch at the cap
    _log(run / "logs" / "version_0" / "metrics.csv", list(enumerate(values)))
    (run / "result.json").write_text("{}")
    assert main([str(tmp_path / "sweep"), "--at", "15", "--cap", "15"]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("| d"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[-2:] == [f"{values[4] - values[14]:.3f}", "1 of 1"]


def test_a_nan_value_names_its_file_and_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    run = tmp_path / "sweep" / "gru" / "eth" / "seed0"
    _log(run / "curves" / "version_0.csv", [(0, 0.5), (1, "nan")])
    with pytest.raises(SystemExit):
        main([str(tmp_path / "sweep")])
    assert "version_0.csv, line 5" in capsys.readouterr().err


def test_an_empty_folder_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit):
        main([str(tmp_path)])
    assert "logged val/minADE_20" in capsys.readouterr().err
    assert TOOLS["curves"] == "causaltraj.eval.learning_curves:main"


def test_a_cell_that_is_not_a_number_names_its_file_and_line(tmp_path: Path) -> None:
    run = tmp_path / "sweep" / "gru" / "eth" / "seed0"
    _log(run / "curves" / "version_0.csv", [(0, 0.5), (1, "0.4x")])
    with pytest.raises(ValueError, match=r"version_0\.csv, line 5: val/minADE_20 = '0\.4x'"):
        read_curve(run, METRIC)


def test_runs_on_another_runs_weights_are_left_out_and_named(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = _folder(tmp_path)
    tde = out / "gru_causal" / "eth" / "seed0"
    _log(tde / "logs" / "version_0" / "metrics.csv", [(0, 0.25)])  # its α calibration's one validation
    (tde / "result.json").write_text('{"weights_from": "runs/gru/eth/seed0", "tde_alpha": 0.0}')
    assert [c.config for c in collect(out, METRIC)] == ["gru", "gru"]
    assert main([str(out), "--at", "2"]) == 0
    text = capsys.readouterr().out
    assert "| gru_causal" not in text and "Not shown: gru_causal (evaluated on another run's weights" in text
    (tde / "result.json").write_text("[1, 2")
    with pytest.raises(ValueError, match="result.json: not a run record"):
        collect(out, METRIC)
    (tde / "result.json").write_text("[1, 2]")  # JSON, but not an object
    with pytest.raises(ValueError, match="result.json: not a run record"):
        collect(out, METRIC)
    # still calibrating: no record yet, the sweep's marker says what it is
    (tde / "result.json").unlink()
    (tde / WEIGHTS_FROM_FILE).write_text("runs/gru/eth/seed0\n")
    assert [c.config for c in collect(out, METRIC)] == ["gru", "gru"]


def test_a_folder_of_reused_runs_only_says_so(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    tde = tmp_path / "sweep" / "gru_causal" / "eth" / "seed0"
    _log(tde / "logs" / "version_0" / "metrics.csv", [(0, 0.25)])
    (tde / WEIGHTS_FROM_FILE).write_text("runs/gru/eth/seed0\n")
    with pytest.raises(SystemExit):
        main([str(tmp_path / "sweep")])
    assert "only runs on other runs' weights: gru_causal" in capsys.readouterr().err


def test_the_default_metric_is_the_one_the_runs_stopped_early_on(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "sweep"
    run = out / "gru" / "all" / "seed0"
    run.mkdir(parents=True)
    (run / "logs" / "version_0").mkdir(parents=True)
    (run / "logs" / "version_0" / "metrics.csv").write_text("epoch,step,val/WSADE\n0,9,1.5\n1,19,1.25\n")
    assert recorded_monitor(out) is None  # still training: the ETH/UCY metric, which it did not log
    with pytest.raises(SystemExit):
        main([str(out)])
    assert "logged val/minADE_20" in capsys.readouterr().err
    (run / "result.json").write_text('{"val_monitor": "val/WSADE"}')
    assert recorded_monitor(out) == "val/WSADE"
    assert main([str(out), "--at", "1", "2", "--cap", "2"]) == 0
    assert "| gru | all | 0 | 1.500 | 1.250 | 1.250 |" in capsys.readouterr().out
    other = out / "cslstm" / "all" / "seed0"
    other.mkdir(parents=True)
    (other / "result.json").write_text('{"val_monitor": "val/minADE_20"}')
    with pytest.raises(ValueError, match="stopped early on different metrics.*val/minADE_20.*cslstm.*val/WSADE.*gru"):
        recorded_monitor(out)
    assert main([str(out), "--metric", "val/WSADE", "--at", "1"]) == 0  # named: no need to agree
