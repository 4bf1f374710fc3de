"""ETH/UCY pedestrians: reader of the ``frame ped_id x y`` files, windowed dataset and datamodule.

Format (the standard leave-one-scene-out layout of Social-GAN / Trajectron++): one row per
pedestrian and frame, tab-separated (any whitespace is accepted) ``frame ped_id x y`` in metres;
2.5 Hz, raw frame ids step by ``frame_step`` (10).

Samples follow the standard protocol: a window is 8 observed + 12 future frames starting at every
frame id of a file; a pedestrian is a target in a window when it is present in all 20 frames of the
window. Neighbours are the other pedestrians observed in at least one observed frame, with masks.
No map, no agent size or heading: agent features are the canonical six (x, y, vx, vy, ax, ay,
dt = 0.4 s), every agent is a pedestrian.

Target frame: origin = last observed position; heading = direction of the observed motion (last
observed position minus the first) when it is ≥ ``MIN_MOTION`` m, else 0 (the file's own axes).

Splits: ``<root>/<scene>/{train,val,test}/*.txt`` for scene ∈ eth, hotel, univ, zara1, zara2
(leave one scene out: train on the other scenes, select on ``val``, test on the held-out scene).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from lightning.pytorch.utilities import rank_zero_info
from torch.utils.data import Dataset

from causaltraj.data.batch import (
    AgentType,
    TrajectorySample,
    agent_features_from_positions,
    to_target_frame,
)
from causaltraj.data.check import data_not_found
from causaltraj.data.datamodule import Split, TrajectoryDataModule
from causaltraj.data.neighbours import nearest_rows
from causaltraj.data.plausibility import MAX_SPEED, check_dense_speeds
from causaltraj.data.text_table import read_table

COLUMNS: tuple[str, ...] = ("frame", "ped_id", "x", "y")
SCENES: tuple[str, ...] = ("eth", "hotel", "univ", "zara1", "zara2")
DT = 0.4  # seconds per step (2.5 Hz)
MIN_MOTION = 0.2  # m of observed displacement needed to take the frame heading from the motion


class EthUcyFormatError(ValueError):
    """A file breaks the ETH/UCY ``frame ped_id x y`` format; the message names the file and line."""


@dataclass
class EthUcySequence:
    """One file as dense arrays: ``frame_ids`` F (raw ids, ``frame_step`` apart), ``ped_ids`` P,
    ``xy`` P × F × 2, ``present`` P × F bool, ``lines`` P × F (1-based source line, 0 = absent)."""

    name: str
    frame_ids: np.ndarray
    ped_ids: np.ndarray
    xy: np.ndarray
    present: np.ndarray
    lines: np.ndarray


def read_ethucy_file(
    path: str | Path, frame_step: int = 10, max_speed: float | None = MAX_SPEED["ethucy"]
) -> EthUcySequence:
    """Read and validate one file. Errors (naming file and line): empty file, missing/extra columns,
    non-numeric or NaN values, non-integer ids, a frame id off the ``frame_step`` grid, a pedestrian
    twice in one frame, a pedestrian moving faster than ``max_speed`` m/s between two of its
    frames (:mod:`causaltraj.data.plausibility`; ``None``: no check)."""
    rows, lines = read_table(path, COLUMNS, kind="ETH/UCY", error=EthUcyFormatError)

    def fail(mask: np.ndarray, msg: str) -> None:
        if mask.any():
            i = int(np.argmax(mask))
            raise EthUcyFormatError(f"{path}:{lines[i]}: {msg} (row {rows[i].tolist()})")

    fail((rows[:, :2] != np.round(rows[:, :2])).any(1), "frame and ped_id must be integers")
    frames = rows[:, 0].astype(np.int64)
    f0 = int(frames.min())
    fail((frames - f0) % frame_step != 0, f"frame id is not on the {frame_step}-frame grid starting at {f0}")
    idx = (frames - f0) // frame_step
    ped_ids, ped = np.unique(rows[:, 1].astype(np.int64), return_inverse=True)
    n_frames = int(idx.max()) + 1
    key = idx * len(ped_ids) + ped
    order = np.argsort(key, kind="stable")
    dup = np.zeros(len(key), dtype=bool)
    dup[order[1:]] = key[order[1:]] == key[order[:-1]]
    fail(dup, "ped_id appears twice in the same frame")
    xy = np.zeros((len(ped_ids), n_frames, 2), dtype=np.float64)
    present = np.zeros((len(ped_ids), n_frames), dtype=bool)
    line_of = np.zeros((len(ped_ids), n_frames), dtype=np.int64)
    xy[ped, idx] = rows[:, 2:4]
    present[ped, idx] = True
    line_of[ped, idx] = lines
    check_dense_speeds(
        xy,
        present,
        line_of,
        ped_ids,
        f0 + frame_step * np.arange(n_frames),
        DT,
        max_speed,
        path,
        EthUcyFormatError,
        "pedestrian",
    )
    return EthUcySequence(Path(path).name, f0 + frame_step * np.arange(n_frames), ped_ids, xy, present, line_of)


class EthUcyDataset(Dataset):
    """Windows of ETH/UCY files as :class:`TrajectorySample`, built lazily per item.

    Args:
        sequences: parsed files.
        history_steps, future_steps: 8 and 12 in the standard protocol.
        window_stride: start a window at every this-many-th frame (1 = every frame).
        with_future: give ground truth (``False`` mimics inference; windows are the same).
        domain: the ``domain`` id of every sample.
        max_neighbours: keep only the nearest neighbours (at their last observed step); ``None`` = all.
    """

    def __init__(
        self,
        sequences: Sequence[EthUcySequence],
        history_steps: int = 8,
        future_steps: int = 12,
        window_stride: int = 1,
        with_future: bool = True,
        domain: int = 0,
        max_neighbours: int | None = None,
    ) -> None:
        if history_steps < 2 or future_steps < 1 or window_stride < 1:
            raise ValueError("history_steps must be >= 2, future_steps >= 1 and window_stride >= 1")
        self.sequences = list(sequences)
        self.h, self.t, self.with_future, self.domain = history_steps, future_steps, with_future, domain
        self.max_neighbours = max_neighbours
        self._tensors, index = [], []
        length = history_steps + future_steps
        for k, seq in enumerate(self.sequences):
            n_ped, n_frames = seq.present.shape
            self._tensors.append((torch.from_numpy(seq.xy), torch.from_numpy(seq.present)))
            if n_frames < length:
                continue
            starts = np.arange(0, n_frames - length + 1, window_stride)
            csum = np.concatenate([np.zeros((n_ped, 1), np.int64), seq.present.cumsum(1)], 1)
            full = (csum[:, starts + length] - csum[:, starts]) == length  # P × S: present in all frames
            s, p = np.nonzero(full.T)
            index.append(np.stack([np.full_like(p, k), starts[s], p], 1))
        self.index = np.concatenate(index) if index else np.zeros((0, 3), dtype=np.int64)

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> TrajectorySample:
        k, s, p = (int(v) for v in self.index[i])
        seq = self.sequences[k]
        xy_all, present_all = self._tensors[k]
        h, t = self.h, self.t
        window = present_all[:, s : s + h]
        others = window.any(1)
        others[p] = False
        rows = torch.cat([torch.tensor([p]), others.nonzero().flatten()])
        xy, mask = xy_all[rows, s : s + h], window[rows]
        origin = xy[0, -1]
        motion = xy[0, -1] - xy[0, 0]
        heading = torch.atan2(motion[1], motion[0]) if float(motion.norm()) >= MIN_MOTION else origin.new_zeros(())
        feats = agent_features_from_positions(to_target_frame(xy, origin, heading), mask, DT).float()
        if self.max_neighbours is not None and len(rows) - 1 > self.max_neighbours:
            keep = torch.cat([torch.tensor([0]), nearest_rows(feats[..., :2], mask, self.max_neighbours)])
            rows, feats, mask = rows[keep], feats[keep], mask[keep]
        future = future_mask = None
        if self.with_future:
            future = to_target_frame(xy_all[p, s + h : s + h + t], origin, heading).float()
            future_mask = torch.ones(t, dtype=torch.bool)
        last = s + h - 1
        sid = f"{seq.name}:{int(seq.lines[p, last])}:frame={int(seq.frame_ids[last])}:ped={int(seq.ped_ids[p])}"
        n_nb = len(rows) - 1
        return TrajectorySample(
            target_history=feats[0],
            target_history_mask=mask[0],
            neighbour_history=feats[1:],
            neighbour_history_mask=mask[1:],
            neighbour_type=torch.full((n_nb,), int(AgentType.PEDESTRIAN)),
            origin=origin.double(),
            heading=heading.float(),
            sample_id=sid,
            future=future,
            future_mask=future_mask,
            agent_type=int(AgentType.PEDESTRIAN),
            domain=self.domain,
        )


class EthUcyDataModule(TrajectoryDataModule):
    """ETH/UCY leave-one-scene-out.

    Args:
        root: folder holding ``eth/ hotel/ univ/ zara1/ zara2/``, each with ``train/ val/ test/``.
        scene: the held-out scene (its ``test/`` files are the test split).
        history_steps, future_steps: 8 / 12.
        frame_step: raw frame ids between two steps (10 at 2.5 Hz).
        window_stride: start a window at every this-many-th step for train/val/test (1 = all).
        max_neighbours: keep the nearest this-many neighbours per sample (``None``: all).
        max_speed: m/s; a file in which a pedestrian moves faster between two of its frames is an
            error naming file, line and pedestrian (default 12, :mod:`causaltraj.data.plausibility`;
            ``None``: no check).
        keep_samples_in_memory: keep each sample after its first load (exact: samples are
            deterministic, augmentation is per batch; 3–4 kB of tensors a sample), so that later epochs skip
            building them.
        batch_size: samples per batch; ``**kwargs``: the loader and transform options of
            :class:`~causaltraj.data.datamodule.TrajectoryDataModule`.
    """

    map_features = None
    dt = DT

    def __init__(
        self,
        root: str = "data/ethucy",
        scene: str = "eth",
        history_steps: int = 8,
        future_steps: int = 12,
        frame_step: int = 10,
        window_stride: int = 1,
        max_neighbours: int | None = None,
        max_speed: float | None = MAX_SPEED["ethucy"],
        batch_size: int = 128,
        keep_samples_in_memory: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(batch_size=batch_size, keep_samples_in_memory=keep_samples_in_memory, **kwargs)
        if scene not in SCENES:
            raise ValueError(f"EthUcyDataModule: scene must be one of {SCENES}, got {scene!r}")
        self.root, self.scene = Path(root), scene
        self.history_steps, self.future_steps = history_steps, future_steps
        self.frame_step, self.window_stride, self.max_neighbours = frame_step, window_stride, max_neighbours
        self.max_speed = max_speed

    def split_files(self, split: Split) -> list[Path]:
        folder = self.root / self.scene / ("test" if split == "predict" else split)
        if not folder.is_dir():
            raise data_not_found("ethucy", f"the {split} folder {folder} does not exist (data.root = {self.root})")
        files = sorted(folder.glob("*.txt"))
        if not files:
            raise data_not_found("ethucy", f"no *.txt file in {folder}")
        return files

    def split_description(self, split: Split) -> str:
        files = self.split_files(split)
        names = ", ".join(str(p) for p in files[:10]) + (f", ... ({len(files)} files)" if len(files) > 10 else "")
        return (
            f"read {names}; a sample needs a pedestrian present in all {self.history_steps + self.future_steps} "
            f"frames ({self.history_steps} + {self.future_steps}, frame_step {self.frame_step}) of a window"
        )

    def build_dataset(self, split: Split) -> EthUcyDataset:
        start = time.perf_counter()
        files = self.split_files(split)
        seqs = [read_ethucy_file(p, self.frame_step, self.max_speed) for p in files]
        ds = EthUcyDataset(
            seqs,
            self.history_steps,
            self.future_steps,
            self.window_stride,
            with_future=split != "predict",
            max_neighbours=self.max_neighbours,
        )
        rank_zero_info(
            f"ethucy {self.scene} {split}: {len(ds)} samples from {len(files)} files in "
            f"{time.perf_counter() - start:.1f} s"
        )
        return ds
