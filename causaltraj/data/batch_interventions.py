"""Interventions on a :class:`~causaltraj.data.batch.SceneBatch`: remove an input group, or replace
it by a counterfactual, leaving every other field as it is. The sensitivity probe
(:func:`causaltraj.plugins.sensitivity.input_sensitivity`) measures how far a predictor's output
moves under each one.

Each function returns a new batch (tensors are copied where they change, never modified in place).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch

from causaltraj.data.batch import AgentType, SceneBatch
from causaltraj.data.neighbours import distance_at_last_step

BatchIntervention = Callable[[SceneBatch], SceneBatch]


def zero_history(batch: SceneBatch) -> SceneBatch:
    """The target's history replaced by zeros (the zero counterfactual; masks unchanged)."""
    return batch.replace(target_history=torch.zeros_like(batch.target_history))


def keep_neighbours(batch: SceneBatch, keep: torch.Tensor) -> SceneBatch:
    """Only the neighbour slots where ``keep`` (``B × N_a`` bool) is true kept; the others removed:
    masked out, history zeroed, type −1."""
    keep = keep & batch.neighbour_mask
    return batch.replace(
        neighbour_mask=keep,
        neighbour_history_mask=batch.neighbour_history_mask & keep.unsqueeze(-1),
        neighbour_history=batch.neighbour_history * keep[..., None, None],
        neighbour_type=torch.where(keep, batch.neighbour_type, torch.full_like(batch.neighbour_type, -1)),
    )


def remove_neighbours(batch: SceneBatch, agent_type: int | None = None) -> SceneBatch:
    """Every neighbour (or those of ``agent_type``) removed (:func:`keep_neighbours`)."""
    drop = batch.neighbour_mask if agent_type is None else batch.neighbour_mask & (batch.neighbour_type == agent_type)
    return keep_neighbours(batch, ~drop)


def keep_nearest_neighbours(batch: SceneBatch, k: int) -> SceneBatch:
    """Each window's neighbours beyond its ``k`` nearest removed (as :func:`remove_neighbours` removes
    them, :func:`keep_neighbours`): a less crowded copy of the scene. Nearness is the readers' rule
    (:func:`causaltraj.data.neighbours.distance_at_last_step`): distance from the target's last
    observed position (the target frame's origin) at the neighbour's own last observed step."""
    if k < 0:
        raise ValueError(f"keep_nearest_neighbours: k must be ≥ 0, got {k}")
    near = distance_at_last_step(batch.neighbour_history[..., :2], batch.neighbour_history_mask)  # B × N_a
    dist = torch.where(batch.neighbour_mask, near, torch.full_like(near, float("inf")))
    rank = dist.argsort(dim=-1, stable=True).argsort(dim=-1)  # B × N_a: 0 = nearest
    return keep_neighbours(batch, rank < k)


def remove_map(batch: SceneBatch) -> SceneBatch:
    """Every map polyline removed (masked out and zeroed); the BEV is left as it is."""
    if batch.map_polylines is None:
        return batch
    return batch.replace(
        map_polylines=torch.zeros_like(batch.map_polylines),
        map_polylines_mask=torch.zeros_like(batch.map_polylines_mask),
        map_mask=torch.zeros_like(batch.map_mask),
    )


def remove_polylines_where(batch: SceneBatch, column: int, value: float) -> SceneBatch:
    """The polylines whose feature ``column`` equals ``value`` at any point removed (e.g. crosswalks)."""
    if batch.map_polylines is None:
        return batch
    hit = ((batch.map_polylines[..., column] == value) & batch.map_polylines_mask).any(-1)  # B × N_m
    keep = ~hit
    return batch.replace(
        map_polylines=batch.map_polylines * keep[..., None, None],
        map_polylines_mask=batch.map_polylines_mask & keep.unsqueeze(-1),
        map_mask=batch.map_mask & keep,
    )


def replace_map_value(batch: SceneBatch, column: int, old: float, new: float) -> SceneBatch:
    """Feature ``column`` set to ``new`` wherever it equals ``old`` (e.g. a zebra crosswalk made plain)."""
    if batch.map_polylines is None:
        return batch
    pl = batch.map_polylines.clone()
    col = pl[..., column]
    pl[..., column] = torch.where((col == old) & batch.map_polylines_mask, torch.full_like(col, new), col)
    return batch.replace(map_polylines=pl)


def mean_map_value(batch: SceneBatch, column: int) -> SceneBatch:
    """Feature ``column`` replaced by its mean over the batch's nonzero valid points (e.g. speed limits)."""
    if batch.map_polylines is None:
        return batch
    pl = batch.map_polylines.clone()
    col = pl[..., column]
    valid = batch.map_polylines_mask & (col != 0)
    mean = col[valid].mean() if bool(valid.any()) else col.new_zeros(())
    pl[..., column] = torch.where(valid, mean.expand_as(col), col)
    return batch.replace(map_polylines=pl)


def remove_bev(batch: SceneBatch) -> SceneBatch:
    """The BEV raster replaced by zeros."""
    return batch if batch.bev is None else batch.replace(bev=torch.zeros_like(batch.bev))


def default_interventions(batch: SceneBatch, map_features: Sequence[str] | None = None) -> dict[str, BatchIntervention]:
    """The input groups of ``batch``: target history, all neighbours and each neighbour type present,
    the whole map and each map attribute named in ``map_features`` (crosswalk and stop-line pieces,
    the zebra style, speed limits), and the BEV."""
    groups: dict[str, BatchIntervention] = {"history": zero_history, "neighbours": remove_neighbours}
    present = torch.unique(batch.neighbour_type[batch.neighbour_mask]).tolist()
    for t in present:
        name = AgentType(t).name.lower() if t in {a.value for a in AgentType} else str(t)
        groups[f"neighbours: {name}"] = lambda b, t=t: remove_neighbours(b, int(t))
    if batch.map_polylines is not None:
        groups["map"] = remove_map
        names = list(map_features or [])
        if "is_crosswalk" in names:
            groups["map: crosswalks"] = lambda b, c=names.index("is_crosswalk"): remove_polylines_where(b, c, 1.0)
        if "is_stop_line" in names:
            groups["map: stop lines"] = lambda b, c=names.index("is_stop_line"): remove_polylines_where(b, c, 1.0)
        if "lane_type" in names:
            groups["map: zebra style"] = lambda b, c=names.index("lane_type"): replace_map_value(b, c, 5.0, 3.0)
        if "speed_limit" in names:
            groups["map: speed limit"] = lambda b, c=names.index("speed_limit"): mean_map_value(b, c)
    if batch.bev is not None:
        groups["bev"] = remove_bev
    return groups
