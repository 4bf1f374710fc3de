"""NGSIM readers and the highway sample builder on the generated official-layout fixture, and the
readers on the real Peachtree rows and the I-80 parquet of the shared data folder
(``CAUSALTRAJ_SHARED_DATA``; skipped when absent)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from causaltraj.data.batch import LateralManeuver, LongitudinalManeuver
from causaltraj.data.highway.ngsim import (
    TXT_COLUMNS,
    read_ngsim,
    read_ngsim_csv,
    read_ngsim_txt,
    read_tidy_table,
)
from causaltraj.data.highway.recording import FEET, HighwayFormatError
from causaltraj.data.highway.roadway_geometry import read_roadway_geometry
from causaltraj.data.highway.samples import build_samples

sys.path.insert(0, str(Path(__file__).parents[1]))  # the fixture generators in tests/data/
import ngsim_fixture as nf

SHARED = (
    Path(os.environ.get("CAUSALTRAJ_SHARED_DATA", Path(__file__).resolve().parents[4] / "shared" / "data")) / "ngsim"
)


@pytest.fixture()
def csv_path(tmp_path) -> Path:
    return nf.write_csv(tmp_path / "trajectories-0750am-0805am.csv")


@pytest.fixture()
def samples(csv_path):
    rec = read_ngsim_csv(csv_path)[0]
    return rec, build_samples(rec)


def _of(rec, s, vid: int) -> tuple[np.ndarray, np.ndarray]:
    sel = rec.vehicle_id[s.target] == vid
    return np.flatnonzero(sel), rec.frame[s.target][sel]


def test_csv_units_tracks_and_order(csv_path):
    rec = read_ngsim_csv(csv_path)[0]
    assert len(rec) == sum(len(t["frame"]) for t in nf.tracks())
    # vehicle 10 twice (reused id, other Total_Frames): two tracks; vehicle 1's "1,050" parsed
    assert len(np.unique(rec.track[rec.vehicle_id == 10])) == 2
    assert int((rec.vehicle_id == 1).sum()) == 1050
    i = np.flatnonzero((rec.vehicle_id == 4) & (rec.frame == 100))[0]
    assert rec.lat[i] == pytest.approx(nf.lane_x(5) * 0.3048)
    assert rec.lon[i] == pytest.approx((474 + 3.0 * 20) * 0.3048, abs=1e-6)
    assert (np.diff(rec.frame)[rec.track[1:] == rec.track[:-1]] > 0).all()


def test_lateral_labels_of_hand_made_lane_changes(samples):
    rec, s = samples
    idx, frames = _of(rec, s, 2)  # lane 2 -> 3 at frame 71: right within ±40 frames (±4 s)
    right = (frames >= 31) & (frames <= 110)
    assert (s.lateral[idx][right] == LateralManeuver.RIGHT).all() and right.sum() == 40
    assert (s.lateral[idx][~right] == LateralManeuver.STRAIGHT).all()
    idx, frames = _of(rec, s, 3)  # lane 4 -> 3 at frame 91: left
    left = (frames >= 51) & (frames <= 130)
    assert (s.lateral[idx][left] == LateralManeuver.LEFT).all() and left.sum() == 40
    assert (s.lateral[idx][~left] == LateralManeuver.STRAIGHT).all()
    idx, _ = _of(rec, s, 1)
    assert (s.lateral[idx] == LateralManeuver.STRAIGHT).all()


def test_brake_label_matches_the_speed_ratio_rule(samples):
    rec, s = samples
    track = next(t for t in nf.tracks() if t["vid"] == 4)
    idx, frames = _of(rec, s, 4)
    expected = [nf.expected_brake(track["y"], int(f) - 1) for f in frames]
    assert s.longitudinal[idx].tolist() == [int(e) for e in expected]
    assert any(expected) and not all(expected)
    assert s.longitudinal[idx][frames == 80] == LongitudinalManeuver.BRAKE


def test_grid_cells_history_and_future(samples):
    rec, s = samples
    idx, frames = _of(rec, s, 1)
    k = int(idx[frames == 42][0])
    cells = s.neighbour_cell[s.neighbour_offsets[k] : s.neighbour_offsets[k + 1]]
    nbr_rows = s.neighbour_history[s.neighbour_offsets[k] : s.neighbour_offsets[k + 1], -1]
    # vehicle 5 (left lane, +30 ft) cell 8; vehicle 6 (own lane, -45 ft) 16; vehicle 2 (own lane, +26 ft) 21
    assert dict(zip(rec.vehicle_id[nbr_rows].tolist(), cells.tolist())) == {5: 8, 6: 16, 2: 21}
    # 16 history steps and 25 future steps, 2 frames (0.2 s) apart
    assert rec.frame[s.history[k]].tolist() == list(range(12, 43, 2))
    assert rec.frame[s.future[k]].tolist() == list(range(44, 93, 2))
    dx = rec.lon[s.future[k]] - rec.lon[s.target[k]]
    np.testing.assert_allclose(dx, 12 * FEET * np.arange(1, 26), atol=1e-6)


def test_split_by_vehicle_id(samples):
    rec, s = samples
    vid = rec.vehicle_id[s.target]
    assert set(vid[s.split == 0]) == set(range(1, 8))  # <= round(0.7 * 10)
    assert set(vid[s.split == 1]) == {8} and set(vid[s.split == 2]) == {9, 10}


def test_targets_need_three_seconds_of_history(samples):
    rec, s = samples
    assert (s.history >= 0).all()  # the fixture has no frame gaps
    assert rec.frame[s.target].min() == 32  # first even frame with frame - 30 observed (tracks start at 1)
    assert (rec.frame[s.target] % 2 == 0).all()


def test_geometry_file_aligned_into_the_road_frame(csv_path, tmp_path):
    geo = nf.write_geometry(tmp_path / "centerlines.txt")
    rec = read_ngsim_csv(csv_path, geometry=geo)[0]
    lat = np.where(rec.polyline_mask, rec.polylines[..., 0], np.nan)
    np.testing.assert_allclose(np.nanmean(lat, 1), nf.lane_x(np.arange(1, 6)) * FEET, atol=1e-3)
    np.testing.assert_allclose(np.nanstd(lat, 1), 0, atol=1e-3)
    lon = rec.polylines[0, rec.polyline_mask[0], 1]
    assert lon[0] == pytest.approx(-200 * FEET, abs=1e-3) and np.diff(lon).max() <= 5.0 + 1e-6


def test_whitespace_txt_reads_like_the_csv(csv_path, tmp_path):
    df = pd.read_csv(csv_path, encoding="utf-8-sig", thousands=",")
    txt = tmp_path / "trajectories-0400-0415.txt"
    df = df.rename(columns={"v_length": "v_Length", "Space_Headway": "Space_Hdwy", "Time_Headway": "Time_Hdwy"})
    np.savetxt(txt, df[list(TXT_COLUMNS)].to_numpy(float), fmt="%.3f")
    a, b = read_ngsim_csv(csv_path)[0], read_ngsim_txt(txt)
    for name in ("vehicle_id", "frame", "lane"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_allclose(a.lon, b.lon, atol=1e-9)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda lines: [lines[0].replace("Lane_ID", "Lane")] + lines[1:], r":1: missing column\(s\) \['Lane_ID'\]"),
        (lambda lines: lines[:5] + [lines[5].rsplit(",", 3)[0]] + lines[6:], r":6: truncated row: 22 of 25"),
        (
            lambda lines: (
                lines[:7] + [",".join(lines[7].split(",")[:5] + ["NaN"] + lines[7].split(",")[6:])] + lines[8:]
            ),
            r":8: column 'Local_Y' is not a finite number",
        ),
        (lambda lines: lines + [lines[1]], r"non-monotonic frames: vehicle 1 has frame 1 twice"),
    ],
)
def test_malformed_csv_names_file_and_line(csv_path, edit, message):
    lines = csv_path.read_bytes().decode("utf-8-sig").split("\r\n")[:-1]
    bad = csv_path.with_name("bad.csv")
    bad.write_text("\r\n".join(edit(lines)) + "\r\n", encoding="utf-8-sig")
    with pytest.raises(HighwayFormatError, match=rf"bad\.csv.*{message}" if message.startswith(":") else message):
        read_ngsim_csv(bad)


def test_tidy_table_errors(tmp_path):
    path = tmp_path / "t.csv"
    pd.DataFrame(
        {"vehicle_id": [1, 1], "frame_id": [1, 2], "local_x": [1.0, np.nan], "local_y": [0, 1], "lane_id": [1, 1]}
    ).to_csv(path, index=False)
    with pytest.raises(HighwayFormatError, match=r"t\.csv:3: .*'local_x'"):
        read_tidy_table(path)


# ------------------------------------------------------------------------------------ real data
def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"shared NGSIM data not found at {path}")
    return path


def test_real_peachtree_raw_rows():
    path = _need(SHARED / "peachtree_raw_sample" / "ngsim_first_10000.csv")
    recordings = read_ngsim(path)
    raw = pd.read_csv(path, encoding="utf-8-sig", thousands=",")
    # the sample spans two 15-minute periods (Global_Time − 100 ms · Frame_ID takes two values):
    # one recording each, so vehicles of different periods are never neighbours
    period = np.round((raw.Global_Time - 100 * raw.Frame_ID) / 1000).astype(int)
    assert len(recordings) == period.nunique() == 2
    assert sorted(len(r) for r in recordings) == sorted(period.value_counts().tolist())
    assert sum(len(r) for r in recordings) == len(raw) == 10000
    rec = max(recordings, key=len)
    part = raw[period == period.value_counts().idxmax()]
    # vehicle ids are reused: (Vehicle_ID, Total_Frames) keys the tracks, so no frame repeats
    assert len(np.unique(rec.track)) == len(part.groupby(["Vehicle_ID", "Total_Frames"]))
    assert rec.lon.max() == pytest.approx(part.Local_Y.max() * 0.3048)
    s = build_samples(rec)
    assert s.num_samples > 1000 and (s.history >= 0).all()
    # the history of each target is 3 s of its own track
    assert (rec.track[s.history] == rec.track[s.target][:, None]).all()
    assert (rec.frame[s.target][:, None] - rec.frame[s.history] == np.arange(30, -1, -2)).all()


def test_real_i80_parquet():
    path = _need(SHARED / "i80_emd_reconstructed_carfollowing" / "df.parquet")
    rec = read_ngsim(path, units="m")[0]  # the table has no units column; its source says metres
    df = pd.read_parquet(path)
    assert len(rec) == len(df) and len(np.unique(rec.vehicle_id)) == 142
    assert set(np.unique(rec.lane)) <= {1, 2, 3}
    s = build_samples(rec)
    # independent count: rows on even frames whose vehicle has the frame 30 earlier and any of the 25 future steps
    key = set(zip(df.vehicle_id.astype(int), df.frame_id.astype(int)))
    expected = sum(
        1 for v, f in key if f % 2 == 0 and (v, f - 30) in key and any((v, f + 2 * k) in key for k in range(1, 26))
    )
    assert s.num_samples == expected


def test_real_roadway_geometry_files():
    folder = _need(SHARED / "roadway_geometry")
    centre = read_roadway_geometry(folder / "centerlines80.txt")
    assert list(centre)[:2] == ["centerline4", "centerline5"] and len(centre) == 8
    assert centre["centerline4"].shape == (626, 2)
    np.testing.assert_allclose(centre["centerline4"][0], [6042906.062733, 2132814.069131])
    bounds = read_roadway_geometry(folder / "boundaries101.txt")
    assert list(bounds) == [f"BOUNDARY {k}" for k in range(1, 13)] and bounds["BOUNDARY 1"].shape == (12, 2)
    for name in ("centerlines101.txt", "boundaries80.txt"):
        lines = read_roadway_geometry(folder / name)
        assert all(np.isfinite(p).all() and len(p) >= 2 for p in lines.values())


def test_geometry_block_with_too_few_points(tmp_path):
    path = tmp_path / "g.txt"
    path.write_text("CENTERLINES\n1\nCENTERLINE\nlane1\n3\n 1.0 2.0\n 3.0 4.0\nCENTERLINE\n")
    with pytest.raises(HighwayFormatError, match=r"g\.txt:8: expected 'X Y', got 'CENTERLINE'"):
        read_roadway_geometry(path)


def test_geometry_of_another_road_is_an_error_not_an_empty_map():
    rows = _need(SHARED / "peachtree_raw_sample" / "ngsim_first_10000.csv")
    geometry = _need(SHARED / "roadway_geometry" / "centerlines101.txt")
    with pytest.raises(HighwayFormatError, match="another road"):
        read_ngsim_csv(rows, geometry=geometry)
