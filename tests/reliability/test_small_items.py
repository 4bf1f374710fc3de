"""Smaller integrity items: the collate caps are reported once per run; ETH/UCY's empty split names
the files read and a comma-separated file is called a wrong delimiter; a run resumed from another
folder never validates that folder's best checkpoint as its own; origins are float64 from every reader
through collate and ``to_global`` (float32 rounds 1e6 m to 0.0625 m)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from causaltraj.baselines import ConstantVelocity
from causaltraj.cli import main
from causaltraj.data.batch import MAX_NEIGHBOURS, collate_samples
from causaltraj.data.datamodule import TrajectoryDataModule
from causaltraj.data.ethucy import EthUcyDataModule, EthUcyFormatError, read_ethucy_file
from causaltraj.tasks import TrajectoryTask
from tests.data.test_batch import make_sample
from tests.quick_fit import quick_fit_args
from tests.reliability.cli_runs import CONFIGS

sys.path.insert(0, str(Path(__file__).parents[1] / "data"))
import apolloscape_fixture as af  # noqa: E402
import ethucy_fixture as ef  # noqa: E402
import ngsim_fixture as nf  # noqa: E402

GRU = str(CONFIGS / "gru.yaml")
QUICK = quick_fit_args(32, 16, 16, val_batches=1)


class _Crowded(TrajectoryDataModule):
    """8 scenes, every other one with 300 neighbours (over the 256 cap)."""

    def build_dataset(self, split):
        return [make_sample(300 if i % 2 else 2, None, sid=f"s{i}") for i in range(8)]


def test_collate_caps_are_counted_and_logged_once_per_run(monkeypatch):
    import lightning.pytorch as pl

    import causaltraj.data.datamodule as dm_module

    batch = collate_samples([make_sample(300, None, sid="a"), make_sample(2, None, sid="b")])
    assert batch.capped == (1, 0, 0) and batch.neighbour_history.shape[1] == MAX_NEIGHBOURS
    messages: list[str] = []
    monkeypatch.setattr(dm_module, "rank_zero_info", messages.append)
    dm = _Crowded(batch_size=3)
    task = TrajectoryTask(ConstantVelocity(future_steps=6), eval_modes=(1,))
    for _ in range(2):  # two runs: one summary each, counts restarted
        pl.Trainer(
            accelerator="cpu",
            logger=False,
            enable_progress_bar=False,
            enable_checkpointing=False,
            enable_model_summary=False,
        ).test(task, datamodule=dm, verbose=False)
    summaries = [m for m in messages if "collate caps" in m]
    assert len(summaries) == 2 and all("of 8 scenes" in m and "4 over 256 neighbours" in m for m in summaries)


def test_ethucy_empty_split_names_the_files_read(tmp_path):
    root = ef.write_layout(tmp_path / "ethucy")
    short = root / "eth" / "test" / "fixture_test.txt"
    short.write_text("\n".join(short.read_text().splitlines()[:30]) + "\n")  # 10 frames: no 20-frame window
    with pytest.raises(
        ValueError,
        match=rf"split 'test' has 0 samples.*read {short}; a sample needs a pedestrian "
        r"present in all 20 frames",
    ):
        EthUcyDataModule(root=str(root), scene="eth").setup("test")


def test_ethucy_comma_separated_file_is_a_wrong_delimiter_not_a_truncated_row(tmp_path):
    path = tmp_path / "commas.txt"
    path.write_text("\n".join(r.replace("\t", ",") for r in ef.scene_rows()) + "\n")
    with pytest.raises(
        EthUcyFormatError,
        match=r"commas.txt:1: wrong delimiter: the row is separated by ',', "
        r"but ETH/UCY files are separated by whitespace",
    ) as err:
        read_ethucy_file(path)
    assert "truncated" not in str(err.value)


def test_a_run_resumed_from_another_folder_does_not_validate_that_folders_best(tmp_path, monkeypatch, capsys):
    import causaltraj.trainer_cli as trainer_cli

    first, second = tmp_path / "a", tmp_path / "b"
    first.mkdir()
    second.mkdir()
    monkeypatch.chdir(first)
    assert main(["fit", "--config", GRU, *QUICK]) == 0
    capsys.readouterr()
    other = first / "runs" / "synthetic" / "gru" / "version_0" / "checkpoints"
    messages: list[str] = []
    monkeypatch.setattr(trainer_cli, "rank_zero_info", messages.append)
    monkeypatch.chdir(second)
    # the same max_epochs: nothing left to train, so this run saves no checkpoint of its own
    assert main(["fit", "--config", GRU, "--ckpt_path", str(other / "last.ckpt"), *QUICK]) == 0
    assert "val/minADE_5" not in capsys.readouterr().out  # no table of the other folder's best.ckpt
    assert not any("best checkpoint:" in m for m in messages)
    assert any("no final table" in m and str(other / "best.ckpt") in m for m in messages), messages


# ------------------------------------------------------------------------------------------- origins
def _apolloscape_far_away(path: Path, offset: float) -> Path:
    rows = []
    for r in af.sequence_rows():
        f = r.split()
        f[3], f[4] = f"{float(f[3]) + offset:.3f}", f"{float(f[4]) + offset:.3f}"
        rows.append(" ".join(f))
    path.write_text("\n".join(rows) + "\n")
    return path


def test_origins_keep_float64_precision_far_from_the_dataset_origin(tmp_path):
    from causaltraj.data.apolloscape import ApolloScapeDataset, read_sequence_file

    offset = 1_000_000.07  # not a float32 value: float32 rounds it by up to 0.03 m
    seq = read_sequence_file(_apolloscape_far_away(tmp_path / "far.txt", offset))
    ds = ApolloScapeDataset([seq])
    sample = ds[0]
    assert sample.origin.dtype == torch.float64
    batch = collate_samples([sample], require_future=True)
    assert batch.origin.dtype == torch.float64
    target = int(np.searchsorted(seq.object_ids, int(sample.sample_id.split("object=")[1].split(":")[0])))
    last = int(sample.sample_id.split("frame=")[1].split(":")[0]) - int(seq.frame_ids[0])
    np.testing.assert_array_equal(batch.origin[0].numpy(), seq.xy[target, last])  # bit for bit
    # a future point back in the global frame is within 1e-5 m of the file's value (float32: 0.03 m)
    back = batch.to_global(batch.future)[0, 0].numpy()
    np.testing.assert_allclose(back, seq.xy[target, last + 1], atol=1e-5, rtol=0)
    assert abs(back[0] - offset) < 100


def _nuscenes_dataset(tmp_path):
    spec = importlib.util.spec_from_file_location(
        "nuscenes_fixture", Path(__file__).parents[1] / "data" / "nuscenes_fixture.py"
    )
    fx = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("nuscenes_fixture", fx)
    spec.loader.exec_module(fx)
    from causaltraj.data.nuscenes.datamodule import NuScenesDataModule

    dm = NuScenesDataModule(
        str(fx.write_nuscenes_fixture(tmp_path / "ns")), fx.VERSION, cache_dir=str(tmp_path / "cache"), batch_size=4
    )
    dm.setup("test")
    return dm.datasets["test"]


def test_every_reader_gives_float64_origins(tmp_path):
    from causaltraj.data.apolloscape import ApolloScapeDataset, read_sequence_file
    from causaltraj.data.ethucy import EthUcyDataset
    from causaltraj.data.highway.datamodule import NgsimDataModule
    from causaltraj.data.synthetic import SyntheticConfig, SyntheticTrajectoryDataset, generate_scenes

    ngsim = NgsimDataModule(files=[str(nf.write_csv(tmp_path / "t.csv"))], map_source="none")
    ngsim.setup("test")
    datasets = {
        "apolloscape": ApolloScapeDataset([read_sequence_file(af.write_sequence(tmp_path / "a.txt"))]),
        "ethucy": EthUcyDataset([read_ethucy_file(ef.write_scene(tmp_path / "e.txt"))]),
        "highway": ngsim.datasets["test"],
        "nuscenes": _nuscenes_dataset(tmp_path),
        "synthetic": SyntheticTrajectoryDataset(generate_scenes(4, "source", seed=1, config=SyntheticConfig()), "test"),
    }
    for name, ds in datasets.items():
        assert ds[0].origin.dtype == torch.float64, name
        assert collate_samples([ds[0], ds[1]]).origin.dtype == torch.float64, name
