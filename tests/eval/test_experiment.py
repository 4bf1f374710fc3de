"""The experiment layer (:mod:`causaltraj.experiment`): factory, run record, fit-or-resume protocol,
timing, and the rules the tools follow (one writer, no private imports, viz independent of eval)."""

from __future__ import annotations

import ast
import csv
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from causaltraj.eval.tables import markdown_table, write_csv
from causaltraj.experiment import (
    RunRecord,
    TestCondition,
    build,
    median_ms,
    parse_run,
    protocol,
    record_path,
    run_conditions,
)
from tests.quick_fit import quick_fit_args

ROOT = Path(__file__).resolve().parents[2]
GRU = str(ROOT / "configs" / "synthetic" / "gru.yaml")
TINY = [
    *quick_fit_args(48, 16, 16, batch_size=16, train_batches=2),
    "--model.init_args.model.init_args.hidden_dim",
    "16",
]


def test_record_round_trips_through_json_and_reads_old_sweep_results(tmp_path):
    record = RunRecord(
        "gru_causal",
        "configs/synthetic/gru_causal.yaml",
        3,
        split="shifted",
        metrics={"minADE_5": 0.96, "MR_5": 0.373},
        params=165387,
        latency_ms=3.54,
        fit_seconds=254.2,
        epochs=12,
        best_epoch=9,
        best_checkpoint="x/best.ckpt",
        resumed=True,
    )
    path = record.save(tmp_path / "r" / "record.json")
    assert RunRecord.load(path) == record and RunRecord.from_json(record.to_json()) == record
    # a result.json of an earlier sweep version: no name (the config's stem), no record-only fields
    old = {
        "config": "/abs/configs/ethucy/gru.yaml",
        "axis": "eth",
        "seed": 1,
        "folder": "/out/gru/eth/seed1",
        "resumed": False,
        "commit": "abc1234",
        "fit_seconds": 88.4,
        "epochs": 30,
        "best_epoch": 21,
        "best_checkpoint": "/out/best.ckpt",
        "metrics": {"minADE_20": 0.61, "loss": -1},
    }
    loaded = RunRecord.from_dict(old)
    assert loaded.name == "gru" and loaded.axis == "eth" and loaded.metrics == {"minADE_20": 0.61, "loss": -1.0}
    assert {k: v for k, v in loaded.to_dict().items() if k in old} == {
        **old,
        "metrics": {"minADE_20": 0.61, "loss": -1.0},
    }
    # a damaged record names its file and what is wrong, whatever reads it
    damaged = tmp_path / "damaged" / "result.json"
    damaged.parent.mkdir()
    for text, why in [
        ('{"name": "gru", "seed": 1', "Expecting"),
        ("[1, 2]", "holds a list"),
        ('{"metrics": 3}', "field 'metrics': expected an object"),
        ("\xff\xfe", ""),
    ]:
        damaged.write_bytes(text.encode("latin-1"))
        with pytest.raises(ValueError, match=rf"damaged/result\.json: not a run record.*{why}"):
            RunRecord.load(damaged)


def test_parse_run_specs():
    assert parse_run("configs/a/gru.yaml") == ("gru", "configs/a/gru.yaml", [])
    assert parse_run("v::c.yaml::--x=1 --y 2") == ("v", "c.yaml", ["--x=1", "--y", "2"])
    with pytest.raises(ValueError, match="NAME::CONFIG::OVERRIDES"):
        parse_run("v::c.yaml")


def test_build_places_the_seed_before_the_overrides():
    exp = build(GRU, ["--seed_everything", "7", "--data.num_test", "5"], seed=3)
    assert exp.cli.config["seed_everything"] == 7 and exp.datamodule.sizes["test"] == 5
    assert exp.model is exp.task and exp.task.model.num_modes == 6
    assert build(GRU, [], seed=3).cli.config["seed_everything"] == 3


def _splits(*names: str, fail: str | None = None) -> list[TestCondition]:
    def condition(name: str) -> TestCondition:
        def apply(dm) -> None:
            if name == fail:
                raise RuntimeError(f"cannot test on {name}")
            dm.test_split = name
            dm.datasets.pop("test", None)

        return TestCondition(f"split={name}", {"split": name}, apply)

    return [condition(n) for n in names]


def test_run_conditions_stores_each_condition_and_resumes(tmp_path, monkeypatch):
    run = tmp_path / "gru"
    first = run_conditions("gru", GRU, TINY, 0, run, _splits("iid", "shifted", fail="shifted"))
    assert first[0].error is None and first[0].metrics["minADE_5"] > 0 and first[0].split == "iid"
    assert first[0].epochs == 1 and not first[0].resumed and first[0].params > 0
    assert first[1].error == "RuntimeError: cannot test on shifted" and not first[1].metrics
    stored = record_path(run, "split=iid")
    assert RunRecord.load(stored) == first[0]
    assert not record_path(run, "split=shifted").exists()  # a failure is a table row, not a finished cell
    assert (run / "checkpoints" / "last.ckpt").is_file()
    stamp = stored.stat().st_mtime_ns
    # rerun: the finished cell is reused, the failed one is tried again on the resumed (finished) fit
    second = run_conditions("gru", GRU, TINY, 0, run, _splits("iid", "shifted"))
    assert second[0] == first[0] and stored.stat().st_mtime_ns == stamp
    assert (
        second[1].error is None and second[1].resumed and second[1].metrics["minADE_5"] != second[0].metrics["minADE_5"]
    )
    # everything done: nothing is even built
    monkeypatch.setattr(protocol, "build", lambda *a, **k: pytest.fail("a finished run was rebuilt"))
    assert run_conditions("gru", GRU, TINY, 0, run, _splits("iid", "shifted")) == second


