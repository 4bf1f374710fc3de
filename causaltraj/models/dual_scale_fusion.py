"""Dual-scale information fusion: a CNN over the target and its neighbours → G^i."""

from __future__ import annotations

import torch
from torch import Tensor, nn


class DualScaleFusion(nn.Module):
    """Agents (target first, then neighbours) form a sequence of features; a kernel-1 convolution sees
    each agent alone (the individual scale) and a kernel-3 convolution sees groups of neighbouring
    slots (the interaction scale); masked max-pooling over agents and a linear layer give G (B × D)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.local = nn.Conv1d(dim, dim, 1)
        self.group = nn.Conv1d(dim, dim, 3, padding=1)
        self.out = nn.Linear(2 * dim, dim)

    def forward(self, target: Tensor, neighbours: Tensor, neighbour_mask: Tensor) -> Tensor:
        agents = torch.cat([target.unsqueeze(1), neighbours], 1)  # B × (1 + N) × D
        valid = torch.cat([torch.ones_like(neighbour_mask[:, :1]), neighbour_mask], 1)
        x = (agents * valid.unsqueeze(-1)).transpose(1, 2)
        feats = torch.cat([torch.relu(self.local(x)), torch.relu(self.group(x))], 1)  # B × 2D × (1 + N)
        feats = feats.masked_fill(~valid.unsqueeze(1), float("-inf")).amax(-1)
        return self.out(feats)
