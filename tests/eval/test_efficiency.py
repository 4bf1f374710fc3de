"""``causaltraj eval efficiency``: several configs measured in one process, one table."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from causaltraj.baselines import GRUPredictor
from causaltraj.cli import main

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "synthetic"


def test_efficiency_table_counts_parameters_and_ratios(tmp_path):
    broken = tmp_path / "broken.yaml"
    broken.write_text((CONFIGS / "gru.yaml").read_text().replace("hidden_dim: 64", "hidden_dim: -3"))
    out = tmp_path / "eff"
    assert (
        main(
            [
                "eval",
                "efficiency",
                "--configs",
                str(CONFIGS / "gru.yaml"),
                str(CONFIGS / "gru_causal_v1.yaml"),  # its diffusion backdoor adds parameters
                str(broken),
                "--batch-size",
                "8",
                "--repeats",
                "3",
                "--out",
                str(out),
                "--",
                "--data.num_val",
                "16",
            ]
        )
        == 0
    )
    rows = list(csv.DictReader((out / "efficiency.csv").open()))
    assert [r["model"] for r in rows] == ["gru", "gru_causal_v1", "broken"]
    gru, wrapped, bad = rows
    host = GRUPredictor(future_steps=12, num_modes=6, hidden_dim=64, agent_features=6, map_features=8, use_map=True)
    assert int(float(gru["params"])) == sum(p.numel() for p in host.parameters())
    assert float(wrapped["params_total"]) > float(gru["params_total"]) and bad["error"] and not bad["params"]
    md = (out / "efficiency.md").read_text()
    ratio = float(wrapped["latency_ms"]) / float(gru["latency_ms"])
    line = next(x for x in md.splitlines() if x.startswith("| gru_causal_v1 |"))
    assert line.split(" | ")[6] == f"{ratio:.2f}"
    assert float(gru["throughput"]) > 0 and float(gru["checkpoint_mb"]) == pytest.approx(
        sum(p.numel() for p in host.state_dict().values()) * 4 / 2**20, rel=0.05
    )
