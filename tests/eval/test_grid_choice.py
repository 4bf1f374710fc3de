"""The validation-only choice of a sweep axis (learning rate) and its grid-extension rule."""

from __future__ import annotations

from pathlib import Path

import pytest

from causaltraj.eval.grid_choice import choose, main
from causaltraj.experiment.record import RunRecord


def _write(out: Path, config: str, value: str, seed: int, val: float | None, test: float) -> None:
    folder = out / config / value / f"seed{seed}"
    folder.mkdir(parents=True)
    RunRecord(
        name=config,
        config=f"configs/ethucy/{config}.yaml",
        seed=seed,
        axis=value,
        metrics={"minADE_20": test},
        val_score=val,
        folder=str(folder),
    ).save(folder / "result.json")


def test_choice_is_lowest_mean_validation_score_and_ignores_test(tmp_path: Path, capsys) -> None:
    # the test metric points the other way: the choice must not look at it
    for value, vals, test in [("0.001", [0.30, 0.34], 0.1), ("0.002", [0.31, 0.31], 0.9), ("0.004", [0.5], 0.05)]:
        for seed, v in enumerate(vals):
            _write(tmp_path, "gru", value, seed, v, test)
    _write(tmp_path, "cslstm", "0.002", 0, 0.01, 0.0)  # another config never enters gru's choice
    main([str(tmp_path), "gru"])
    assert capsys.readouterr().out.split() == ["0.002", "-"]  # mean 0.31 < 0.32 (0.001) < 0.5


@pytest.mark.parametrize(
    ("scores", "expected"),
    [
        ({"0.001": 0.2, "0.002": 0.3, "0.004": 0.4}, ("0.001", "0.0005")),  # lowest end won: halve it
        ({"0.001": 0.4, "0.002": 0.3, "0.004": 0.2}, ("0.004", "0.008")),  # highest end won: double it
        ({"0.0005": 0.2, "0.001": 0.3}, ("0.0005", "0.00025")),
    ],
)
def test_edge_of_grid_proposes_the_next_value(tmp_path: Path, scores: dict[str, float], expected) -> None:
    for value, v in scores.items():
        _write(tmp_path, "gru", value, 0, v, 1.0)
    records = [RunRecord.load(p) for p in sorted(tmp_path.glob("gru/*/seed*/result.json"))]
    choice = choose(records, "gru")
    assert (choice.value, choice.next_value) == expected
    assert list(choice.scores) == sorted(scores, key=float)


def test_bounds_stop_the_extension(tmp_path: Path) -> None:
    for value, v in {"0.008": 0.3, "0.016": 0.2}.items():
        _write(tmp_path, "gru", value, 0, v, 1.0)
    records = [RunRecord.load(p) for p in sorted(tmp_path.glob("gru/*/seed*/result.json"))]
    assert choose(records, "gru").next_value is None  # 0.032 > the default bound 0.016
    assert choose(records, "gru", high=0.05).next_value == "0.032"


def test_a_run_without_validation_score_is_an_error_naming_it(tmp_path: Path) -> None:
    _write(tmp_path, "gru", "0.001", 0, 0.2, 1.0)
    _write(tmp_path, "gru", "0.002", 1, None, 1.0)
    with pytest.raises(SystemExit):
        main([str(tmp_path), "gru"])
    records = [RunRecord.load(p) for p in sorted(tmp_path.glob("gru/*/seed*/result.json"))]
    with pytest.raises(ValueError, match=r"0\.002.*seed 1.*no finite val_score"):
        choose(records, "gru")
    with pytest.raises(ValueError, match="no finished run of config 'native'"):
        choose(records, "native")


def test_final_refuses_an_unfinished_search(tmp_path: Path, capsys) -> None:
    _write(tmp_path, "gru", "0.001", 0, 0.3, 1.0)
    _write(tmp_path, "gru", "0.002", 0, 0.2, 1.0)
    with pytest.raises(SystemExit):  # 0.004 of the grid has not run
        main([str(tmp_path), "gru", "--final", "0.001,0.002,0.004"])
    assert "still to run: lr 0.004" in capsys.readouterr().err
    _write(tmp_path, "gru", "0.004", 0, 0.1, 1.0)
    with pytest.raises(SystemExit):  # its end won: 0.008 is due
        main([str(tmp_path), "gru", "--final", "0.001,0.002,0.004"])
    assert "still to run: lr 0.008" in capsys.readouterr().err
    _write(tmp_path, "gru", "0.008", 0, 0.15, 1.0)
    main([str(tmp_path), "gru", "--final", "0.001,0.002,0.004"])
    assert capsys.readouterr().out.split() == ["0.004", "-"]
