"""scripts/paired_probe.py: a probe's runs paired by seed with the baseline runs they change."""

from __future__ import annotations

from pathlib import Path

import pytest

from causaltraj.experiment.record import RunRecord
from tests.module_from_file import load_script


def _script():
    return load_script("paired_probe")


def _run(
    folder: Path,
    axis: str,
    seed: int,
    val: float,
    ade: float,
    stages: str | None,
    lr: str = "0.002",
    config: str = "native",
) -> None:
    settings = {"configs": [], "overrides": {"model.optimizer.lr": lr}, "test_overrides": {}}
    if stages is not None:
        settings["overrides"]["model.model.stages"] = stages
    record = RunRecord(
        config,
        f"{config}.yaml",
        seed,
        axis=axis,
        metrics={"ADE": ade},
        val_score=val,
        epochs=30,
        best_epoch=22,
        settings=settings,
    )
    path = folder / config / (axis or "all") / f"seed{seed}" / "result.json"
    path.parent.mkdir(parents=True)
    record.save(path)


def test_pairs_by_seed_and_names_what_differs(tmp_path):
    base, probe = tmp_path / "table", tmp_path / "probe"
    # seed 2 only in the base: left out of the pairs
    for seed, val, ade in ((0, 1.30, 1.00), (1, 1.40, 1.10), (2, 1.50, 1.20)):
        _run(base, "", seed, val, ade, None)
    for seed, val, ade in ((0, 1.20, 1.05), (1, 1.25, 1.00)):
        _run(probe, "1", seed, val, ade, "1")
    text = _script().report(base, probe, "native", ["ADE"])
    assert "paired over seeds [0, 1]" in text
    assert "model.model.stages: <unset> vs '1'" in text
    assert "| 0 | 1.300 | 1.200 | 1.000 | 1.050 | 30 (22) | 30 (22) |" in text
    # val: −0.10 and −0.15 (mean −0.125, probe lower in 2 of 2); ADE: +0.05 and −0.10 (mean −0.025,
    # −2.4 % of the base mean 1.05)
    assert "| probe − base | val | 2 | -0.125 | 0.035 |" in text
    assert "| probe − base | ADE | 2 | -0.025 | 0.106 | -2.4 % | 1 / 2 | 1 |" in text


def test_pairs_a_probe_with_another_configs_runs(tmp_path):
    # an ablation variant against the model without the part it removes: base config "host"
    base, probe = tmp_path / "table", tmp_path / "ablation"
    for seed, ade in ((0, 1.00), (1, 1.10)):
        _run(base, "univ", seed, 1.3, ade, None, config="host")
        _run(base, "univ", seed, 1.3, ade - 0.5, None)  # the probe config's own base runs: not used
        _run(probe, "C", seed, 1.2, ade + 0.1, "1")
    text = _script().report(base, probe, "native", ["ADE"], base_axis="univ", base_config="host")
    assert f"Base: {base}/host (seeds [0, 1]); probe: {probe}/native" in text
    assert "Settings that differ (base vs probe): config: 'host' vs 'native'; " in text
    assert "| probe − base | ADE | 2 | +0.100 | 0.000 |" in text


def test_names_every_setting_a_probe_changed(tmp_path):
    base, probe = tmp_path / "table", tmp_path / "probe"
    for seed in (0, 1):
        _run(base, "", seed, 1.3, 1.0, None)
        _run(probe, "1", seed, 1.2, 1.0, "1", lr="0.004")  # a second change the axis does not name
    text = _script().report(base, probe, "native", ["ADE"])
    assert "model.model.stages: <unset> vs '1'" in text and "model.optimizer.lr: '0.002' vs '0.004'" in text


def test_refuses_what_it_cannot_pair(tmp_path):
    script = _script()
    base, probe = tmp_path / "table", tmp_path / "probe"
    _run(base, "0.1", 0, 1.3, 1.0, None)
    _run(base, "0.3", 0, 1.3, 1.0, None)
    _run(probe, "1", 3, 1.2, 1.0, "1")
    with pytest.raises(SystemExit, match=r"axis values \['0.1', '0.3'\]"):
        script.report(base, probe, "native", ["ADE"])
    with pytest.raises(SystemExit, match="no seed has a finished run in both"):
        script.report(base, probe, "native", ["ADE"], base_axis="0.1")
    with pytest.raises(SystemExit, match="no finished run"):
        script.report(base, probe, "native", ["ADE"], base_axis="0.5")
    with pytest.raises(SystemExit, match="no runs of 'natve'"):
        script.report(base, probe, "natve", ["ADE"])
    _run(probe, "1", 0, 1.2, 1.0, "1")
    with pytest.raises(
        SystemExit, match=r"test metric 'WSADE' is not in every paired run's record \(they hold \['ADE'\]\)"
    ):
        script.report(base, probe, "native", ["WSADE"], base_axis="0.1")
    # one paired seed: its row, and no paired statistics
    text = script.report(base, probe, "native", ["ADE"], base_axis="0.1")
    assert "| 0 | 1.300 | 1.200 |" in text and "one is not a comparison" in text and "probe − base" not in text
