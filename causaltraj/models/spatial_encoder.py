"""Spatial encoder: map polylines → spatial tokens S^h (paper: GRU over points, graph attention)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from causaltraj.layers.attention import SelfAttentionBlock


class SpatialEncoder(nn.Module):
    """A GRU runs over the points of each polyline (its state at the last valid point is the
    polyline's feature), then graph attention over the complete graph of a scene's polylines.

    Args:
        map_features: F_m. dim: D. num_layers: graph-attention layers. position_scale: multiplies x, y.
        dropout: of the graph-attention blocks' residual updates (training only).

    ``polylines`` B × N_m × P × F_m, ``mask`` B × N_m × P → tokens B × N_m × D (0 at padding).
    """

    def __init__(
        self,
        map_features: int,
        dim: int,
        num_layers: int = 1,
        num_heads: int = 4,
        position_scale: float = 0.1,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        self.position_scale = position_scale
        self.point_in = nn.Linear(map_features, dim)
        self.gru = nn.GRU(dim, dim, batch_first=True)
        self.graph = nn.ModuleList(SelfAttentionBlock(dim, num_heads, dropout=dropout) for _ in range(num_layers))

    def forward(self, polylines: Tensor, mask: Tensor) -> Tensor:
        b, n, p, f = polylines.shape
        x = polylines.clone()
        x[..., :2] = x[..., :2] * self.position_scale
        h, _ = self.gru(torch.relu(self.point_in(x * mask.unsqueeze(-1))).reshape(b * n, p, -1))
        last = (mask.long() * torch.arange(1, p + 1, device=mask.device)).argmax(-1).reshape(b * n)
        tokens = h[torch.arange(b * n, device=h.device), last].reshape(b, n, -1)
        valid = mask.any(-1)
        tokens = tokens * valid.unsqueeze(-1)
        for layer in self.graph:
            tokens = layer(tokens, valid)
        return tokens