def test_a_failed_build_is_an_error_per_condition(tmp_path):
    records = run_conditions(
        "nope", str(tmp_path / "missing.yaml"), [], 0, tmp_path / "nope", _splits("iid", "shifted")
    )
    assert [r.split for r in records] == ["iid", "shifted"] and all(r.error for r in records)
    assert not (tmp_path / "nope" / "results").exists()


def test_median_ms_times_with_the_benchmark_timer():
    calls = []

    def sleep() -> None:
        calls.append(1)
        time.sleep(0.004)

    ms = median_ms(sleep, repeats=3, warmup=1)
    assert 4.0 <= ms < 40.0
    assert len(calls) == 1 + 3 * 3  # warm-up, then per measurement Timer's two warm-up calls and the timed one
    threads = torch.get_num_threads()
    median_ms(lambda: None, 1)
    assert torch.get_num_threads() == threads


def test_load_task_weights_checks_that_the_checkpoint_fits(tmp_path):
    from causaltraj.io import load_task_weights

    exp = build(GRU, TINY, seed=0)
    state = {k: v for k, v in exp.task.state_dict().items() if not k.startswith("val_metrics")}
    torch.save({"state_dict": {k: torch.zeros_like(v) for k, v in state.items()}}, tmp_path / "zeros.ckpt")
    load_task_weights(exp.task, tmp_path / "zeros.ckpt")  # metric states may be absent
    assert all(float(p.detach().abs().sum()) == 0 for p in exp.task.model.parameters())
    other = build(str(ROOT / "configs" / "synthetic" / "cv.yaml"), TINY[:8], seed=0)  # another model
    with pytest.raises(ValueError, match="does not fit this model"):
        load_task_weights(other.task, tmp_path / "zeros.ckpt")
    with pytest.raises(FileNotFoundError, match="no checkpoint at"):
        load_task_weights(exp.task, tmp_path / "absent.ckpt")


def test_csv_cells_with_commas_and_quotes_round_trip(tmp_path):
    rows = [["gru", 'ValueError: a, b and "c"'], ["x", None]]
    path = write_csv(tmp_path / "t.csv", ["model", "error"], rows)
    assert list(csv.reader(path.open())) == [["model", "error"], ["gru", 'ValueError: a, b and "c"'], ["x", ""]]
    with pytest.raises(ValueError, match="2 cells"):
        write_csv(tmp_path / "u.csv", ["a", "b", "c"], [["x", "y"]])


def test_markdown_table_alignment_and_escaping():
    assert markdown_table(["a", "n"], [["x|y", 3]], align="lr") == "| a | n |\n|---|---:|\n| x\\|y | 3 |"
    with pytest.raises(ValueError, match="align"):
        markdown_table(["a"], [], align="lr")


def test_viz_imports_nothing_of_eval():
    code = (
        "import sys, causaltraj.viz; bad = sorted(m for m in sys.modules if m.startswith('causaltraj.eval')); "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    tree = ast.parse((ROOT / "causaltraj" / "viz.py").read_text())
    modules = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module]
    assert not [m for m in modules if m.startswith("causaltraj.eval")]


def test_no_module_imports_another_modules_private_names():
    """Across the package (causaltraj/, baselines/, plugins/): no ``from causaltraj.x import _name``
    and no call of another object's ``_method`` (``self``/``cls`` and library internals excepted)."""
    offenders = []
    for folder in ("causaltraj", "baselines", "plugins"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("causaltraj"):
                    offenders += [
                        f"{path}: {node.module}.{a.name}"
                        for a in node.names
                        if a.name.startswith("_") and a.name != "__version__"
                    ]
                if (
                    isinstance(node, ast.Attribute)
                    and node.attr.startswith("_")
                    and not node.attr.startswith("__")
                    and isinstance(node.value, ast.Name)
                    and node.value.id not in _OWN_OR_LIBRARY
                ):
                    offenders.append(f"{path}:{node.lineno}: {node.value.id}.{node.attr}")
    assert not offenders


#: names whose underscored attributes a module may use: its own object, and libraries' documented
#: internals (torch.nn.functional._..., np._..., the CLI's parser internals are not used)
_OWN_OR_LIBRARY = {"self", "cls", "torch", "np", "os", "sys", "pl", "F", "nn", "sqlite3", "pa", "pd", "typing"}


def test_the_tools_write_only_through_tables_and_io():
    writes = re.compile(r"(?<![\w.])open\(|\.write_text\(|\.write_bytes\(|os\.replace\(|tempfile\.|json\.dump\(")
    offenders = []
    for folder in ("eval", "experiment"):
        for path in sorted((ROOT / "causaltraj" / folder).glob("*.py")):
            if path.name == "tables.py":
                continue
            for i, line in enumerate(path.read_text().splitlines(), 1):
                if writes.search(line) and "/proc/self/clear_refs" not in line:  # memory.py resets a counter
                    offenders.append(f"{path.name}:{i}: {line.strip()}")
    assert not offenders
