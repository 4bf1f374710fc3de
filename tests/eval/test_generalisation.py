"""``causaltraj eval generalisation`` on tiny data: the matrix against direct test runs."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.stats import ks_2samp

from causaltraj.cli import main
from causaltraj.data.synthetic_datamodule import SyntheticDataModule
from causaltraj.eval.domain_statistics import ks_table
from causaltraj.eval.generalisation import domain_behaviour
from causaltraj.metrics.functional import min_ade
from causaltraj.tasks.trajectory import TrajectoryTask
from tests.quick_fit import quick_fit_args

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "synthetic"
SIZES = {"num_train": 64, "num_val": 32, "num_test": 48, "batch_size": 16}
TINY = ["--", *quick_fit_args(**SIZES, train_batches=2, epochs=None)]


def _direct_min_ade(ckpt: Path, train: str, test_split: str) -> float:
    task = TrajectoryTask.load_from_checkpoint(str(ckpt), map_location="cpu").eval()
    dm = SyntheticDataModule(train_domain=train, test_split=test_split, **SIZES)
    dm.setup("test")
    with torch.no_grad():
        values = [
            min_ade((p := task.model(b)).trajectories, b.future, b.future_mask, p.probs, k=5)
            for b in dm.test_dataloader()
        ]
    return float(torch.cat(values).mean())


def test_generalisation_matrix_diagonal_is_the_in_domain_test(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "gen"
    args = [
        "eval",
        "generalisation",
        "--configs",
        str(CONFIGS / "gru.yaml"),
        "--max-epochs",
        "1",
        "--out",
        str(out),
        *TINY,
    ]
    assert main(args) == 0
    rows = list(csv.DictReader((out / "generalisation.csv").open()))
    assert [(r["model"], r["train_domain"], r["test_domain"]) for r in rows] == [
        ("gru", "source", "source"),
        ("gru", "source", "shifted"),
        ("gru", "shifted", "source"),
        ("gru", "shifted", "shifted"),
    ]
    cell = {(r["train_domain"], r["test_domain"]): float(r["minADE_5"]) for r in rows}
    for train in ("source", "shifted"):
        ckpt = out / f"gru_{train}" / "checkpoints" / "best.ckpt"
        other = "shifted" if train == "source" else "source"
        assert cell[(train, train)] == pytest.approx(_direct_min_ade(ckpt, train, "iid"), rel=1e-5)
        assert cell[(train, other)] == pytest.approx(_direct_min_ade(ckpt, train, "shifted"), rel=1e-5)
    md = (out / "generalisation.md").read_text()
    assert "| train source | " + f"{cell[('source', 'source')]:.3f} | {cell[('source', 'shifted')]:.3f} |" in md
    png = (out / "generalisation.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) < 200_000
    ks = list(csv.DictReader((out / "domain_ks.csv").open()))
    assert [(r["statistic"], r["domain_a"], r["domain_b"]) for r in ks] == [
        (s, "source", "shifted") for s in ("speed", "acceleration", "curvature")
    ]
    assert "Kolmogorov" in md and "| speed | source | shifted |" in md
    # resumable: a lost cell is tested again (on the finished training, resumed from last.ckpt), the
    # stored ones are not; the matrix is the same
    kept, lost = (
        out / "gru_shifted" / "results" / "test=shifted.json",
        out / "gru_shifted" / "results" / "test=source.json",
    )
    stamp = kept.stat().st_mtime_ns
    lost.unlink()
    assert main(args) == 0
    assert kept.stat().st_mtime_ns == stamp and lost.is_file()
    again = {
        (r["train_domain"], r["test_domain"]): float(r["minADE_5"])
        for r in csv.DictReader((out / "generalisation.csv").open())
    }
    assert again == cell


def test_ks_statistics_match_scipy_on_the_domains_tracks():
    per_domain = {}
    for domain in ("source", "shifted"):
        dm = SyntheticDataModule(train_domain=domain, test_split="iid", **SIZES)
        per_domain[domain] = domain_behaviour(dm, dt=0.5)
        # speeds computed here from the samples' positions (history then future), without the loader
        ds = dm.datasets["test"]
        tracks = np.stack(
            [np.concatenate([ds[i].target_history[:, :2].numpy(), ds[i].future.numpy()]) for i in range(len(ds))]
        )
        speeds = np.linalg.norm(np.diff(tracks, axis=1), axis=-1).ravel() / 0.5
        np.testing.assert_allclose(np.sort(per_domain[domain]["speed"]), np.sort(speeds), rtol=1e-5)
    rows = ks_table(per_domain)
    for r in rows:
        ref = ks_2samp(per_domain["source"][r["statistic"]], per_domain["shifted"][r["statistic"]])
        assert r["ks_statistic"] == pytest.approx(ref.statistic) and r["p_value"] == pytest.approx(ref.pvalue)
    # the shifted domain has lower speed limits: its speeds differ significantly
    speed = next(r for r in rows if r["statistic"] == "speed")
    assert speed["ks_statistic"] > 0.2 and speed["mean_b"] < speed["mean_a"]
