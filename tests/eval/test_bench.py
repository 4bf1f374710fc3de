import json
import math
from pathlib import Path

import pytest
import torch

from causaltraj.cli import main

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "synthetic"


def test_bench_reports_ratios_against_the_gru_in_one_process(capsys):
    assert (
        main(
            [
                "bench",
                "--config",
                str(CONFIGS / "gru_causal_v1.yaml"),  # its diffusion backdoor adds parameters
                "--batch-size",
                "8",
                "--repeats",
                "3",
                "--",
                "--data.num_val",
                "16",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    record = json.loads(out.strip().splitlines()[-1])
    assert record["model"] == "CausalWrapper" and record["params"] > record["baseline"]["params"]
    assert abs(record["ratios"]["latency_ms"] - record["latency_ms"] / record["baseline"]["latency_ms"]) < 1e-9
    assert "| ratio CausalWrapper / GRU |" in out


def test_bench_prints_the_training_step_row_with_positive_finite_figures(capsys):
    """The training-step row (forward, loss, backward, optimizer step) of both models; not a timed test."""
    assert (
        main(
            [
                "bench",
                "--config",
                str(CONFIGS / "causaltraj.yaml"),
                "--batch-size",
                "4",
                "--repeats",
                "3",
                "--",
                "--data.num_val",
                "8",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    record = json.loads(out.strip().splitlines()[-1])
    for figures in (record, record["baseline"]):
        assert math.isfinite(figures["train_ms"]) and figures["train_ms"] > 0
        assert math.isfinite(figures["train_throughput"]) and figures["train_throughput"] > 0
        assert math.isfinite(figures["train_cpu_ms"]) and figures["train_cpu_ms"] > 0
        assert figures["train_throughput"] == pytest.approx(4 / (figures["train_ms"] / 1e3))
    assert record["ratios"]["train_throughput"] == pytest.approx(
        record["train_throughput"] / record["baseline"]["train_throughput"]
    )
    rows = [line for line in out.splitlines() if line.startswith("| training step ")]
    assert [r.split(" | ")[0] for r in rows] == [
        "| training step (forward, loss, backward, optimizer step)",
        "| training step CausalTraj",
        "| training step GRUPredictor (baseline)",
        "| training step ratio CausalTraj / GRU",
    ]


def test_measure_training_step_leaves_the_callers_model_unchanged(synthetic_batch):
    from causaltraj.baselines import GRUPredictor
    from causaltraj.experiment import measure_training_step
    from causaltraj.tasks import TrajectoryLoss

    model = GRUPredictor(future_steps=12, agent_features=6, map_features=8).eval()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    figures = measure_training_step(model, TrajectoryLoss(), synthetic_batch, repeats=3)
    assert figures["train_ms"] > 0 and figures["train_cpu_ms"] > 0 and figures["train_throughput"] > 0
    assert not model.training
    assert all(torch.equal(before[k], v) for k, v in model.state_dict().items())
