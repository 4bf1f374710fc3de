"""Batch transforms: augmentation and test-time perturbations that act on a whole :class:`SceneBatch`.

A transform is a callable ``(batch, source) -> batch`` that works on every sample of the batch at
once (tensor operations, no loop over samples). Datamodules apply them after the batch reaches its
device (:meth:`causaltraj.data.datamodule.TrajectoryDataModule.on_after_batch_transfer`):
``train_transforms`` while fitting, ``eval_transforms`` in validation, test and predict. Every
transform draws its randomness from the source it is given, through
:func:`~causaltraj.data.random_source.uniform` / :func:`~causaltraj.data.random_source.normal`: a
seeded ``torch.Generator`` while training (one stream per process, saved in checkpoints), and
:class:`~causaltraj.data.random_source.SampleKeyedRandom` in evaluation, so a test-time perturbation
of a sample depends on its id and the seed only — not on the batch size, the loader order or the
number of DDP processes.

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

from causaltraj.data.batch import (
    AGENT_FEATURES,
    LateralManeuver,
    SceneBatch,
    agent_features_from_positions,
)
from causaltraj.data.batch_interventions import keep_neighbours
from causaltraj.data.random_source import RandomSource, normal, uniform

#: vector-valued feature pairs (first, second component) recognised by name
VECTOR_PAIRS: tuple[tuple[str, str], ...] = (
    ("x", "y"),
    ("vx", "vy"),
    ("ax", "ay"),
    ("tx", "ty"),
    ("dx", "dy"),
    ("heading_cos", "heading_sin"),
)
#: CS-LSTM grid: 3 lanes × 13 rows, index lane·13 + row, lane 0 = left
_GRID_ROWS, _GRID_LANES = 13, 3


class BatchTransform:
    """Base class: ``(batch, source) -> batch``; must not modify the input batch's tensors in place.
    Draw random numbers with :func:`~causaltraj.data.random_source.uniform` / ``normal`` from
    ``source`` with the batch as the first axis and any padded axis (neighbours) second, so that
    per-sample sources give every sample the same numbers in any batch.

    The datamodule calls :meth:`bind` with its feature names before the first batch, so configs give
    only a transform's own parameters (``class_path`` + ``init_args``), never the dataset's columns.
    """

    agent_pairs: list[tuple[int, int]]
    map_pairs: list[tuple[int, int]]
    step_seconds: float | None

    def __init__(self) -> None:
        self.bind(AGENT_FEATURES, None)

    def bind(
        self, agent_features: Sequence[str], map_features: Sequence[str] | None, step_seconds: float | None = None
    ) -> BatchTransform:
        """Record which columns are x/y-like vectors and the dataset's step length in seconds (``None``:
        not fixed or unknown); returns ``self``."""
        if tuple(agent_features[:2]) != ("x", "y"):
            raise ValueError(f"{type(self).__name__}: agent features must start with x, y, got {tuple(agent_features)}")
        self.agent_features, self.map_features = tuple(agent_features), map_features and tuple(map_features)
        self.step_seconds = step_seconds
        self.agent_pairs = vector_pairs(agent_features)
        self.map_pairs = vector_pairs(map_features)
        return self

    def __call__(self, batch: SceneBatch, source: RandomSource = None) -> SceneBatch:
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

    def angles(self, batch: SceneBatch, source: RandomSource) -> Tensor:
        return (2 * uniform((batch.batch_size,), source, batch.heading.device) - 1) * self.max_radians

    def __call__(self, batch: SceneBatch, source: RandomSource = None) -> SceneBatch:
        return rotate_batch(batch, self.angles(batch, source), self.agent_pairs, self.map_pairs, self.bev_target_cell)


def rotate_batch(
    batch: SceneBatch,
    theta: Tensor,
    agent_pairs: list[tuple[int, int]],
    map_pairs: list[tuple[int, int]],
    bev_target_cell: tuple[float, float] = (0.25, 0.5),
) -> SceneBatch:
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

    def __call__(self, batch: SceneBatch, source: RandomSource = None) -> SceneBatch:
        flip = uniform((batch.batch_size,), source, batch.heading.device) < self.p
        return mirror_batch(batch, flip, self.agent_pairs, self.map_pairs)


def mirror_batch(
    batch: SceneBatch, flip: Tensor, agent_pairs: list[tuple[int, int]], map_pairs: list[tuple[int, int]]
) -> SceneBatch:
    """Mirror the scenes where ``flip`` (``B`` bool) is set across the x-axis."""
    lat = batch.lateral_maneuver
    swapped = torch.where(
        lat == LateralManeuver.LEFT,
        int(LateralManeuver.RIGHT),
        torch.where(lat == LateralManeuver.RIGHT, int(LateralManeuver.LEFT), lat),
    )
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


# ---------------------------------------------------------------------------------------------------
# Test-time perturbations of the robustness protocol (paper Table 5) and their training counterparts


def _agent_streams(batch: SceneBatch) -> tuple[Tensor, Tensor]:
    """Target and neighbours as one agent axis: features ``B × (1 + N_a) × T_h × F_a``, mask
    ``B × (1 + N_a) × T_h`` (slot 0 is the target)."""
    feats = torch.cat([batch.target_history[:, None], batch.neighbour_history], 1)
    mask = torch.cat([batch.target_history_mask[:, None], batch.neighbour_history_mask], 1)
    return feats, mask.bool()


def _split_streams(batch: SceneBatch, feats: Tensor, mask: Tensor) -> SceneBatch:
    return batch.replace(
        target_history=feats[:, 0],
        target_history_mask=mask[:, 0],
        neighbour_history=feats[:, 1:],
        neighbour_history_mask=mask[:, 1:],
    )


def curvature_sigma(xy: Tensor, mask: Tensor, alpha: float, delta: int = 1) -> Tensor:
    """Per-step noise scale of the curvature-scaled observation noise (paper eq. in Sec. 4, after
    Bagi et al. 2023): ``σ_t = α (γ_t + 1)``, ``γ_t = |v_{t+δ} − v_t|²`` with per-step displacements
    ``v_t = p_{t+1} − p_t`` (metres per step, as the paper defines ẋ_t = x_{t+1} − x_t).

    Args:
        xy: ``... × T × 2`` positions (m).
        mask: ``... × T`` bool, valid steps.
        alpha: noise magnitude α (m).
        delta: step offset δ ≥ 1.

    Returns:
        ``... × T`` σ_t (m), 0 at invalid steps. ``v_t`` exists for ``t ≤ T − 2`` where steps t and
        t + 1 are both valid; the index ``t + δ`` (and ``t`` itself at the last step) is clamped to the
        last displacement, and where either displacement is missing γ_t = 0 (σ_t = α).
    """
    if delta < 1:
        raise ValueError(f"curvature_sigma: delta must be >= 1, got {delta}")
    t = xy.shape[-2]
    if t < 2:
        return alpha * mask.to(xy.dtype)
    vel = xy[..., 1:, :] - xy[..., :-1, :]  # ... × (T−1) × 2
    vel_ok = mask[..., 1:] & mask[..., :-1]
    idx = torch.arange(t, device=xy.device).clamp(max=t - 2)
    idx_next = (torch.arange(t, device=xy.device) + delta).clamp(max=t - 2)
    dv = vel[..., idx_next, :] - vel[..., idx, :]
    ok = vel_ok[..., idx_next] & vel_ok[..., idx]
    gamma = torch.where(ok, (dv**2).sum(-1), torch.zeros_like(dv[..., 0]))
    return alpha * (gamma + 1) * mask.to(xy.dtype)


def _estimate_dt(feats: Tensor, mask: Tensor, vel_cols: tuple[int, int]) -> Tensor:
    """Least-squares step length (s) of each sample, relating its position differences to its
    velocity columns, ``dt_b = Σ|Δp|² / Σ Δp·v`` over the consecutive valid steps of all its agents
    (backward differences, as :func:`~causaltraj.data.batch.agent_features_from_positions` computes
    them), so a sample's estimate does not depend on the other samples of its batch. A sample without
    motion (nothing to fit) takes the estimate of the whole batch.

    Args:
        feats: ``B × A × T × F`` agent features; mask: ``B × A × T`` bool.

    Returns:
        ``B`` step lengths (s), float64.
    """
    dp = (feats[..., 1:, :2] - feats[..., :-1, :2]).double()
    v = feats[..., 1:, list(vel_cols)].double()
    ok = (mask[..., 1:] & mask[..., :-1]).unsqueeze(-1)
    num = (dp * dp * ok).sum((1, 2, 3))
    den = (dp * v * ok).sum((1, 2, 3))
    fitted = (den > 1e-9) & (num > 0)
    if not bool(fitted.any()):
        raise ValueError(
            "CurvatureNoise: cannot infer dt from the batch (no motion between valid steps); "
            "give dt explicitly or set the datamodule's dt"
        )
    pooled = num[fitted].sum() / den[fitted].sum()
    return torch.where(fitted, num / den.clamp(min=1e-9), pooled)


class CurvatureNoise(BatchTransform):
    """Gaussian observation noise whose scale grows with the path's curvature (robustness protocol).

    Every observed step of the target and of every neighbour gets independent noise
    ``N(0, σ_t² I₂)`` on its position, ``σ_t`` from :func:`curvature_sigma` computed on the clean
    positions of that agent (the target's last observed step included: the ground truth stays in the
    clean frame, as a perception error would leave the true future unchanged). Invalid (padded) steps
    stay zero. The paper uses α ∈ {1, 2} as a training augmentation and α ∈ {8, 16} at test, with
    positions in metres; note that this makes σ_t ≥ α metres.

    Derived kinematics are by default *recomputed consistently*: the canonical features are linear in
    the positions, so the ``vx, vy`` / ``ax, ay`` columns (found by name) receive
    :func:`~causaltraj.data.batch.agent_features_from_positions` of the noise itself, i.e. they equal
    the features a reader would derive from the noisy positions (finite differences amplify the noise:
    velocity noise ≈ √2·σ/dt, acceleration noise ≈ √6·σ/dt²). ``rederive_kinematics=False`` perturbs
    the positions only and keeps the clean velocity/acceleration columns (as a tracker that reports
    filtered kinematics beside noisy detections). Other columns are left unchanged.

    Args:
        alpha: noise magnitude α (m); 0 leaves the batch unchanged.
        delta: the step offset δ of the curvature term.
        dt: step length (s) for the derived velocity/acceleration columns; ``None`` takes the
            datamodule's ``dt`` (given to :meth:`bind`), else estimates it per sample
            (:func:`_estimate_dt`). Unused when the features have no velocity columns.
        rederive_kinematics: recompute ``vx, vy, ax, ay`` from the noisy positions (default) or keep them.
    """

    def __init__(
        self, alpha: float = 8.0, delta: int = 1, dt: float | None = None, rederive_kinematics: bool = True
    ) -> None:
        super().__init__()
        if alpha < 0 or delta < 1 or (dt is not None and dt <= 0):
            raise ValueError(f"CurvatureNoise: need alpha >= 0, delta >= 1, dt > 0; got {alpha}, {delta}, {dt}")
        self.alpha, self.delta, self.dt = float(alpha), int(delta), dt
        self.rederive_kinematics = rederive_kinematics

    def __call__(self, batch: SceneBatch, source: RandomSource = None) -> SceneBatch:
        if self.alpha == 0:
            return batch
        feats, mask = _agent_streams(batch)
        sigma = curvature_sigma(feats[..., :2], mask, self.alpha, self.delta)
        noise = normal(feats.shape[:-1] + (2,), source, feats.device).to(feats) * sigma.unsqueeze(-1)
        out = feats.clone()
        out[..., :2] = feats[..., :2] + noise
        index = {name: i for i, name in enumerate(self.agent_features)}
        if self.rederive_kinematics and "vx" in index and "vy" in index:
            dt: float | Tensor | None = self.dt if self.dt is not None else self.step_seconds
            if dt is None:
                dt = _estimate_dt(feats, mask, (index["vx"], index["vy"])).to(feats)[:, None, None, None]
            derived = agent_features_from_positions(noise, mask, dt)  # x, y, vx, vy, ax, ay of the noise
            for k, name in enumerate(("vx", "vy", "ax", "ay")):
                if name in index:
                    out[..., index[name]] = feats[..., index[name]] + derived[..., 2 + k]
        return _split_streams(batch, out * mask.unsqueeze(-1), mask)


class DropFrames(BatchTransform):
    """Remove a share of every agent's observed history frames: features zero-filled, mask ``False``.

    For each agent (target and each neighbour independently) ``k = round(fraction · n)`` of its ``n``
    observed frames are removed, chosen uniformly among all observed frames *except its last
    observed one* (for the target that frame defines the coordinate frame; keeping every agent's last
    frame also keeps neighbour slots occupied), so ``k ≤ n − 1``. The remaining frames keep their
    features (derived velocities are those of the complete track, as a tracker that bridges gaps would
    report them).

    Args:
        fraction: share of observed frames to remove, in [0, 1).
    """

    def __init__(self, fraction: float = 0.2) -> None:
        super().__init__()
        if not 0 <= fraction < 1:
            raise ValueError(f"DropFrames: fraction must be in [0, 1), got {fraction}")
        self.fraction = float(fraction)

    def __call__(self, batch: SceneBatch, source: RandomSource = None) -> SceneBatch:
        if self.fraction == 0:
            return batch
        feats, mask = _agent_streams(batch)
        t = mask.shape[-1]
        steps = torch.arange(t, device=mask.device)
        last = torch.where(mask, steps, -1).amax(-1, keepdim=True)  # last observed frame (−1: none)
        candidate = mask & (steps != last)
        n_obs = mask.sum(-1, keepdim=True)
        k = torch.minimum(torch.round(self.fraction * n_obs.to(torch.float64)).long(), (n_obs - 1).clamp(min=0))
        scores = uniform(mask.shape, source, mask.device)
        scores = torch.where(candidate, scores, torch.full_like(scores, 2.0))  # non-candidates rank last
        rank = scores.argsort(-1).argsort(-1)
        drop = candidate & (rank < k)
        kept = mask & ~drop
        return _split_streams(batch, feats * kept.unsqueeze(-1).to(feats.dtype), kept)


class RandomNeighbourDropout(BatchTransform):
    """Remove each neighbour of each scene independently with probability ``p`` (masked out, history
    zeroed, type −1: :func:`causaltraj.data.batch_interventions.keep_neighbours`). A training
    augmentation against a model that leans on a scene's particular neighbours: it sees each scene
    with fewer of them, as it may at test time in a sparser or differently tracked crowd.

    Args:
        p: probability of removing a neighbour, in [0, 1].
    """

    def __init__(self, p: float = 0.3) -> None:
        super().__init__()
        if not 0 <= p <= 1:
            raise ValueError(f"RandomNeighbourDropout: p must be in [0, 1], got {p}")
        self.p = float(p)

    def __call__(self, batch: SceneBatch, source: RandomSource = None) -> SceneBatch:
        if self.p == 0:
            return batch
        draws = uniform(batch.neighbour_mask.shape, source, batch.neighbour_mask.device)  # B × N_a
        return keep_neighbours(batch, draws >= self.p)
