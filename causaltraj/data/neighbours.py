"""Neighbour selection shared by the dataset readers."""

from __future__ import annotations

import torch


def distance_at_last_step(xy: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Distance (m) from the origin of each agent at its own last observed step: the nearness rule
    of every neighbour cap. ``xy`` ``... × T × 2`` (target frame), ``mask`` ``... × T`` → ``...``."""
    steps = torch.arange(mask.shape[-1], device=mask.device)
    last = (mask.long() * (steps + 1)).argmax(-1)  # last valid step of each agent
    return xy.gather(-2, last[..., None, None].expand(*last.shape, 1, 2)).squeeze(-2).norm(dim=-1)


def nearest_rows(local_xy: torch.Tensor, mask: torch.Tensor, k: int | None) -> torch.Tensor:
    """Indices (into rows 1..) of the ``k`` neighbours nearest to the origin at their last observed
    step, nearest first; all of them, in their original order, when ``k`` is None or not smaller."""
    n = local_xy.shape[0] - 1
    if k is None or n <= k:
        return torch.arange(1, n + 1)
    return distance_at_last_step(local_xy[1:], mask[1:]).topk(k, largest=False).indices + 1
