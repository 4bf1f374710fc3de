"""ApolloScape trajectory: reader of the official text format, windowed dataset and datamodule.

Format (ApolloScapeAuto/dataset-api, ``trajectory_prediction/``): one row per object and frame,
whitespace-separated ``frame_id object_id object_type x y z length width height heading``, 2 fps,
metres in a world frame. Types 1 small and 2 big vehicle, 3 pedestrian, 4 bicyclist, 5 others.

Samples (one per target object and window):

* a window is ``history_steps`` (6) observed frames, followed by ``future_steps`` (6) frames to
  predict; windows start at every frame of a sequence file (``window_stride`` 1) whose observed
  frames lie inside the file;
* targets are the objects present in the window's last observed frame, except type 5 (kept as a
  neighbour, never a target, never scored) — the official rule of "considered objects";
* a future frame without ground truth (object left the view, or the file ended: with
  ``allow_truncated_future`` the future may run past the file's last frame) is masked; a window in
  which a target has no future ground truth at all is dropped (it cannot be scored);
* neighbours: every other object (type 5 included) observed in at least one of the window's
  observed frames, with its own masks; no map (``map_polylines`` is ``None``).

Target frame (batch.py contract): origin = the target's last observed position; heading = the
direction of its motion over the observed frames (last observed position minus the earliest
observed one, when that displacement is ≥ ``MIN_MOTION`` m), else the annotated heading. The
annotated ``heading`` column is *not* a reliable direction of travel: on the 43 training files
it agrees with the motion of moving vehicles only up to 90° and 180° ambiguities (box yaw), so it
is used only as a fallback for (nearly) static objects and as an input feature.

Agent features: the canonical six (x, y, vx, vy, ax, ay, target frame, dt = 0.5 s) followed by
``heading_cos``, ``heading_sin`` (annotated heading relative to the target frame), ``length`` and
``width`` (m): :data:`APOLLO_AGENT_FEATURES`, F_a = 10. All zero at unobserved steps.

The prediction file (``prediction_test.txt``) is read by :func:`read_prediction_sequences`: every
6 consecutive frames (in file order) are one independent sequence; the objects of its last frame
are predicted (type 5 included, so the submission covers every considered object).
"""

from __future__ import annotations

import itertools
import re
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
    AGENT_FEATURES,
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

COLUMNS: tuple[str, ...] = (
    "frame_id",
    "object_id",
    "object_type",
    "x",
    "y",
    "z",
    "length",
    "width",
    "height",
    "heading",
)
#: agent features of ApolloScape samples: the canonical six, then heading and size
APOLLO_AGENT_FEATURES: tuple[str, ...] = AGENT_FEATURES + ("heading_cos", "heading_sin", "length", "width")
DT = 0.5  # seconds per frame (2 fps)
MIN_MOTION = 0.5  # m of observed displacement needed to take the frame heading from the motion
#: raw object_type → AgentType (index = raw type; 0 is not a valid type)
TYPE_TO_AGENT = np.array(
    [-1, AgentType.VEHICLE, AgentType.VEHICLE, AgentType.PEDESTRIAN, AgentType.CYCLIST, AgentType.OTHER], dtype=np.int64
)
OTHER_TYPE = 5
_SAMPLE_ID = re.compile(
    r"^(?P<file>.+):(?P<line>\d+):frame=(?P<frame>-?\d+):object=(?P<object>-?\d+):"
    r"type=(?P<type>\d+)$"
)


class ApolloScapeFormatError(ValueError):
    """A file breaks the ApolloScape trajectory format; the message names the file and line."""


