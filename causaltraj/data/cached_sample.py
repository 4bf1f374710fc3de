"""A :class:`TrajectorySample` from one record of a preprocessed cache (nuScenes, Argoverse 2).

Both caches store a record in the same layout: ``agents_*`` rows with the target first, ``map_points``
/ ``map_mask`` polylines, ``future`` / ``future_mask``, an optional uint8 ``bev`` raster, the target
frame's ``origin`` and ``heading`` and the sample ``token``. What differs per dataset — the agent
features and how the kept neighbours are chosen — is computed by the caller.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch
from torch import Tensor

from causaltraj.data.contract import TrajectorySample


def nearest_rows(xy: Tensor, valid: Tensor, k: int) -> Tensor:
    """Indices (ascending) of the ``k`` rows of ``xy`` (``N × P × 2``, m, target frame) whose valid
    points come closest to the origin (the target's position)."""
    dist = xy.norm(dim=-1).masked_fill(~valid, float("inf")).amin(-1)
    return dist.topk(k, largest=False).indices.sort().values


def sample_from_record(
    rec: Mapping[str, np.ndarray],
    features: Tensor,
    mask: Tensor,
    types: Tensor,
    neighbours: Tensor,
    domain: int,
    max_polylines: int | None,
    with_future: bool,
    with_bev: bool,
) -> TrajectorySample:
    """``features`` ``N × T_h × F`` (float) and ``mask`` ``N × T_h`` of the record's agents, target
    first; ``types`` ``N`` agent types; ``neighbours`` the agent rows kept as neighbours. At most
    ``max_polylines`` polylines are kept, those nearest the target (in their cache order); the BEV
    raster is scaled to [0, 1]."""
    points, pmask = torch.from_numpy(rec["map_points"]), torch.from_numpy(rec["map_mask"])
    if max_polylines is not None and len(points) > max_polylines:
        keep = nearest_rows(points[..., :2], pmask, max_polylines)
        points, pmask = points[keep], pmask[keep]
    future = future_mask = None
    if with_future:
        future, future_mask = torch.from_numpy(rec["future"]), torch.from_numpy(rec["future_mask"])
    return TrajectorySample(
        target_history=features[0],
        target_history_mask=mask[0],
        neighbour_history=features[neighbours],
        neighbour_history_mask=mask[neighbours],
        neighbour_type=types[neighbours],
        origin=torch.from_numpy(rec["origin"]).double(),
        heading=torch.from_numpy(rec["heading"]).float()[0],
        sample_id=str(rec["token"]),
        map_polylines=points,
        map_polylines_mask=pmask,
        bev=torch.from_numpy(rec["bev"]).float() / 255.0 if with_bev else None,
        future=future,
        future_mask=future_mask,
        agent_type=int(types[0]),
        domain=domain,
    )
