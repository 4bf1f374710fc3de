"""scripts/remaining_budget.py: the core-hours a table still needs, from its finished runs' fit times."""

from __future__ import annotations

from pathlib import Path

import pytest

from causaltraj.experiment.record import RunRecord
from tests.module_from_file import load_script


def _script():
    return load_script("remaining_budget")


def _record(out: Path, config: str, value: str, seed: int, fit: float, weights_from: str | None = None) -> None:
    path = out / config / value / f"seed{seed}" / "result.json"
    path.parent.mkdir(parents=True)
    RunRecord(config, f"{config}.yaml", seed, fit_seconds=fit, weights_from=weights_from).save(path)


def test_counts_each_missing_run_at_its_configs_fit_time(tmp_path):
    _record(tmp_path, "a", "x", 0, 3600.0)
    _record(tmp_path, "a", "y", 0, 7200.0)
    _record(tmp_path, "b", "z", 0, 60.0)  # z: a has no run there yet, so a's mean (5400 s) counts
    _record(tmp_path, "a_causal", "x", 0, 5.0, weights_from="a/x/seed0")  # not a training run
    left = _script().remaining_hours(tmp_path, {"a": 2})
    # x: seed 1 (1 h); y: seed 1 (2 h); z: seeds 0 and 1 (2 × 1.5 h)
    assert left == {"a": (4, pytest.approx(6.0))}
    # only the values named: x alone
    assert _script().remaining_hours(tmp_path, {"a": 2}, ["x"]) == {"a": (1, pytest.approx(1.0))}
    # a run with nothing to fit (constant velocity, 0 s) is finished, not missing
    _record(tmp_path, "cv", "x", 0, 0.0)
    assert _script().remaining_hours(tmp_path, {"cv": 1}, ["x"]) == {"cv": (0, 0.0)}
    with pytest.raises(SystemExit, match="no finished run of 'a_causal'"):
        _script().remaining_hours(tmp_path, {"a_causal": 1})