# ---------------------------------------------------------------------------------------------- reading
def read_apolloscape_file(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read and validate one ApolloScape trajectory file: ``(rows N × 10 float64, line numbers N)``.

    Besides :func:`read_table`'s checks: frame and object ids must be non-negative integers, types in
    1..5, lengths/widths non-negative, and no (frame, object) pair may appear twice.
    """
    rows, lines = read_table(path, COLUMNS, kind="ApolloScape", error=ApolloScapeFormatError)

    def fail(mask: np.ndarray, msg: str) -> None:
        if mask.any():
            i = int(np.argmax(mask))
            raise ApolloScapeFormatError(f"{path}:{lines[i]}: {msg} (row {rows[i].tolist()})")

    for c, name in ((0, "frame_id"), (1, "object_id")):
        fail((rows[:, c] != np.round(rows[:, c])) | (rows[:, c] < 0), f"{name} must be a non-negative integer")
    fail(~np.isin(rows[:, 2], (1, 2, 3, 4, 5)), "object_type must be 1..5")
    fail((rows[:, 6] < 0) | (rows[:, 7] < 0), "length and width must be non-negative")
    key = rows[:, 0].astype(np.int64) * (int(rows[:, 1].max()) + 1) + rows[:, 1].astype(np.int64)
    order = np.argsort(key, kind="stable")
    dup = np.zeros(len(key), dtype=bool)
    dup[order[1:]] = key[order[1:]] == key[order[:-1]]
    fail(dup, "object_id appears twice in the same frame")
    return rows, lines


# ---------------------------------------------------------------------------------------------- sequences
@dataclass
class ApolloScapeSequence:
    """One sequence as dense arrays over its objects (O) and consecutive frames (F).

    ``frame_ids`` F int64 (consecutive), ``object_ids`` O, ``object_types`` O raw types 1..5,
    ``xy`` O × F × 2, ``attrs`` O × F × 3 (heading, length, width), ``present`` O × F bool,
    ``lines`` O × F 1-based source line (0 where absent). ``name`` is the file name (+ sequence index).
    """

    name: str
    frame_ids: np.ndarray
    object_ids: np.ndarray
    object_types: np.ndarray
    xy: np.ndarray
    attrs: np.ndarray
    present: np.ndarray
    lines: np.ndarray

    @classmethod
    def from_rows(
        cls,
        name: str,
        rows: np.ndarray,
        lines: np.ndarray,
        path: str | Path,
        max_speed: float | None = MAX_SPEED["apolloscape"],
    ) -> ApolloScapeSequence:
        """Densify validated rows; an object moving faster than ``max_speed`` m/s between two of its
        observations is an :class:`ApolloScapeFormatError` naming file, line and object
        (:mod:`causaltraj.data.plausibility`; ``None``: no check)."""
        frames = rows[:, 0].astype(np.int64)
        f0 = int(frames.min())
        n_frames = int(frames.max()) - f0 + 1
        obj_ids, first, obj = np.unique(rows[:, 1].astype(np.int64), return_index=True, return_inverse=True)
        types = rows[first, 2].astype(np.int64)  # the type of each object's first row
        changed = types[obj] != rows[:, 2]
        if changed.any():
            i = int(np.argmax(changed))
            raise ApolloScapeFormatError(f"{path}:{lines[i]}: object {int(rows[i, 1])} changes its object_type")
        f = frames - f0
        xy = np.zeros((len(obj_ids), n_frames, 2), dtype=np.float64)
        attrs = np.zeros((len(obj_ids), n_frames, 3), dtype=np.float32)
        present = np.zeros((len(obj_ids), n_frames), dtype=bool)
        line_of = np.zeros((len(obj_ids), n_frames), dtype=np.int64)
        xy[obj, f] = rows[:, 3:5]
        attrs[obj, f] = rows[:, [9, 6, 7]]
        present[obj, f] = True
        line_of[obj, f] = lines
        check_dense_speeds(
            xy,
            present,
            line_of,
            obj_ids,
            np.arange(f0, f0 + n_frames),
            DT,
            max_speed,
            path,
            ApolloScapeFormatError,
            "object",
        )
        return cls(name, np.arange(f0, f0 + n_frames), obj_ids, types, xy, attrs, present, line_of)


def read_sequence_file(path: str | Path, max_speed: float | None = MAX_SPEED["apolloscape"]) -> ApolloScapeSequence:
    """One training-style file = one sequence (frame gaps become unobserved frames); ``max_speed``
    (m/s): see :meth:`ApolloScapeSequence.from_rows`."""
    rows, lines = read_apolloscape_file(path)
    return ApolloScapeSequence.from_rows(Path(path).name, rows, lines, path, max_speed)


def read_prediction_sequences(
    path: str | Path, history_steps: int = 6, max_speed: float | None = MAX_SPEED["apolloscape"]
) -> list[ApolloScapeSequence]:
    """Split a prediction (test) file into its independent sequences.

    The file's distinct frame ids are sorted and cut into runs of ``history_steps``: run ``g`` is
    the ``g``-th group of ``history_steps`` smallest remaining ids, whatever the order of the lines
    (the official file happens to be in frame order). Every row goes to the run of its frame id
    (rows keep their file order within a run), and sequence ``g`` is named ``<file>#g``. Errors
    (:class:`ApolloScapeFormatError`, naming the line): a number of distinct frames that is not a
    multiple of ``history_steps`` (a truncated last sequence), or a run whose ids are not
    ``history_steps`` consecutive integers. ``max_speed`` as :func:`read_sequence_file` (checked
    within each sequence)."""
    rows, lines = read_apolloscape_file(path)
    frames, first = np.unique(rows[:, 0].astype(np.int64), return_index=True)
    if len(frames) % history_steps:
        raise ApolloScapeFormatError(
            f"{path}: {len(frames)} distinct frames is not a multiple of {history_steps}: the last sequence "
            f"(from line {lines[first[-(len(frames) % history_steps)]]}) is truncated"
        )
    group = np.searchsorted(frames, rows[:, 0].astype(np.int64)) // history_steps
    span = frames.reshape(-1, history_steps)
    gaps = span[:, -1] - span[:, 0] != history_steps - 1
    if gaps.any():
        g = int(np.argmax(gaps))
        raise ApolloScapeFormatError(
            f"{path}:{lines[first[g * history_steps]]}: sequence {g} has frames "
            f"{span[g].tolist()}, not {history_steps} consecutive frames"
        )
    order = np.argsort(group, kind="stable")
    bounds = np.searchsorted(group[order], np.arange(len(span) + 1))
    return [
        ApolloScapeSequence.from_rows(f"{Path(path).name}#{g}", rows[order[a:b]], lines[order[a:b]], path, max_speed)
        for g, (a, b) in enumerate(itertools.pairwise(bounds))
    ]


def parse_sample_id(sample_id: str) -> dict[str, object]:
    """Inverse of the dataset's sample ids: file, line, frame (last observed), object, type (raw)."""
    m = _SAMPLE_ID.match(sample_id)
    if m is None:
        raise ValueError(f"not an ApolloScape sample id: {sample_id!r}")
    d = m.groupdict()
    return {
        "file": d["file"],
        "line": int(d["line"]),
        "frame": int(d["frame"]),
        "object": int(d["object"]),
        "type": int(d["type"]),
    }


# ---------------------------------------------------------------------------------------------- dataset
class ApolloScapeDataset(Dataset):
    """Windows of ApolloScape sequences as :class:`TrajectorySample` (built lazily per item).

    Args:
        sequences: parsed sequences.
        history_steps, future_steps: window lengths (frames).
        window_stride: start a window every this many frames.
        with_future: give ground truth (``False``: prediction file, one window per sequence at its end).
        allow_truncated_future: keep windows whose future runs past the sequence end (masked).
        include_others_as_targets: make type-5 objects targets too (prediction only; never scored).
        max_neighbours: keep only the nearest neighbours (distance to the target at the neighbour's
            last observed step of the window); ``None`` keeps every observed object.
    """

    agent_features = APOLLO_AGENT_FEATURES

    def __init__(
        self,
        sequences: Sequence[ApolloScapeSequence],
        history_steps: int = 6,
        future_steps: int = 6,
        window_stride: int = 1,
        with_future: bool = True,
        allow_truncated_future: bool = True,
        include_others_as_targets: bool = False,
        max_neighbours: int | None = None,
    ) -> None:
        if history_steps < 2 or future_steps < 1 or window_stride < 1:
            raise ValueError("history_steps must be >= 2, future_steps >= 1 and window_stride >= 1")
        self.sequences = list(sequences)
        self.h, self.t, self.with_future = history_steps, future_steps, with_future
        self.max_neighbours = max_neighbours
        self._tensors = []
        index = []
        for k, seq in enumerate(self.sequences):
            n_obj, n_frames = seq.present.shape
            pad = np.zeros((n_obj, future_steps), dtype=bool)
            present = np.concatenate([seq.present, pad], 1)  # O × (F + T)
            # torch tensors once per sequence; padded with T unobserved frames for truncated futures
            self._tensors.append(
                (
                    torch.from_numpy(np.concatenate([seq.xy, np.zeros((n_obj, future_steps, 2))], 1)),
                    torch.from_numpy(np.concatenate([seq.attrs, np.zeros((n_obj, future_steps, 3), np.float32)], 1)),
                    torch.from_numpy(present),
                    torch.from_numpy(TYPE_TO_AGENT[seq.object_types]),
                )
            )
            if with_future:
                last_max = n_frames - 1 if allow_truncated_future else n_frames - 1 - future_steps
                starts = np.arange(0, last_max - history_steps + 2, window_stride)
            else:  # prediction: the sequence's own last frame ends the only window
                starts = np.array([n_frames - history_steps]) if n_frames >= history_steps else np.array([], int)
            if len(starts) == 0:
                continue
            last = starts + history_steps - 1
            cand = seq.present[:, last]  # O × S
            if not include_others_as_targets:
                cand &= (seq.object_types != OTHER_TYPE)[:, None]
            if with_future:
                csum = np.concatenate([np.zeros((n_obj, 1), np.int64), present.cumsum(1)], 1)
                cand &= (csum[:, last + 1 + future_steps] - csum[:, last + 1]) > 0
            obj, s = np.nonzero(cand.T)[::-1]  # sorted by window, then object
            index.append(np.stack([np.full_like(obj, k), starts[s], obj], 1))
        self.index = np.concatenate(index) if index else np.zeros((0, 3), dtype=np.int64)

    def __len__(self) -> int:
        return len(self.index)

    def _features(
        self, xy: torch.Tensor, attrs: torch.Tensor, mask: torch.Tensor, origin: torch.Tensor, heading: torch.Tensor
    ) -> torch.Tensor:
        local = to_target_frame(xy, origin, heading)
        kin = agent_features_from_positions(local, mask, DT)
        rel = attrs[..., 0].double() - heading
        extra = torch.stack([torch.cos(rel), torch.sin(rel), attrs[..., 1].double(), attrs[..., 2].double()], -1)
        return torch.cat([kin, extra * mask.unsqueeze(-1)], -1).float()

    def __getitem__(self, i: int) -> TrajectorySample:
        k, s, o = (int(v) for v in self.index[i])
        seq = self.sequences[k]
        xy_all, attrs_all, present_all, agent_types = self._tensors[k]
        h, t = self.h, self.t
        last = s + h - 1
        window = present_all[:, s : s + h]
        others = window.any(1)
        others[o] = False
        rows = torch.cat([torch.tensor([o]), others.nonzero().flatten()])  # target first, then neighbours
        xy, attrs, mask = xy_all[rows, s : s + h], attrs_all[rows, s : s + h], window[rows]
        origin = xy[0, -1]
        seen = mask[0].nonzero().flatten()
        motion = xy[0, -1] - xy[0, int(seen[0])]
        if float(motion.norm()) >= MIN_MOTION:
            heading = torch.atan2(motion[1], motion[0])
        else:
            heading = attrs[0, -1, 0].double()
        feats = self._features(xy, attrs, mask, origin, heading)
        if self.max_neighbours is not None and len(rows) - 1 > self.max_neighbours:
            keep = torch.cat([torch.tensor([0]), nearest_rows(feats[..., :2], mask, self.max_neighbours)])
            rows, feats, mask = rows[keep], feats[keep], mask[keep]
        future = future_mask = None
        if self.with_future:
            future = to_target_frame(xy_all[o, last + 1 : last + 1 + t], origin, heading).float()
            future_mask = present_all[o, last + 1 : last + 1 + t].clone()
            future = future * future_mask.unsqueeze(-1)
        raw_type = int(seq.object_types[o])
        sid = (
            f"{seq.name}:{int(seq.lines[o, last])}:frame={int(seq.frame_ids[last])}:"
            f"object={int(seq.object_ids[o])}:type={raw_type}"
        )
        return TrajectorySample(
            target_history=feats[0],
            target_history_mask=mask[0],
            neighbour_history=feats[1:],
            neighbour_history_mask=mask[1:],
            neighbour_type=agent_types[rows[1:]],
            origin=origin.double(),
            heading=heading.float(),
            sample_id=sid,
            future=future,
            future_mask=future_mask,
            agent_type=int(TYPE_TO_AGENT[raw_type]),
        )


# ---------------------------------------------------------------------------------------------- datamodule
class ApolloScapeDataModule(TrajectoryDataModule):
    """ApolloScape trajectory, split by whole sequence file (never by window: windows overlap).

    Args:
        root: folder of the training sequence files (``prediction_train/``).
        train_files: file names (in ``root``) for training; ``None`` = every ``*.txt`` in ``root`` not
            listed in ``val_files`` / ``test_files``.
        val_files, test_files: file names (in ``root``) of the validation and test splits.
        test_root: if given, the test split is every ``*.txt`` in this folder instead of ``test_files``
            (e.g. all 43 training sequences, to evaluate a parameter-free baseline).
        predict_file: the official prediction file (every 6 frames one sequence, no ground truth).
        history_steps, future_steps: 6 and 6 frames (3 s each) in the official protocol.
        window_stride: frames between window starts for train/val/test (1 = every window).
        allow_truncated_future: keep windows whose future runs past the end of the file (masked
            steps) — the official rule masks any future frame without ground truth.
        max_neighbours: keep the nearest this-many neighbours per sample (``None``: all observed objects).
        max_speed: m/s; a file in which an object moves faster between two of its frames is an error
            naming file, line and object (default 200, :mod:`causaltraj.data.plausibility`; ``None``:
            no check).
        keep_samples_in_memory: keep each sample after its first load (exact: samples are
            deterministic, augmentation is per batch; 3–4 kB of tensors a sample), so that later epochs skip
            building them.
        batch_size: samples per batch; ``**kwargs``: the loader and transform options of
            :class:`~causaltraj.data.datamodule.TrajectoryDataModule`.
    """

    agent_features = APOLLO_AGENT_FEATURES
    map_features = None
    dt = DT

    def __init__(
        self,
        root: str = "data/apolloscape/prediction_train",
        train_files: list[str] | None = None,
        val_files: list[str] | None = None,
        test_files: list[str] | None = None,
        test_root: str | None = None,
        predict_file: str = "data/apolloscape/prediction_test/prediction_test.txt",
        history_steps: int = 6,
        future_steps: int = 6,
        window_stride: int = 1,
        allow_truncated_future: bool = True,
        max_neighbours: int | None = None,
        max_speed: float | None = MAX_SPEED["apolloscape"],
        batch_size: int = 128,
        keep_samples_in_memory: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(batch_size=batch_size, keep_samples_in_memory=keep_samples_in_memory, **kwargs)
        self.root = Path(root)
        self.val_files, self.test_files = list(val_files or []), list(test_files or [])
        self.train_files = None if train_files is None else list(train_files)
        overlap = set(self.train_files or []) & set(self.val_files + self.test_files) | (
            set(self.val_files) & set(self.test_files)
        )
        if overlap:
            raise ValueError(f"ApolloScapeDataModule: files {sorted(overlap)} are listed in more than one split")
        self.test_root = None if test_root is None else Path(test_root)
        self.predict_file = Path(predict_file)
        self.history_steps, self.future_steps = history_steps, future_steps
        self.window_stride, self.allow_truncated_future = window_stride, allow_truncated_future
        self.max_neighbours, self.max_speed = max_neighbours, max_speed

    def split_files(self, split: Split) -> list[Path]:
        if split == "test" and self.test_root is not None:
            files = sorted(self.test_root.glob("*.txt"))
            if not files:
                raise data_not_found("apolloscape", f"no *.txt sequence file in data.test_root {self.test_root}")
            return files
        if split == "train" and self.train_files is None:
            if not self.root.is_dir():
                raise data_not_found("apolloscape", f"data.root {self.root} is not a folder")
            held_out = set(self.val_files + self.test_files)
            return [p for p in sorted(self.root.glob("*.txt")) if p.name not in held_out]
        names = {"train": self.train_files, "val": self.val_files, "test": self.test_files}[split]
        if not names:
            raise ValueError(
                f"ApolloScapeDataModule: no files listed for the {split!r} split "
                f"(set data.{split}_files{' or data.test_root' if split == 'test' else ''})"
            )
        paths = [self.root / n for n in names]
        missing = [str(p) for p in paths if not p.is_file()]
        if missing:
            raise data_not_found("apolloscape", f"{split} files not found: {missing}")
        return paths

    def split_description(self, split: Split) -> str:
        files = [self.predict_file] if split == "predict" else self.split_files(split)
        names = ", ".join(str(p) for p in files[:10]) + (f", ... ({len(files)} files)" if len(files) > 10 else "")
        return (
            f"read {names}; a sample needs a target observed in the last of {self.history_steps} frames "
            f"and with ground truth in at least one of the {self.future_steps} future frames"
        )

    def build_dataset(self, split: Split) -> ApolloScapeDataset:
        start = time.perf_counter()
        if split == "predict":
            seqs = read_prediction_sequences(self.predict_file, self.history_steps, self.max_speed)
            ds = ApolloScapeDataset(
                seqs,
                self.history_steps,
                self.future_steps,
                with_future=False,
                include_others_as_targets=True,
                max_neighbours=self.max_neighbours,
            )
            what = f"{len(seqs)} sequences of {self.predict_file.name}"
        else:
            files = self.split_files(split)
            seqs = [read_sequence_file(p, self.max_speed) for p in files]
            ds = ApolloScapeDataset(
                seqs,
                self.history_steps,
                self.future_steps,
                self.window_stride,
                allow_truncated_future=self.allow_truncated_future,
                max_neighbours=self.max_neighbours,
            )
            what = f"{len(files)} sequence files"
        rank_zero_info(f"apolloscape {split}: {len(ds)} samples from {what} in {time.perf_counter() - start:.1f} s")
        return ds
