"""``causaltraj eval ablation`` on tiny data: one row per variant, values against a direct evaluation."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch

from causaltraj.cli import main
from causaltraj.data.synthetic_datamodule import SyntheticDataModule
from causaltraj.metrics.functional import min_ade
from causaltraj.tasks.trajectory import TrajectoryTask
from tests.quick_fit import quick_fit_args

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "synthetic"
SIZES = {"num_train": 32, "num_val": 16, "num_test": 24, "batch_size": 8}
TINY = ["--", *quick_fit_args(**SIZES, train_batches=2, epochs=None)]


def test_ablation_rows_are_the_variants_and_match_their_checkpoints(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "abl"
    assert (
        main(
            [
                "eval",
                "ablation",
                "--config",
                str(CONFIGS / "causaltraj.yaml"),
                "--variants",
                "D",
                "E",
                "--splits",
                "iid",
                "shifted",
                "--max-epochs",
                "1",
                "--out",
                str(out),
                *TINY,
            ]
        )
        == 0
    )
    rows = list(csv.DictReader((out / "ablation.csv").open()))
    assert [(r["variant"], r["split"]) for r in rows] == [
        ("D", "iid"),
        ("D", "shifted"),
        ("E", "iid"),
        ("E", "shifted"),
    ]
    by = {(r["variant"], r["split"]): r for r in rows}
    for variant in ("D", "E"):
        task = TrajectoryTask.load_from_checkpoint(
            str(out / variant / "checkpoints" / "best.ckpt"), map_location="cpu"
        ).eval()
        assert task.model.variant == variant
        dm = SyntheticDataModule(with_bev=True, test_split="shifted", **SIZES)
        dm.setup("test")
        torch.manual_seed(0)  # the seed the command sets before each test run (E samples strata)
        with torch.no_grad():
            ade = torch.cat(
                [
                    min_ade((p := task.model(b)).trajectories, b.future, b.future_mask, p.probs, k=5)
                    for b in dm.test_dataloader()
                ]
            )
        assert float(by[(variant, "shifted")]["minADE_5"]) == pytest.approx(float(ade.mean()), rel=1e-5)
    # D drops the causal modules: fewer parameters than E
    assert int(by[("D", "iid")]["params"]) < int(by[("E", "iid")]["params"])
    md = (out / "ablation.md").read_text()
    assert "| variant | components | minADE_5 iid | minFDE_5 iid | minADE_5 shifted | minFDE_5 shifted | params |" in md
    d, e = float(by[("D", "iid")]["minADE_5"]), float(by[("E", "iid")]["minADE_5"])
    assert f"| D | {100 * (d / e - 1):+.1f} % |" in md and "| E | +0.0 % | +0.0 % |" in md
