"""``causaltraj sweep``: runs over seeds and an axis, skips finished runs, resumes, tabulates mean ± std."""

from __future__ import annotations

import csv
import json
import statistics
from pathlib import Path

import pytest

from causaltraj.eval.sweep import default_pairs, main, paired_differences, sign_test_p, summarise
from causaltraj.experiment import RunRecord
from tests.quick_fit import quick_fit_args

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "synthetic"
TINY = quick_fit_args(48, 16, 16, train_batches=2, progress_bar=None)


def test_sweep_runs_skips_and_summarises(tmp_path):
    out = tmp_path / "sweep"
    args = [
        "--configs",
        str(CONFIGS / "gru.yaml"),
        str(CONFIGS / "cv.yaml"),
        "--seeds",
        "0",
        "1",
        "--axis",
        "data.test_split=iid,shifted",
        "--out",
        str(out),
        "--",
        *TINY,
    ]
    assert main(args) == 0
    results = sorted(out.glob("*/*/seed*/result.json"))
    assert len(results) == 8  # 2 configs × 2 splits × 2 seeds
    gru = [json.loads((out / "gru" / "iid" / f"seed{s}" / "result.json").read_text()) for s in (0, 1)]
    assert gru[0]["metrics"]["minADE_5"] != gru[1]["metrics"]["minADE_5"]  # seeds differ
    # the predictor's size, counted here from the config's model, not from the run
    from causaltraj.baselines import GRUPredictor

    assert gru[0]["params"] == sum(p.numel() for p in GRUPredictor(num_modes=6, hidden_dim=64).parameters())
    run = out / "gru" / "iid" / "seed0"
    assert (run / "checkpoints" / "last.ckpt").is_file() and list(run.glob("logs/version_*/metrics.csv"))
    assert not (run / "runs").exists()  # logs and checkpoints in the sweep's own folder, nowhere else
    # the validation score that chose the tested checkpoint, against the logger's own per-epoch values
    logged = list(csv.DictReader(next(run.glob("logs/version_*/metrics.csv")).open()))
    monitor = gru[0]["val_monitor"]
    assert monitor and monitor.startswith("val/")
    best = min(float(r[monitor]) for r in logged if r.get(monitor))
    assert gru[0]["val_score"] == pytest.approx(best, rel=1e-6)
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert len(rows) == 8 and {r["axis"] for r in rows} == {"iid", "shifted"}
    summary = (out / "summary.md").read_text()
    values = [g["metrics"]["minADE_5"] for g in gru]
    assert f"{statistics.mean(values):.3f} ± {statistics.stdev(values):.3f}" in summary
    # a finished run is not trained again: its result file is reused as is
    stamp = results[0].stat().st_mtime_ns
    assert main(args) == 0
    assert results[0].stat().st_mtime_ns == stamp


def test_interrupted_run_resumes_from_last_checkpoint(tmp_path):
    out = tmp_path / "sweep"
    args = ["--configs", str(CONFIGS / "gru.yaml"), "--seeds", "0", "--out", str(out), "--", *TINY]
    assert main(args) == 0
    result = out / "gru" / "all" / "seed0" / "result.json"
    assert json.loads(result.read_text())["resumed"] is False
    result.unlink()  # as if the process died after the last checkpoint was written
    import torch

    from causaltraj.io import AtomicCheckpointIO
    from causaltraj.tasks.trajectory import FIT_SECONDS_KEY

    last = out / "gru" / "all" / "seed0" / "checkpoints" / "last.ckpt"
    checkpoint = torch.load(last, weights_only=True)
    assert checkpoint[FIT_SECONDS_KEY] > 0
    # as if the first process had trained for 1000 s: the resumed record must include that time
    checkpoint[FIT_SECONDS_KEY] = stored = 1000.0
    AtomicCheckpointIO().save_checkpoint(checkpoint, last)
    assert main([*args, "--trainer.max_epochs", "2"]) == 0
    record = json.loads(result.read_text())
    assert record["resumed"] is True and record["epochs"] == 2
    assert record["val_score"] is not None  # the checkpoint callback's best score survives the resume
    # the fit time covers both processes: the first one's, stored in its checkpoint, and this one's
    assert stored < record["fit_seconds"] < stored + 600
    assert torch.load(last, weights_only=True)[FIT_SECONDS_KEY] > stored


