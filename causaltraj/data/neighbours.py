"""Neighbour selection shared by the dataset readers."""

from __future__ import annotations

import torch


def nearest_rows(local_xy: torch.Tensor, mask: torch.Tensor, k: int | None) -> torch.Tensor:
    """Indices (into rows 1..) of the ``k`` neighbours nearest to the origin at their last observed
    step, nearest first; all of them, in their original order, when ``k`` is None or not smaller."""
    n = local_xy.shape[0] - 1
    if k is None or n <= k:
        return torch.arange(1, n + 1)
    steps = torch.arange(mask.shape[1])
    last = (mask[1:].long() * (steps + 1)).argmax(1)  # last valid step of each neighbour
    dist = local_xy[1:].gather(1, last[:, None, None].expand(-1, 1, 2)).squeeze(1).norm(dim=-1)
    return dist.topk(k, largest=False).indices + 1
