"""The console script: every config under configs/ runs with fast_dev_run; Lightning wiring works."""

from __future__ import annotations

import csv
import importlib.util
import os
from pathlib import Path

import pytest
import yaml

from causaltraj.cli import TOOLS, main

ROOT_CONFIGS = Path(__file__).resolve().parents[1] / "configs"
#: full configs; configs/<dataset>/variants/<base>/<name>.yaml are fragments merged onto <base>.yaml
CONFIGS = sorted(p for p in ROOT_CONFIGS.rglob("*.yaml") if "variants" not in p.parts)
VARIANTS = sorted(ROOT_CONFIGS.glob("*/variants/*/*.yaml"))
SMALL_SYNTHETIC = ["--data.num_train", "96", "--data.num_val", "48", "--data.num_test", "48"]


SHARED_DATA = Path(os.environ.get("CAUSALTRAJ_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
#: real-data datamodules: the shared-data subfolder they need and their data-root overrides (absolute,
#: since the test runs in a temporary directory)
REAL_DATA = {
    "ApolloScapeDataModule": (
        "apolloscape",
        lambda d: [
            "--data.root",
            str(d / "apolloscape" / "prediction_train"),
            "--data.predict_file",
            str(d / "apolloscape" / "prediction_test" / "prediction_test.txt"),
        ],
    ),
    "EthUcyDataModule": ("ethucy", lambda d: ["--data.root", str(d / "ethucy")]),
    "NgsimI80DataModule": (
        "ngsim",
        lambda d: ["--data.files", f'["{d / "ngsim" / "i80_emd_reconstructed_carfollowing" / "df.parquet"}"]'],
    ),
}


#: fixture-backed datamodules (datasets absent here): class name → "file:function", a file under
#: tests/ whose function(directory) writes a small fixture in the published format there and returns
#: the CLI overrides that point the config at it
FIXTURE_DATA: dict[str, str] = {
    "NuScenesDataModule": "data/nuscenes_fixture.py:cli_overrides",
    "NgsimDataModule": "data/ngsim_fixture.py:cli_fixture",
    "HighDDataModule": "data/highd_fixture.py:cli_fixture",
    "MocadDataModule": "data/cslstm_mat_fixture.py:cli_fixture",
    "Argoverse2DataModule": "data/argoverse2/argoverse2_fixture.py:cli_overrides",  # needs av2, skips without
}


def _fixture_overrides(spec: str, directory: Path) -> list[str]:
    file, func = spec.split(":")
    loader = importlib.util.spec_from_file_location(Path(file).stem, Path(__file__).parent / file)
    module = importlib.util.module_from_spec(loader)
    loader.loader.exec_module(module)
    return list(getattr(module, func)(directory))


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def shrink(config: Path, tmp_path: Path) -> list[str]:
    data = yaml.safe_load(config.read_text())["data"]
    name = data["class_path"].rsplit(".", 1)[-1]
    if name in FIXTURE_DATA:
        return _fixture_overrides(FIXTURE_DATA[name], tmp_path / "fixture")
    if name in REAL_DATA:
        folder, overrides = REAL_DATA[name]
        if not (SHARED_DATA / folder).is_dir():
            pytest.skip(
                f"{config.name}: shared {folder} data not found at {SHARED_DATA / folder} (set CAUSALTRAJ_SHARED_DATA)"
            )
        return overrides(SHARED_DATA)
    return SMALL_SYNTHETIC if data["class_path"].endswith("SyntheticDataModule") else []


def test_configs_exist():
    names = {p.relative_to(p.parents[1]).as_posix() for p in CONFIGS}
    assert {"synthetic/cv.yaml", "synthetic/gru.yaml"} <= names


@pytest.mark.parametrize("config", CONFIGS, ids=lambda p: p.relative_to(p.parents[1]).as_posix())
def test_every_config_runs_fast_dev_run(config, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # a mode-score refit config is refused by fit (it refits a trained host: tests/eval/
    # test_rescore_from_host.py runs that); without its refit it trains as its host
    refits = "mode_score_refit_epochs" in config.read_text()
    refit = ["--model.init_args.mode_score_refit_epochs", "0"] if refits else []
    fit = ["fit", "--config", str(config), "--trainer.fast_dev_run", "true", *refit]
    assert main([*fit, *shrink(config, tmp_path)]) == 0
    assert main(["test", "--config", str(config), "--trainer.fast_dev_run", "true", *shrink(config, tmp_path)]) == 0


@pytest.mark.parametrize("fragment", VARIANTS, ids=lambda p: p.relative_to(ROOT_CONFIGS).as_posix())
def test_every_variant_fragment_runs_on_its_base_config(fragment, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    base = fragment.parents[2] / f"{fragment.parent.name}.yaml"
    assert base.is_file(), f"{fragment}: no base config {base}"
    assert (
        main(
            [
                "fit",
                "--config",
                str(base),
                "--config",
                str(fragment),
                "--trainer.fast_dev_run",
                "true",
                *shrink(base, tmp_path),
            ]
        )
        == 0
    )


def test_fit_saves_checkpoints_and_the_resolved_config_beside_them(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    config = Path(__file__).resolve().parents[1] / "configs" / "synthetic" / "gru.yaml"
    main(
        [
            "fit",
            "--config",
            str(config),
            "--trainer.max_epochs",
            "1",
            "--trainer.limit_train_batches",
            "2",
            "--trainer.limit_val_batches",
            "1",
            "--trainer.enable_progress_bar",
            "false",
            *SMALL_SYNTHETIC,
        ]
    )
    run = tmp_path / "runs" / "synthetic" / "gru" / "version_0"
    ckpt_dir = run / "checkpoints"
    assert (ckpt_dir / "best.ckpt").is_file() and (ckpt_dir / "last.ckpt").is_file()
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert saved["model"]["init_args"]["model"]["class_path"] == "causaltraj.baselines.GRUPredictor"
    assert saved["trainer"]["default_root_dir"] == "runs/synthetic/gru"  # the base, not this run's folder
    assert (run / "config.yaml").stat().st_mode & 0o777 == 0o666 & ~_umask()
    assert "val/minADE_5" in capsys.readouterr().out  # the final metrics table of the best checkpoint
    # the post-fit re-validation of the best checkpoint is printed, not logged as one more epoch row
    rows = list(csv.DictReader((run / "logs" / "version_0" / "metrics.csv").open()))
    assert sum(bool(r["val/minADE_5"]) for r in rows) == 1
    # the checkpoint alone rebuilds the model: test with the stored hyperparameters
    assert (
        main(
            [
                "test",
                "--config",
                str(config),
                "--ckpt_path",
                str(ckpt_dir / "best.ckpt"),
                "--data.test_split",
                "shifted",
                "--trainer.enable_progress_bar",
                "false",
                *SMALL_SYNTHETIC,
            ]
        )
        == 0
    )
    assert "test/minADE_5" in capsys.readouterr().out
    # ... and so does the checkpoint without --config, through the link and its run's config.yaml;
    # options on the command line still apply
    assert (
        main(
            [
                "test",
                "--ckpt_path",
                "runs/synthetic/gru/best.ckpt",
                "--data.num_test",
                "24",
                "--trainer.enable_progress_bar",
                "false",
            ]
        )
        == 0
    )
    assert "test/minADE_5" in capsys.readouterr().out
    tested = yaml.safe_load((tmp_path / "runs" / "synthetic" / "gru" / "version_2" / "config.yaml").read_text())
    assert tested["data"]["init_args"]["num_test"] == 24


def test_print_config_and_tools_dispatch(capsys):
    config = Path(__file__).resolve().parents[1] / "configs" / "synthetic" / "gru.yaml"
    with pytest.raises(SystemExit) as exit_info:
        main(["fit", "--config", str(config), "--print_config"])
    assert exit_info.value.code == 0
    printed = yaml.safe_load(capsys.readouterr().out)
    assert printed["data"]["class_path"] == "causaltraj.data.SyntheticDataModule"
    assert "bench-data" in TOOLS


def test_config_asking_for_a_missing_modality_fails_clearly(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    config = Path(__file__).resolve().parents[1] / "configs" / "synthetic" / "gru.yaml"
    with pytest.raises(ValueError, match="use_map: false"):
        main(
            [
                "fit",
                "--config",
                str(config),
                "--trainer.fast_dev_run",
                "true",
                "--data.with_map",
                "false",
                *SMALL_SYNTHETIC,
            ]
        )


def test_empty_split_is_an_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    config = Path(__file__).resolve().parents[1] / "configs" / "synthetic" / "cv.yaml"
    with pytest.raises(ValueError, match="num_val must be positive"):
        main(["validate", "--config", str(config), "--data.num_val", "0"])


def test_two_step_training_from_the_cli(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    config = str(ROOT_CONFIGS / "synthetic" / "causaltraj.yaml")
    stage = "--model.init_args.model.init_args.stage"
    quick = [
        "--trainer.max_epochs",
        "1",
        "--trainer.limit_train_batches",
        "1",
        "--trainer.limit_val_batches",
        "1",
        "--trainer.enable_progress_bar",
        "false",
        *SMALL_SYNTHETIC,
    ]
    assert main(["fit", "--config", config, f"{stage}=backdoor", *quick]) == 0
    step1 = tmp_path / "step1.ckpt"
    (tmp_path / "runs" / "synthetic" / "causaltraj" / "version_0" / "checkpoints" / "best.ckpt").rename(step1)
    assert main(["fit", "--config", config, f"{stage}=causal", f"--model.init_args.init_weights={step1}", *quick]) == 0
    # testing the step-2 checkpoint does not need the step-1 file any more
    step2 = tmp_path / "runs" / "synthetic" / "causaltraj" / "best.ckpt"
    assert os.path.realpath(step2).endswith("version_1/checkpoints/best.ckpt")
    step1.unlink()
    assert main(["test", "--config", config, "--ckpt_path", str(step2), *quick]) == 0
    gru = tmp_path / "runs" / "synthetic" / "gru" / "best.ckpt"
    main(["fit", "--config", str(ROOT_CONFIGS / "synthetic" / "gru.yaml"), *quick])
    with pytest.raises(ValueError, match="does not fit this model"):
        main(["fit", "--config", config, f"--model.init_args.init_weights={gru}", *quick])


def test_cli_checkpoints_are_atomic_and_a_truncated_one_is_named(tmp_path, monkeypatch):
    from causaltraj.io import CorruptFileError

    monkeypatch.chdir(tmp_path)
    config = str(ROOT_CONFIGS / "synthetic" / "gru.yaml")
    quick = [
        "--trainer.max_epochs",
        "1",
        "--trainer.limit_train_batches",
        "1",
        "--trainer.limit_val_batches",
        "1",
        "--trainer.enable_progress_bar",
        "false",
        *SMALL_SYNTHETIC,
    ]
    assert main(["fit", "--config", config, *quick]) == 0
    ckpt_dir = tmp_path / "runs" / "synthetic" / "gru" / "version_0" / "checkpoints"
    assert not list(ckpt_dir.glob("*.tmp*"))  # no temporary file left behind
    import torch

    assert "RNGStateCheckpoint" in torch.load(ckpt_dir / "last.ckpt", weights_only=True)["callbacks"]
    best = ckpt_dir / "best.ckpt"
    best.write_bytes(best.read_bytes()[:-100])
    with pytest.raises(CorruptFileError, match="best.ckpt"):
        main(["test", "--config", config, "--ckpt_path", str(best), *quick])


def test_a_missing_checkpoint_is_reported_before_any_data_is_generated(tmp_path, monkeypatch, capsys):
    import zipfile

    monkeypatch.chdir(tmp_path)
    config = str(ROOT_CONFIGS / "synthetic" / "gru.yaml")
    assert main(["test", "--config", config, "--ckpt_path", "nothere.ckpt"]) == 2
    out = capsys.readouterr()
    assert "error: --ckpt_path nothere.ckpt: no such checkpoint file" in out.err
    assert "synthetic test" not in out.err + out.out  # no scene was generated
    assert not list(tmp_path.iterdir())
    # neither --config nor a checkpoint: the message says what to give
    assert main(["test"]) == 2
    assert "test needs --config FILE" in capsys.readouterr().err
    # a checkpoint outside any run folder, without --config: no config to reuse, said so
    with zipfile.ZipFile(tmp_path / "loose.ckpt", "w") as archive:
        archive.writestr("data.pkl", b"")
    assert main(["test", "--ckpt_path", "loose.ckpt"]) == 2
    assert "no --config given, and no config.yaml beside loose.ckpt" in capsys.readouterr().err


def test_option_abbreviations_are_rejected(capsys):
    config = str(ROOT_CONFIGS / "synthetic" / "gru.yaml")
    with pytest.raises(SystemExit) as info:
        main(["fit", "--config", config, "--trainer.max_epoch", "1"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.splitlines()[0].startswith("error:") and "--trainer.max_epoch" in err
    assert len(err.splitlines()) <= 4  # the message first and one short usage line, not ~45 lines of options


def test_top_level_help_lists_every_tool_without_importing_lightning():
    import subprocess
    import sys

    code = (
        "import sys; from causaltraj.cli import main, TOOLS, TOOL_HELP; main(['--help']); "
        "assert set(TOOLS) == set(TOOL_HELP); "
        "assert 'lightning' not in sys.modules and 'torch' not in sys.modules, sorted(sys.modules)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    assert all(name in proc.stdout for name in TOOLS) and "fit" in proc.stdout
    assert main(["fitt"]) == 2  # an unknown subcommand: one line, without importing Lightning
