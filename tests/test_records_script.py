"""scripts/records.sh: run records copied to a tracked folder and back, nothing else, nothing overwritten."""

import json
import subprocess
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "records.sh"


def _run(*args: str) -> str:
    done = subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True, check=True)
    return done.stdout


def _make_run(root: Path, rel: str, score: float, versions: int = 1) -> Path:
    run = root / rel
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "last.ckpt").write_bytes(b"weights")
    for v in range(versions):
        (run / "logs" / f"version_{v}").mkdir(parents=True)
        (run / "logs" / f"version_{v}" / "metrics.csv").write_text(f"epoch,val\n{v},{score}\n")
    (run / "result.json").write_text(json.dumps({"val_score": score}))
    return run


def test_keep_copies_records_curves_and_summaries_only(tmp_path: Path) -> None:
    runs, records = tmp_path / "runs", tmp_path / "records"
    _make_run(runs, "search/gru/0.001/seed0", 0.2, versions=2)
    _make_run(runs, "search/gru/0.002/seed0", 0.1)
    (runs / "search" / "gru" / "0.004" / "seed0" / "logs").mkdir(parents=True)  # unfinished: no record
    (runs / "search" / "summary.md").write_text("| table |\n")
    out = _run("keep", str(runs), str(records))
    assert "kept 2 run records" in out
    kept = sorted(p.relative_to(records).as_posix() for p in records.rglob("*") if p.is_file())
    assert kept == [
        "search/gru/0.001/seed0/curves/version_0.csv",
        "search/gru/0.001/seed0/curves/version_1.csv",
        "search/gru/0.001/seed0/result.json",
        "search/gru/0.002/seed0/curves/version_0.csv",
        "search/gru/0.002/seed0/result.json",
        "search/summary.md",
    ]
    # every logger version is kept (a resumed fit and the test each log a new one)
    assert (records / "search/gru/0.001/seed0/curves/version_1.csv").read_text().startswith("epoch,val\n1,")


def test_restore_fills_only_missing_records(tmp_path: Path) -> None:
    runs, records = tmp_path / "runs", tmp_path / "records"
    _make_run(records, "t/gru/eth/seed0", 0.3)
    _make_run(records, "t/gru/eth/seed1", 0.4)
    _make_run(runs, "t/gru/eth/seed1", 0.9)  # a newer local run is never overwritten
    out = _run("restore", str(runs), str(records))
    assert "restored 1 run records" in out
    assert json.loads((runs / "t/gru/eth/seed0/result.json").read_text()) == {"val_score": 0.3}
    assert json.loads((runs / "t/gru/eth/seed1/result.json").read_text()) == {"val_score": 0.9}


def test_a_missing_folder_is_an_error_that_names_it(tmp_path: Path) -> None:
    done = subprocess.run(
        ["bash", str(SCRIPT), "keep", str(tmp_path / "nowhere")], capture_output=True, text=True, check=False
    )
    assert done.returncode == 1 and "nowhere" in done.stderr
