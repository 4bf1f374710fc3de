"""causaltraj domain-stats: driving statistics against closed forms, KS rows against scipy, the command
on the nuScenes fixture (boston-seaport vehicles drive 1.6 times faster than singapore-onenorth's)."""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import ks_2samp

from causaltraj.eval.domain_statistics import driving_statistics, ks_table, main

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "data"))
import nuscenes_fixture as fx


def test_straight_constant_speed_and_a_masked_gap():
    t = np.arange(6) * 0.5
    xy = np.stack([3.0 * t, np.zeros_like(t)], -1)[None]  # 3 m/s along x
    mask = np.ones((1, 6), bool)
    s = driving_statistics(xy, mask, dt=0.5)
    np.testing.assert_allclose(s["speed"], 3.0)
    np.testing.assert_allclose(s["acceleration"], 0.0, atol=1e-12)
    np.testing.assert_allclose(s["curvature"], 0.0, atol=1e-12)
    assert len(s["speed"]) == 5 and len(s["acceleration"]) == 4 and len(s["curvature"]) == 4
    mask[0, 3] = False  # removes the two displacements touching step 3
    s = driving_statistics(np.where(mask[..., None], xy, 1e6), mask, dt=0.5)
    assert len(s["speed"]) == 3 and len(s["acceleration"]) == 1
    np.testing.assert_allclose(s["speed"], 3.0)


def test_circle_curvature_and_accelerating_speed():
    r, theta = 20.0, 0.1  # step angle (rad) on a circle of radius 20 m
    a = np.arange(10) * theta
    xy = np.stack([r * np.sin(a), r * (1 - np.cos(a))], -1)[None]
    s = driving_statistics(xy, np.ones((1, 10), bool), dt=0.5)
    expected = theta / (2 * r * math.sin(theta / 2))  # heading change per chord length
    np.testing.assert_allclose(s["curvature"], expected, rtol=1e-9)
    assert abs(expected - 1 / r) < 1e-3
    t = np.arange(8) * 0.5
    xy = np.stack([0.5 * 2.0 * t**2, np.zeros_like(t)], -1)[None]  # 2 m/s² from rest
    s = driving_statistics(xy, np.ones((1, 8), bool), dt=0.5, min_speed=1.0)
    np.testing.assert_allclose(s["speed"], 2.0 * (t[1:] + t[:-1]) / 2, rtol=1e-9)  # mean speed of each step
    np.testing.assert_allclose(s["acceleration"], 2.0, rtol=1e-9)
    assert len(s["curvature"]) == 5  # the first displacement (0.5 m/s) is below min_speed: not "moving"
    with pytest.raises(ValueError, match="N x T x 2"):
        driving_statistics(xy[0], np.ones(8, bool), 0.5)


def test_ks_table_matches_scipy_for_every_pair():
    rng = np.random.default_rng(0)
    per = {
        name: {"speed": rng.normal(mu, 1, 200), "acceleration": rng.normal(0, 1, 150), "curvature": np.array([])}
        for name, mu in (("a", 0.0), ("b", 0.5), ("c", 3.0))
    }
    rows = ks_table(per)
    assert len(rows) == 3 * 3
    for r in rows:
        if r["statistic"] == "curvature":
            assert math.isnan(r["ks_statistic"]) and math.isnan(r["p_value"])
            continue
        ref = ks_2samp(per[r["domain_a"]][r["statistic"]], per[r["domain_b"]][r["statistic"]])
        assert r["ks_statistic"] == pytest.approx(ref.statistic) and r["p_value"] == pytest.approx(ref.pvalue)
    speed = {(r["domain_a"], r["domain_b"]): r["p_value"] for r in rows if r["statistic"] == "speed"}
    assert speed[("a", "c")] < 1e-10


def test_command_on_the_nuscenes_fixture(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    config = Path(__file__).resolve().parents[2] / "configs" / "nuscenes" / "gru.yaml"
    out = tmp_path / "stats"
    assert (
        main(["--config", str(config), "--split", "train", "--output", str(out), *fx.cli_overrides(tmp_path / "fx")])
        == 0
    )
    assert "| speed | singapore-onenorth | boston-seaport |" in capsys.readouterr().out
    rows = list(csv.DictReader((out / "domain_stats.csv").open()))
    assert [r["statistic"] for r in rows] == ["speed", "acceleration", "curvature", "neighbours"]
    speed = rows[0]
    assert (speed["domain_a"], speed["domain_b"]) == ("singapore-onenorth", "boston-seaport")
    assert float(speed["mean_b"]) > 1.3 * float(speed["mean_a"])  # the fixture's factor 1.6 (+ pedestrians)
    assert float(speed["p_value"]) < 0.01 and float(speed["ks_statistic"]) > 0.3
    assert (out / "domain_stats.md").read_text().startswith("| statistic |")
    assert not list(out.glob("*.tmp"))


def test_command_compares_splits_of_the_synthetic_benchmark(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    config = Path(__file__).resolve().parents[2] / "configs" / "synthetic" / "gru.yaml"
    assert (
        main(
            [
                "--config",
                str(config),
                "--split",
                "train",
                "test",
                "--group-by",
                "split",
                "--output",
                "out",
                "--",
                "--data.num_train",
                "96",
                "--data.num_val",
                "48",
                "--data.num_test",
                "96",
                "--data.test_split",
                "shifted",
            ]
        )
        == 0
    )
    rows = list(csv.DictReader((tmp_path / "out" / "domain_stats.csv").open()))
    assert [(r["domain_a"], r["domain_b"]) for r in rows] == [("train", "test")] * 4
    assert int(rows[0]["n_a"]) > 0 and int(rows[0]["n_b"]) > 0
    # one neighbour count per window: n is the split's size, the mean its mean count of real agents
    crowd = rows[3]
    assert crowd["statistic"] == "neighbours" and (int(crowd["n_a"]), int(crowd["n_b"])) == (96, 96)


def test_neighbour_counts_are_the_real_agents_of_each_window():
    from causaltraj.eval.domain_statistics import collect_from_loader
    from causaltraj.experiment.factory import build

    config = Path(__file__).resolve().parents[2] / "configs" / "synthetic" / "gru.yaml"
    dm = build([str(config)], ["--data.num_train", "32", "--data.num_val", "16", "--data.num_test", "40"]).datamodule
    dm.setup("test")
    expected = np.concatenate([[int(m.sum()) for m in b.neighbour_mask] for b in dm.test_dataloader()])
    found = collect_from_loader(dm.test_dataloader(), 0.5, pool=True)["all"]["neighbours"]
    np.testing.assert_array_equal(found, expected)
    assert len(found) == 40 and found.max() > 0