def test_summary_averages_over_the_axis_per_seed():
    # records as earlier sweep versions stored them (no name): they still load
    recs = [
        RunRecord.from_dict(
            {
                "config": "m.yaml",
                "axis": a,
                "seed": s,
                "metrics": {"ade": v},
                "epochs": 1,
                "best_epoch": 0,
                "fit_seconds": 1.0,
            }
        )
        for a, s, v in [("x", 0, 1.0), ("y", 0, 3.0), ("x", 1, 2.0), ("y", 1, 6.0)]
    ]
    text = summarise(recs, "scene", ["ade"])
    # per-seed averages 2.0 and 4.0 → 3.000 ± 1.414
    assert "| m | 0,1 | 3.000 ± 1.414 |" in text


def test_test_overrides_apply_to_untrained_models_too(tmp_path):
    def cv_result(out: Path, *extra: str) -> float:
        assert main(["--configs", str(CONFIGS / "cv.yaml"), *extra, "--out", str(out), "--", *TINY]) == 0
        return json.loads((out / "cv" / "all" / "seed0" / "result.json").read_text())["metrics"]["minADE_1"]

    # the first 8 test scenes instead of 16: a different mean, so the override reached the test run
    assert cv_result(tmp_path / "a") != cv_result(tmp_path / "b", "--test-overrides=--data.num_test=8")


def test_sign_test_matches_scipy():
    stats = pytest.importorskip("scipy.stats", reason="scipy (the highway extra) gives the reference binomial test")
    for wins, n in [(12, 15), (15, 15), (7, 15), (0, 5), (3, 8), (1, 1)]:
        assert sign_test_p(wins, n) == pytest.approx(stats.binomtest(wins, n, 0.5).pvalue, rel=1e-12), (wins, n)
    assert sign_test_p(0, 0) == 1.0


def test_paired_differences_match_runs_by_seed_and_axis():
    def rec(cfg: str, axis: str, seed: int, ade: float) -> RunRecord:
        return RunRecord(cfg, f"configs/x/{cfg}.yaml", seed, axis=axis, metrics={"ade": ade})

    base = {("a", 0): 1.0, ("b", 0): 2.0, ("a", 1): 1.5, ("b", 1): 2.5}
    other = {("a", 0): 0.8, ("b", 0): 2.1, ("a", 1): 1.5, ("c", 0): 9.0}  # a tie, and an unmatched run
    recs = [rec("m", a, s, v) for (a, s), v in base.items()] + [rec("m_causal", a, s, v) for (a, s), v in other.items()]
    assert default_pairs(recs) == [("m", "m_causal")]
    text = paired_differences(recs, default_pairs(recs), ["ade"])
    diffs = [-0.2, 0.1, 0.0]  # the three matched pairs
    row = next(line for line in text.splitlines() if line.startswith("| m_causal − m | ade |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert (
        cells[2] == "3"
        and cells[3] == f"{statistics.mean(diffs):+.3f}"
        and cells[4] == f"{statistics.stdev(diffs):.3f}"
    )
    assert cells[5] == f"{100 * statistics.mean(diffs) / statistics.mean([1.0, 2.0, 1.5]):+.1f} %"
    assert cells[6] == "1 / 2" and cells[7] == f"{sign_test_p(1, 2):.3g}"  # the tie is dropped
    assert paired_differences(recs, [("m", "absent")], ["ade"]) == ""


@pytest.mark.parametrize("spec", ["gru", "gru:", ":gru", "a:b:c"])
def test_a_pair_that_is_not_base_colon_other_is_refused_before_any_run(tmp_path, capsys, spec):
    with pytest.raises(SystemExit):
        main(["--configs", "configs/synthetic/gru.yaml", "--out", str(tmp_path / "out"), "--pairs", spec])
    expected = f"argument --pairs: expected BASE:OTHER, two config names (file stems), got {spec!r}"
    assert expected in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
