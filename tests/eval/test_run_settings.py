"""A sweep run is reused only for the settings it was made with (``causaltraj.experiment.run_settings``)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from causaltraj.eval.sweep import main
from causaltraj.experiment.record import RunRecord
from causaltraj.experiment.run_settings import (
    SETTINGS_FILE,
    check_reusable,
    keep_settings,
    parse_overrides,
    run_settings,
    saved_settings,
    settings_difference,
)
from tests.quick_fit import quick_fit_args

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "synthetic"
TINY = quick_fit_args(48, 16, 16, train_batches=2, progress_bar=None)


def test_overrides_parse_in_every_spelling_and_init_args_do_not_count():
    assert parse_overrides(["--a.init_args.b=1", "--c", "2", "--flag", "--d=x=y"]) == {
        "a.b": "1",
        "c": "2",
        "flag": "",
        "d": "x=y",
    }
    assert parse_overrides(["--lr", "1", "--lr=2"]) == {"lr": "2"}  # the last one wins, as on the command line
    with pytest.raises(ValueError, match="'0.1'"):
        parse_overrides(["0.1"])


def test_settings_ignore_locations_budget_and_config_layout(tmp_path):
    config = tmp_path / "a.yaml"
    config.write_text(
        "model:\n  lr: 0.1\ndata:\n  init_args:\n    root: here\n    batch: 4\ntrainer:\n  max_epochs: 3\n"
    )
    moved = tmp_path / "b.yaml"  # same options, another layout, a comment, another data folder and budget
    moved.write_text(
        "# a comment\ntrainer: {max_epochs: 60}\ndata: {init_args: {batch: 4, root: there}}\nmodel: {lr: 0.1}\n"
    )
    a = run_settings([config], ["--data.root=/x", "--trainer.max_epochs", "5", "--seed_everything=1"])
    b = run_settings([moved], ["--data.init_args.root", "/y", "--seed_everything", "1"])
    assert settings_difference(a, b) is None
    assert a["configs"][0] == {"model": {"lr": 0.1}, "data": {"init_args": {"batch": 4}}, "trainer": {}}
    c = run_settings([config], ["--model.init_args.lr=0.2"])
    assert settings_difference(a, c) == "overrides.model.lr: <unset> vs '0.2'"
    assert settings_difference(a, run_settings([config], ["--seed_everything=1"], ["--data.num_test=8"])) == (
        "test_overrides.data.num_test: <unset> vs '8'"
    )
    changed = tmp_path / "c.yaml"
    changed.write_text(config.read_text().replace("batch: 4", "batch: 8"))
    assert (
        settings_difference(a, run_settings([changed], ["--seed_everything=1"]))
        == "configs[0].data.init_args.batch: 4 vs 8"
    )
    bad = tmp_path / "bad.yaml"
    bad.write_text("- a list\n")
    with pytest.raises(ValueError, match="bad.yaml: not a YAML config"):
        run_settings([bad], [])


def test_a_checkpoint_comparison_looks_only_at_the_saved_keys():
    saved = {"model": {"dim": 64, "scale": 0.1}, "eval_modes": (1, 20)}
    assert (
        settings_difference(
            saved, {"model": {"dim": 64, "scale": 0.1, "new": 1}, "eval_modes": [1, 20]}, saved_only=True
        )
        is None
    )
    assert (
        settings_difference(saved, {"model": {"dim": 32, "scale": 0.1}, "eval_modes": [1, 20]}, "task", saved_only=True)
        == "task.model.dim: 64 vs 32"
    )
    assert settings_difference({"a": [1, 2]}, {"a": [1, 3]}) == "a[1]: 2 vs 3"


def test_a_sweep_reuses_a_run_only_for_its_settings(tmp_path, capsys):
    out = tmp_path / "sweep"
    call = ["--configs", str(CONFIGS / "gru.yaml"), "--seeds", "0", "--out", str(out)]
    base = [*call, "--", *TINY]
    assert main(base) == 0
    run = out / "gru" / "all" / "seed0"
    record = RunRecord.load(run / "result.json")
    assert record.settings is not None and json.loads((run / SETTINGS_FILE).read_text()) == record.settings
    stamp = (run / "result.json").stat().st_mtime_ns
    # the same call, with a longer budget: the finished run is reused
    assert main([*base, "--trainer.max_epochs", "3"]) == 0
    assert (run / "result.json").stat().st_mtime_ns == stamp
    # another learning rate for the same folder: refused before anything runs, naming the setting
    with pytest.raises(SystemExit):
        main([*base, "--model.init_args.optimizer.init_args.lr", "0.5"])
    err = capsys.readouterr().err
    assert str(run) in err and "overrides.model.optimizer.lr: <unset> vs '0.5'" in err
    assert (run / "result.json").stat().st_mtime_ns == stamp
    # an interrupted run (no record yet) is checked against the settings it started with
    (run / "result.json").unlink()
    with pytest.raises(SystemExit):
        main([*call, "--test-overrides=--data.num_test=8", "--", *TINY])
    assert "test_overrides.data.num_test: <unset> vs '8'" in capsys.readouterr().err
    assert not (run / "result.json").exists()
    # another run in the same call that does not fit stops the call before the first one trains
    other = out / "gru" / "all" / "seed1"
    (other / "checkpoints").mkdir(parents=True)
    (other / "checkpoints" / "last.ckpt").write_bytes(b"made with the settings below")
    (other / SETTINGS_FILE).write_text(json.dumps({"configs": [], "overrides": {}, "test_overrides": {}}))
    with pytest.raises(SystemExit):
        main(["--configs", str(CONFIGS / "gru.yaml"), "--seeds", "0", "1", "--out", str(out), "--", *TINY])
    assert str(other) in capsys.readouterr().err and not (run / "result.json").exists()
    # a --tde-from run with other overrides than its host's run: refused, naming the host
    assert main(base) == 0
    tde = ["--configs", str(CONFIGS / "gru_causal.yaml"), "--seeds", "0", "--out", str(out), "--tde-from", "gru"]
    with pytest.raises(SystemExit):
        main([*tde, "--", *TINY, "--model.init_args.optimizer.init_args.lr=0.5"])
    err = capsys.readouterr().err
    assert f"host run {run}" in err and "overrides.model.optimizer.lr: <unset> vs '0.5'" in err
    assert not (out / "gru_causal").exists()
    # two configs with one name would share a folder: refused before either runs
    twin = tmp_path / "other" / "gru.yaml"
    twin.parent.mkdir()
    twin.write_text((CONFIGS / "gru.yaml").read_text().replace("hidden_dim: 64", "hidden_dim: 32"))
    with pytest.raises(SystemExit):
        main(["--configs", str(CONFIGS / "gru.yaml"), str(twin), "--seeds", "5", "--out", str(out), "--", *TINY])
    assert "would share the folder" in capsys.readouterr().err and not (out / "gru" / "all" / "seed5").exists()


def test_locations_and_spellings_of_one_value_are_one_setting(tmp_path):
    config = tmp_path / "a.yaml"
    config.write_text("model: {lr: 0.1}\n")
    a = run_settings([config], ["--data.cache_root=/a", "--trainer.default_root_dir=x", "--m.lr=2e-3", "--m.l=[1,2]"])
    b = run_settings([config], ["--data.cache_root=/b", "--m.lr=0.002", "--m.l=[1, 2]"])
    assert settings_difference(a, b) is None
    assert settings_difference(a, run_settings([config], ["--m.lr=0.003", "--m.l=[1,2]"])) == (
        "overrides.m.lr: '2e-3' vs '0.003'"
    )


def test_a_run_that_failed_before_its_first_checkpoint_starts_afresh(tmp_path):
    # its settings.json is the only thing in the folder: nothing to reuse, so other settings pass
    # and replace it; once a checkpoint exists the folder is held to its settings
    keep_settings(tmp_path, {"overrides": {"lr": "0.5"}})
    check_reusable(tmp_path, {"overrides": {"lr": "0.1"}})
    keep_settings(tmp_path, {"overrides": {"lr": "0.1"}})
    assert json.loads((tmp_path / SETTINGS_FILE).read_text()) == {"overrides": {"lr": "0.1"}}
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "last.ckpt").write_bytes(b"x")
    # kept: the checkpoint was made with 0.1, and that is what the folder's record will hold
    assert keep_settings(tmp_path, {"overrides": {"lr": "0.7"}}) == {"overrides": {"lr": "0.1"}}
    with pytest.raises(ValueError, match="overrides.lr: '0.1' vs '0.7'"):
        check_reusable(tmp_path, {"overrides": {"lr": "0.7"}})


def test_a_damaged_settings_file_is_named(tmp_path):
    (tmp_path / "result.json").write_text("{}")  # something to reuse, so the settings are read
    (tmp_path / SETTINGS_FILE).write_text('{"configs": [')
    with pytest.raises(ValueError, match=f"{SETTINGS_FILE}: not a run's settings"):
        check_reusable(tmp_path, {})
    (tmp_path / SETTINGS_FILE).write_text("[1]")
    with pytest.raises(ValueError, match="holds a list"):
        check_reusable(tmp_path, {})


def test_a_run_from_before_settings_were_kept_is_reused(tmp_path):
    # records of earlier sweeps have no settings: they cannot be checked, and load as before
    RunRecord("gru", "gru.yaml", 0, metrics={"ade": 1.0}).save(tmp_path / "result.json")
    check_reusable(tmp_path, {"configs": [], "overrides": {"x": "1"}, "test_overrides": {}})


def test_a_resumed_run_from_before_settings_were_kept_is_not_stamped(tmp_path):
    # its checkpoint was made with settings nobody recorded: writing this call's settings would
    # claim a check that never happened, so the folder stays unstamped and the record holds none
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "last.ckpt").write_bytes(b"x")
    wanted = {"configs": [], "overrides": {"lr": "0.1"}, "test_overrides": {}}
    check_reusable(tmp_path, wanted)
    assert keep_settings(tmp_path, wanted) is None
    assert not (tmp_path / SETTINGS_FILE).exists()
    assert saved_settings(tmp_path) == (None, None)
    # a new folder is stamped, and the settings come back for its record
    fresh = tmp_path / "fresh"
    assert keep_settings(fresh, wanted) == wanted
    assert json.loads((fresh / SETTINGS_FILE).read_text()) == wanted


def test_a_protocol_folder_restored_without_its_settings_file_is_checked_by_its_records(tmp_path):
    # a protocol run keeps one record per test condition under results/; restored from records
    # (no settings.json), those records' settings are what the folder is held to
    wanted = {"configs": [], "overrides": {"lr": "0.1"}, "seed": 0}
    results = tmp_path / "results"
    results.mkdir()
    for key in ("clean", "noise=0.5"):
        RunRecord("gru", "gru.yaml", 0, metrics={"ade": 1.0}, settings=wanted).save(results / f"{key}.json")
    assert saved_settings(tmp_path) == (wanted, results / "clean.json")
    check_reusable(tmp_path, {**wanted, "overrides": {"lr": "1e-1"}})  # one value, another spelling
    with pytest.raises(ValueError, match=r"clean\.json.*overrides\.lr: '0\.1' vs '0\.7'"):
        check_reusable(tmp_path, {**wanted, "overrides": {"lr": "0.7"}})
    # two conditions of one run that disagree are a damaged folder, named
    other = {**wanted, "seed": 1}
    RunRecord("gru", "gru.yaml", 1, metrics={"ade": 1.0}, settings=other).save(results / "zero.json")
    with pytest.raises(ValueError, match=r"zero\.json: its settings differ from clean\.json's \(seed: 0 vs 1\)"):
        saved_settings(tmp_path)
