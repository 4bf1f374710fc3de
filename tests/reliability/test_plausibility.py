"""Inputs that would poison metrics are refused where they enter: a coordinate that makes an object
jump faster than the reader's ``max_speed`` (m/s) is an error naming file, line and object, and a
tidy highway table without a units column is read only when its unit is declared."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from causaltraj.data.apolloscape import (
    ApolloScapeDataModule,
    ApolloScapeFormatError,
    read_prediction_sequences,
    read_sequence_file,
)
from causaltraj.data.ethucy import EthUcyDataModule, EthUcyFormatError, read_ethucy_file
from causaltraj.data.highway.datamodule import NgsimDataModule
from causaltraj.data.highway.ngsim import read_ngsim, read_ngsim_csv, read_tidy_table
from causaltraj.data.highway.preprocess import main as preprocess
from causaltraj.data.highway.recording import FEET, HighwayFormatError

sys.path.insert(0, str(Path(__file__).parents[1] / "data"))
import apolloscape_fixture as af  # noqa: E402
import ethucy_fixture as ef  # noqa: E402
import ngsim_fixture as nf  # noqa: E402


def _poison(rows: list[str], index: int, column: int, value: str) -> list[str]:
    fields = rows[index].split()
    fields[column] = value
    return [*rows[:index], " ".join(fields), *rows[index + 1 :]]


def test_a_1e7_apolloscape_coordinate_is_an_error_naming_file_line_and_object(tmp_path):
    rows = af.sequence_rows()
    index = next(i for i, r in enumerate(rows) if r.split()[:2] == ["7", "1"])  # vehicle 1 at frame 7
    path = tmp_path / "poisoned.txt"
    path.write_text("\n".join(_poison(rows, index, 3, "10000000.0")) + "\n")
    with pytest.raises(
        ApolloScapeFormatError,
        match=rf"poisoned.txt:{index + 1}: object 1 moves 2e\+07 m/s between frame 6 .* max_speed = 200",
    ):
        read_sequence_file(path)
    # through the datamodule (what fit/test read), and for the prediction file
    root = tmp_path / "train"
    af.write_sequence(root / "a.txt")
    (root / "b.txt").write_text(path.read_text())
    with pytest.raises(ApolloScapeFormatError, match="b.txt"):
        ApolloScapeDataModule(root=str(root), test_files=["b.txt"], val_files=["a.txt"]).setup("test")
    pred = af.write_prediction_file(tmp_path / "pred.txt")
    lines = pred.read_text().splitlines()
    pred.write_text("\n".join(_poison(lines, 6, 4, "-1e7")) + "\n")  # object 10's y at frame 2
    with pytest.raises(ApolloScapeFormatError, match=r"pred.txt:7: object 10 moves"):
        read_prediction_sequences(pred)
    # the bound is configurable (None: no check), and the clean fixture passes the default
    assert read_sequence_file(path, max_speed=None).xy.max() == 1e7
    read_sequence_file(af.write_sequence(tmp_path / "clean.txt"))


def test_an_eth_ucy_jump_is_an_error_and_the_bound_is_a_datamodule_option(tmp_path):
    root = ef.write_layout(tmp_path / "ethucy")
    victim = root / "eth" / "test" / "fixture_test.txt"
    rows = victim.read_text().splitlines()
    rows[10] = "\t".join([*rows[10].split("\t")[:2], "40.00", rows[10].split("\t")[3]])  # +~37 m in 0.4 s
    victim.write_text("\n".join(rows) + "\n")
    ped = int(float(rows[10].split("\t")[1]))
    with pytest.raises(EthUcyFormatError, match=rf"fixture_test.txt:11: pedestrian {ped} moves .* max_speed = 12"):
        read_ethucy_file(victim)
    with pytest.raises(EthUcyFormatError, match="fixture_test.txt:11"):
        EthUcyDataModule(root=str(root), scene="eth").setup("test")
    EthUcyDataModule(root=str(root), scene="eth", max_speed=200.0).setup("test")


def test_a_highway_jump_is_an_error_naming_file_line_and_vehicle(tmp_path):
    csv_path = nf.write_csv(tmp_path / "t.csv")
    df = pd.read_csv(csv_path, encoding="utf-8-sig", thousands=",", dtype=str, keep_default_na=False)
    df.loc[5, "Local_Y"] = "1000000"
    bad = tmp_path / "jump.csv"
    df.to_csv(bad, index=False)
    vehicle = int(df.loc[5, "Vehicle_ID"])
    with pytest.raises(HighwayFormatError, match=rf"jump.csv:7: vehicle {vehicle} moves .* max_speed = 100"):
        read_ngsim_csv(bad)
    assert read_ngsim_csv(bad, max_speed=None)
    assert _preprocess_ngsim(bad, tmp_path / "c") == 2
    assert _preprocess_ngsim(bad, tmp_path / "c", "--max-speed", "none") == 0


def _preprocess_ngsim(source: Path, output: Path, *flags: str) -> int:
    """Exit status of ``causaltraj data preprocess`` on one NGSIM file (one worker, no progress bar)."""
    args = ["--dataset", "ngsim", "--input", str(source), "--output", str(output), "--no-progress", "--workers", "1"]
    return preprocess([*args, *flags])


def _tidy(path: Path, feet: bool, units_column: str | None = None) -> Path:
    """A tidy table of one vehicle at 20 m/s (10 Hz), positions in feet or metres."""
    frames = np.arange(1, 51)
    lon = 2.0 * frames / (FEET if feet else 1.0)
    table = {"vehicle_id": 7, "frame_id": frames, "local_x": 6.0, "local_y": lon, "lane_id": 2}
    if units_column is not None:
        table["units"] = units_column
    pd.DataFrame(table).to_csv(path, index=False)
    return path


def test_a_tidy_table_without_a_units_column_needs_units(tmp_path):
    feet = _tidy(tmp_path / "feet.csv", feet=True)
    with pytest.raises(HighwayFormatError, match=r"feet.csv: the table has no units column.*units='ft'"):
        read_ngsim(feet)
    rec = read_ngsim(feet, units="ft")[0]
    np.testing.assert_allclose(np.diff(rec.lon), 2.0)  # 20 m/s at 10 Hz, in metres
    declared = _tidy(tmp_path / "declared.csv", feet=True, units_column="feet")
    np.testing.assert_allclose(np.diff(read_tidy_table(declared).lon), 2.0)
    with pytest.raises(HighwayFormatError, match="says 'feet'"):
        read_tidy_table(declared, units="m")
    # the datamodule option, and the preprocessing flag
    with pytest.raises(HighwayFormatError, match="no units column"):
        NgsimDataModule(files=[str(feet)], map_source="none").samples()
    samples = NgsimDataModule(files=[str(feet)], map_source="none", units="ft").samples()
    assert samples.num_samples > 0
    assert _preprocess_ngsim(feet, tmp_path / "c") == 2
    assert _preprocess_ngsim(feet, tmp_path / "c", "--units", "ft") == 0
