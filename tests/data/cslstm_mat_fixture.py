"""CS-LSTM ``.mat`` files (``TrainSet.mat``, ``ValSet.mat``, ``TestSet.mat``) in the published layout,
MATLAB v5 (scipy.io.savemat) or v7.3 (HDF5 with MATLAB's 512-byte header, column-major arrays, a
``#refs#`` group for the cell array), generated (never copied) from the vehicles of
:mod:`ngsim_fixture` (dataset id 1, feet, 10 Hz).

* ``traj``: one row per (vehicle, frame) for frames 40, 50, …, 140 of vehicles 1–9 (vehicle 10 is
  only in ``tracks``), columns ds, veh, frame, x, y, lane, lateral (1 keep, 2 left, 3 right),
  longitudinal (1 normal, 2 brake), 39 grid cells (neighbour vehicle id or 0). Labels and grid are
  computed here by direct loops (an independent re-statement of the CS-LSTM rules, not the
  library's vectorised builder): vehicle 2 is *right* at frames 31…110, vehicle 3 *left* at
  51…130, brake by :func:`ngsim_fixture.expected_brake`.
* ``tracks``: a 1 × 10 cell array; cell {1, v} = 3 × T (frame; x; y) of vehicle v.
* split as CS-LSTM by vehicle id (max 10): train ≤ 7, val 8, test 9.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import ngsim_fixture

FRAMES = range(40, 141, 10)
MATLAB_HEADER = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Sat Dec 12 00:00:00 2026 HDF5 schema 1.00 ."


def vehicle_tracks() -> dict[int, dict[str, np.ndarray]]:
    """First track of each vehicle id 1–10 (feet)."""
    out: dict[int, dict[str, np.ndarray]] = {}
    for tr in ngsim_fixture.tracks():
        out.setdefault(tr["vid"], tr)
    return out


def traj_rows() -> np.ndarray:
    """``traj`` of every fixture row (N × 47), labels and grid by plain loops."""
    trs = vehicle_tracks()
    rows = []
    for vid in range(1, 10):
        tr = trs[vid]
        for frame in FRAMES:
            i = int(np.flatnonzero(tr["frame"] == frame)[0])
            lane = int(tr["lane"][i])
            lo, hi = max(0, i - 40), min(len(tr["frame"]) - 1, i + 40)
            if tr["lane"][hi] > lane or lane > tr["lane"][lo]:
                lat = 3
            elif tr["lane"][hi] < lane or lane < tr["lane"][lo]:
                lat = 2
            else:
                lat = 1
            lon = 2 if ngsim_fixture.expected_brake(tr["y"], i) else 1
            grid = np.zeros(39)
            for other, ot in trs.items():
                if other == vid or frame not in ot["frame"]:
                    continue
                j = int(np.flatnonzero(ot["frame"] == frame)[0])
                dy, dl = ot["y"][j] - tr["y"][i], int(ot["lane"][j]) - lane
                if abs(dy) < 90 and abs(dl) <= 1:
                    cell = (dl + 1) * 13 + int(np.floor(dy / 15 + 6.5))
                    if cell != 19:
                        grid[cell] = other
            rows.append([1, vid, frame, tr["x"][i], tr["y"][i], lane, lat, lon, *grid])
    return np.array(rows, dtype=np.float64)


def tracks_cell() -> list[np.ndarray]:
    trs = vehicle_tracks()
    return [np.stack([trs[v]["frame"].astype(float), trs[v]["x"], trs[v]["y"]]) for v in range(1, 11)]


def _split(traj: np.ndarray) -> dict[str, np.ndarray]:
    vid = traj[:, 1]
    return {"TrainSet": traj[vid <= 7], "ValSet": traj[vid == 8], "TestSet": traj[vid >= 9]}


def write_v5(directory: Path) -> list[Path]:
    import scipy.io

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    cells = np.empty((1, 10), dtype=object)
    for v, t in enumerate(tracks_cell()):
        cells[0, v] = t
    out = []
    for name, traj in _split(traj_rows()).items():
        scipy.io.savemat(directory / f"{name}.mat", {"traj": traj, "tracks": cells})
        out.append(directory / f"{name}.mat")
    return out


def write_v73(directory: Path) -> list[Path]:
    import h5py

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    out = []
    for name, traj in _split(traj_rows()).items():
        path = directory / f"{name}.mat"
        with h5py.File(path, "w", userblock_size=512) as f:
            d = f.create_dataset("traj", data=traj.T)  # MATLAB N × 47, column-major
            d.attrs["MATLAB_class"] = np.bytes_("double")
            refs = f.create_group("#refs#")
            ref_array = np.empty((10, 1), dtype=h5py.ref_dtype)  # MATLAB 1 × 10 cell, transposed
            for v, t in enumerate(tracks_cell()):
                cell = refs.create_dataset(f"c{v}", data=t.T)
                cell.attrs["MATLAB_class"] = np.bytes_("double")
                ref_array[v, 0] = cell.ref
            c = f.create_dataset("tracks", data=ref_array)
            c.attrs["MATLAB_class"] = np.bytes_("cell")
        with open(path, "r+b") as fh:
            fh.write(MATLAB_HEADER.ljust(116) + b"\x00" * 8 + b"\x00\x02IM")
        out.append(path)
    return out


def cli_fixture(directory: Path) -> list[str]:
    """For tests/test_cli.py (MoCAD configs): v7.3 Train/Val/Test files in ``directory``."""
    paths = write_v73(Path(directory))
    return ["--data.files", json.dumps([str(p) for p in paths]), "--data.batch_size", "16"]
