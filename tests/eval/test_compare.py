import csv
from pathlib import Path

from causaltraj.cli import main
from tests.quick_fit import quick_fit_args

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "synthetic"
TINY = ["--", *quick_fit_args(64, 32, 32, train_batches=2, epochs=None)]


def test_compare_writes_tables_with_relative_change_and_failed_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    broken = tmp_path / "broken.yaml"
    broken.write_text((CONFIGS / "gru.yaml").read_text().replace("hidden_dim: 64", "hidden_dim: -3"))
    args = [
        "compare",
        "--configs",
        str(CONFIGS / "gru.yaml"),
        str(CONFIGS / "gru_causal.yaml"),
        str(broken),
        f"gru_k3::{CONFIGS / 'gru.yaml'}::--model.init_args.model.init_args.num_modes=3",
        "--splits",
        "iid",
        "shifted",
        "--max-epochs",
        "1",
        "--latency-repeats",
        "3",
        "--out",
        str(tmp_path / "cmp"),
        *TINY,
    ]
    code = main(args)
    assert code == 0
    assert (tmp_path / "cmp" / "gru_causal" / "checkpoints" / "best.ckpt").is_file()
    assert list((tmp_path / "cmp" / "gru_causal").glob("logs/version_*/metrics.csv"))
    assert not (tmp_path / "runs").exists()  # logs and checkpoints under --out only
    rows = list(csv.DictReader((tmp_path / "cmp" / "compare.csv").open()))
    assert [(r["model"], r["split"]) for r in rows] == [
        ("gru", "iid"),
        ("gru", "shifted"),
        ("gru_causal", "iid"),
        ("gru_causal", "shifted"),
        ("broken", "iid"),
        ("broken", "shifted"),
        ("gru_k3", "iid"),
        ("gru_k3", "shifted"),
    ]
    ok = {(r["model"], r["split"]): r for r in rows}
    for key in [("gru", "iid"), ("gru_causal", "shifted")]:
        assert float(ok[key]["minADE_5"]) > 0 and int(ok[key]["params"]) > 0 and float(ok[key]["latency_ms"]) > 0
    # the wrapped model's relative change is against its host on the same split
    host, wrapped = float(ok[("gru", "iid")]["minADE_5"]), float(ok[("gru_causal", "iid")]["minADE_5"])
    assert abs(float(ok[("gru_causal", "iid")]["rel_minADE_5"]) - (wrapped - host) / host) < 1e-6
    assert ok[("gru", "iid")]["rel_minADE_5"] == ""
    assert ok[("broken", "iid")]["error"] and ok[("broken", "iid")]["minADE_5"] == ""
    assert "minADE_5" not in {k for k, v in ok[("gru_k3", "iid")].items() if v}  # 3 modes: no minADE_5
    # ... and gru.yaml's checkpoint monitors val/minADE_5: refused before training, saying why
    assert "never logs that key" in ok[("gru_k3", "iid")]["error"]
    md = (tmp_path / "cmp" / "compare.md").read_text()
    assert "| gru_causal | iid |" in md and "broken" in md and "gap" in md
    # the iid and shifted test sets differ, so the metrics do too
    assert ok[("gru", "iid")]["minADE_5"] != ok[("gru", "shifted")]["minADE_5"]
    # resumable: a rerun reuses every finished (run, split) record and writes the same table
    record = tmp_path / "cmp" / "gru_causal" / "results" / "split=shifted.json"
    stamp, table = record.stat().st_mtime_ns, (tmp_path / "cmp" / "compare.csv").read_text()
    assert not (tmp_path / "cmp" / "broken" / "results").exists()  # failures are not stored
    assert main(args) == 0
    assert record.stat().st_mtime_ns == stamp and (tmp_path / "cmp" / "compare.csv").read_text() == table
    # the same folders asked for with another setting: refused before anything runs, naming it
    changed = [*args, "--model.init_args.optimizer.init_args.lr=0.5"]
    capsys.readouterr()
    assert main(changed) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "cmp" / "gru") in err and "overrides.model.optimizer.lr: <unset> vs '0.5'" in err
    assert record.stat().st_mtime_ns == stamp
    # ... also when the folder that does not fit comes after one that would run: nothing runs
    fresh = ["compare", "--configs", f"fresh::{CONFIGS / 'gru.yaml'}::", *changed[2:]]
    assert main(fresh) == 2 and not (tmp_path / "cmp" / "fresh").exists()
    # another seed is another run, not the stored one
    assert main([*args[: -len(TINY)], "--seed", "1", *TINY]) == 2
    assert "seed: 0 vs 1" in capsys.readouterr().err
