"""Batch transforms: augmentation and test-time perturbations that act on a whole :class:`SceneBatch`.

A transform is a callable ``(batch, generator) -> batch`` that works on every sample of the batch at
once (tensor operations, no loop over samples). Datamodules apply them after the batch reaches its
device (:meth:`causaltraj.data.datamodule.TrajectoryDataModule.on_after_batch_transfer`):
``train_transforms`` while fitting, ``eval_transforms`` in validation, test and predict. Every
transform draws its randomness from the generator it is given, so a seeded datamodule perturbs the
same samples the same way in every run.

Which feature columns a transform touches is decided by *name*, from the datamodule's
``agent_features`` / ``map_features`` (``x, y, vx, vy, ...``), so one transform serves every dataset:
pairs such as ``(x, y)``, ``(vx, vy)``, ``(tx, ty)`` and ``(heading_cos, heading_sin)`` are vectors
that rotate; their second component changes sign under a mirror.

The geometric transforms keep the contract's frame conventions: after :class:`RandomRotation` the
batch's ``heading`` is updated so that :meth:`SceneBatch.to_global` still maps to the dataset's
global frame. A mirror (:class:`RandomMirror`) is not a rigid motion, so after it ``to_global`` is
meaningless; it is a training augmentation only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

from causaltraj.data.batch import AGENT_FEATURES, LateralManeuver, SceneBatch

#: vector-valued feature pairs (first, second component) recognised by name
VECTOR_PAIRS: tuple[tuple[str, str], ...] = (
    ("x", "y"), ("vx", "vy"), ("ax", "ay"), ("tx", "ty"), ("dx", "dy"), ("heading_cos", "heading_sin"),
)
#: CS-LSTM grid: 3 lanes × 13 rows, index lane·13 + row, lane 0 = left
_GRID_ROWS, _GRID_LANES = 13, 3


class BatchTransform:
    """Base class: ``(batch, generator) -> batch``; must not modify the input batch's tensors in place.

    The datamodule calls :meth:`bind` with its feature names before the first batch, so configs give
    only a transform's own parameters (``class_path`` + ``init_args``), never the dataset's columns.
    """

    agent_pairs: list[tuple[int, int]]
    map_pairs: list[tuple[int, int]]

    def __init__(self) -> None:
        self.bind(AGENT_FEATURES, None)

    def bind(self, agent_features: Sequence[str], map_features: Sequence[str] | None) -> BatchTransform:
        """Record which columns are x/y-like vectors; returns ``self``."""
        if tuple(agent_features[:2]) != ("x", "y"):
            raise ValueError(f"{type(self).__name__}: agent features must start with x, y, got {tuple(agent_features)}")
        self.agent_features, self.map_features = tuple(agent_features), map_features and tuple(map_features)
        self.agent_pairs = vector_pairs(agent_features)
        self.map_pairs = vector_pairs(map_features)
        return self

    def __call__(self, batch: SceneBatch, generator: torch.Generator | None = None) -> SceneBatch:
        raise NotImplementedError


def vector_pairs(features: Sequence[str] | None) -> list[tuple[int, int]]:
    """Column indices of the rotating feature pairs present in ``features``."""
    if not features:
        return []
    index = {name: i for i, name in enumerate(features)}
    return [(index[a], index[b]) for a, b in VECTOR_PAIRS if a in index and b in index]


def _rotate_pairs(x: Tensor, pairs: list[tuple[int, int]], cos: Tensor, sin: Tensor) -> Tensor:
    """Rotate the feature pairs of ``x`` (``B × ... × F``) by per-sample ``cos, sin`` (``B``)."""
    if not pairs:
        return x
    out = x.clone()
    shape = (-1,) + (1,) * (x.dim() - 2)
    c, s = cos.reshape(shape).to(x.dtype), sin.reshape(shape).to(x.dtype)
    for i, j in pairs:  # a handful of named pairs, not a loop over data
        out[..., i] = c * x[..., i] - s * x[..., j]
        out[..., j] = s * x[..., i] + c * x[..., j]
    return out


def _mirror_pairs(x: Tensor, pairs: list[tuple[int, int]], flip: Tensor) -> Tensor:
    """Negate the second component of each pair where ``flip`` (``B`` bool) is set."""
    if not pairs:
        return x
    out = x.clone()
    sign = torch.where(flip, -1.0, 1.0).reshape((-1,) + (1,) * (x.dim() - 2)).to(x.dtype)
    for _, j in pairs:
        out[..., j] = x[..., j] * sign
    return out


def _draw(shape: int, generator: torch.Generator | None, device: torch.device) -> Tensor:
    """Uniform [0, 1) numbers drawn on the CPU generator (so CPU and GPU runs match), then moved."""
    return torch.rand(shape, generator=generator).to(device)


class RandomRotation(BatchTransform):
    """Rotate each scene about the target (the origin) by an angle uniform in ±``max_degrees``.

    Positions, velocities, accelerations, map directions and heading vectors rotate; the BEV raster
    is resampled about the target's cell; ``heading`` becomes ``heading − θ`` so that
    ``to_global`` is unchanged. Maneuver labels are kept (a small rotation changes no maneuver).

    Args:
        max_degrees: half-width of the angle range (degrees).
        bev_target_cell: the target's (column, row) in the raster as fractions of its width/height
            (the built-in rasteriser puts it at (0.25, 0.5)).
    """

    def __init__(self, max_degrees: float = 180.0, bev_target_cell: tuple[float, float] = (0.25, 0.5)) -> None:
        super().__init__()
        if not 0 <= max_degrees <= 180:
            raise ValueError(f"RandomRotation: max_degrees must be in [0, 180], got {max_degrees}")
        self.max_radians = math.radians(max_degrees)
        self.bev_target_cell = bev_target_cell

    def angles(self, batch: SceneBatch, generator: torch.Generator | None) -> Tensor:
        return (2 * _draw(batch.batch_size, generator, batch.heading.device) - 1) * self.max_radians

    def __call__(self, batch: SceneBatch, generator: torch.Generator | None = None) -> SceneBatch:
        return rotate_batch(batch, self.angles(batch, generator), self.agent_pairs, self.map_pairs,
                            self.bev_target_cell)


def rotate_batch(batch: SceneBatch, theta: Tensor, agent_pairs: list[tuple[int, int]],
                 map_pairs: list[tuple[int, int]], bev_target_cell: tuple[float, float] = (0.25, 0.5)) -> SceneBatch:
    """Rotate every scene ``b`` by ``theta[b]`` radians (counter-clockwise) about the target."""
    cos, sin = torch.cos(theta), torch.sin(theta)
    changes: dict[str, Tensor | None] = {
        "target_history": _rotate_pairs(batch.target_history, agent_pairs, cos, sin),
        "neighbour_history": _rotate_pairs(batch.neighbour_history, agent_pairs, cos, sin),
        "heading": batch.heading - theta.to(batch.heading.dtype),
    }
    if batch.future is not None:
        changes["future"] = _rotate_pairs(batch.future, [(0, 1)], cos, sin)
    if batch.map_polylines is not None:
        changes["map_polylines"] = _rotate_pairs(batch.map_polylines, map_pairs, cos, sin)
    if batch.bev is not None:
        changes["bev"] = _rotate_raster(batch.bev, theta, bev_target_cell)
    return batch.replace(**changes)


def _rotate_raster(bev: Tensor, theta: Tensor, target_cell: tuple[float, float]) -> Tensor:
    """Resample ``B × C × H × W`` rasters (column = +x, row = +y) rotated by ``theta`` about the target."""
    b, _, h, w = bev.shape
    # normalised grid coordinates: u along columns (x), v along rows (y), target at (u0, v0)
    u0, v0 = 2 * target_cell[0] - 1, 2 * target_cell[1] - 1
    cos, sin = torch.cos(theta).to(bev.dtype), torch.sin(theta).to(bev.dtype)
    # output pixel p samples the input at R(−θ)(p − c) + c, in metric units (w, h aspect handled)
    ax, ay = w / 2, h / 2
    m = bev.new_zeros(b, 2, 3)
    m[:, 0, 0], m[:, 0, 1] = cos, sin * ay / ax
    m[:, 1, 0], m[:, 1, 1] = -sin * ax / ay, cos
    m[:, 0, 2] = u0 - (cos * u0 + sin * ay / ax * v0)
    m[:, 1, 2] = v0 - (-sin * ax / ay * u0 + cos * v0)
    grid = F.affine_grid(m, list(bev.shape), align_corners=False)
    return F.grid_sample(bev, grid, mode="bilinear", padding_mode="zeros", align_corners=False)


class RandomMirror(BatchTransform):
    """Mirror each scene across the target's heading axis (y → −y) with probability ``p``.

    Second components of vector features change sign, left and right lateral maneuvers swap, the
    CS-LSTM grid's left and right lanes swap, and the raster's rows flip. Mirrored traffic drives on
    the other side of the road: use it for datasets where that is plausible (pedestrians, or as a
    generic regulariser), and never at test time.
    """

    def __init__(self, p: float = 0.5) -> None:
        super().__init__()
        if not 0 <= p <= 1:
            raise ValueError(f"RandomMirror: p must be in [0, 1], got {p}")
        self.p = p

    def __call__(self, batch: SceneBatch, generator: torch.Generator | None = None) -> SceneBatch:
        flip = _draw(batch.batch_size, generator, batch.heading.device) < self.p
        return mirror_batch(batch, flip, self.agent_pairs, self.map_pairs)


def mirror_batch(batch: SceneBatch, flip: Tensor, agent_pairs: list[tuple[int, int]],
                 map_pairs: list[tuple[int, int]]) -> SceneBatch:
    """Mirror the scenes where ``flip`` (``B`` bool) is set across the x-axis."""
    lat = batch.lateral_maneuver
    swapped = torch.where(lat == LateralManeuver.LEFT, int(LateralManeuver.RIGHT),
                          torch.where(lat == LateralManeuver.RIGHT, int(LateralManeuver.LEFT), lat))
    changes: dict[str, Tensor | None] = {
        "target_history": _mirror_pairs(batch.target_history, agent_pairs, flip),
        "neighbour_history": _mirror_pairs(batch.neighbour_history, agent_pairs, flip),
        "lateral_maneuver": torch.where(flip, swapped, lat),
    }
    if batch.future is not None:
        changes["future"] = _mirror_pairs(batch.future, [(0, 1)], flip)
    if batch.map_polylines is not None:
        changes["map_polylines"] = _mirror_pairs(batch.map_polylines, map_pairs, flip)
    if batch.bev is not None:
        changes["bev"] = torch.where(flip[:, None, None, None], batch.bev.flip(-2), batch.bev)
    if batch.neighbour_grid is not None:
        g = batch.neighbour_grid
        mirrored = (_GRID_LANES - 1 - g // _GRID_ROWS) * _GRID_ROWS + g % _GRID_ROWS
        changes["neighbour_grid"] = torch.where(flip[:, None] & (g >= 0), mirrored, g)
    return batch.replace(**changes)
