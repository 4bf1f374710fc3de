"""scripts/sensitivity_summary.py: means and paired differences over several sensitivity outputs."""

from __future__ import annotations

import statistics
from pathlib import Path

import pytest

from causaltraj.eval.sweep import sign_test_p
from causaltraj.eval.tables import write_csv
from tests.module_from_file import load_script

FIELDS = ["model", "group", "best_mode", "all_modes", "expected", "ade_factual", "ade_change"]


def _write(folder: Path, values: dict[str, tuple[float, float]]) -> None:
    """One run's sensitivity.csv: per model, (all_modes, ade_change) of the 'neighbours' group."""
    folder.mkdir(parents=True)
    rows = [[m, "neighbours", 0.0, a, 0.0, 1.0, c] for m, (a, c) in values.items()]
    write_csv(folder / "sensitivity.csv", FIELDS, rows)


def test_means_and_paired_differences_match_a_direct_computation(tmp_path: Path) -> None:
    runs = {
        "eth_seed1": {"d": (0.30, -0.05), "e": (0.50, -0.20)},
        "univ_seed1": {"d": (0.10, 0.02), "e": (0.05, 0.01)},
        "univ_seed2": {"d": (0.20, 0.00), "e": (0.40, -0.10)},
    }
    for name, values in runs.items():
        _write(tmp_path / name, values)
    script = load_script("sensitivity_summary")
    text = script.summary(script.read_runs(tmp_path), [("d", "e")])
    d_all = [v["d"][0] for v in runs.values()]
    assert f"| d | neighbours | 3 | {statistics.mean(d_all):.3f} ± {statistics.stdev(d_all):.3f} |" in text
    diffs = [v["e"][1] - v["d"][1] for v in runs.values()]  # ade_change: e − d
    above = sum(x > 0 for x in diffs)
    row = (
        f"| e − d | neighbours | ade_change | 3 | {statistics.mean(diffs):+.3f} ± {statistics.stdev(diffs):.3f} "
        f"| {above} / 3 | {sign_test_p(above, 3):.3g} |"
    )
    assert row in text


def test_a_folder_without_outputs_or_with_missing_columns_is_named(tmp_path: Path) -> None:
    script = load_script("sensitivity_summary")
    with pytest.raises(SystemExit, match="no \\*/sensitivity.csv"):
        script.read_runs(tmp_path)
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "sensitivity.csv").write_text("model,group,all_modes\nd,history,0.1\n")
    with pytest.raises(SystemExit, match="x/sensitivity.csv: missing columns \\['ade_change'\\]"):
        script.read_runs(tmp_path)
