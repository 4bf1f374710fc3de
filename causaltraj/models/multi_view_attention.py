"""Targeted multi-view attention: the target token X^h queries spatial, BEV and temporal tokens."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from causaltraj.layers.attention import CrossAttentionBlock


class TargetedMultiViewAttention(nn.Module):
    """X_s = Attn(X^h, S^{h,i}), X_b = Attn(X^h, B^h), X_t = Attn(X^h, T^h); an MLP aggregates
    [X^h, X_s, X_b, X_t] into X_attn^i. An absent view (no map, no BEV) contributes zeros.

    All inputs ``B × … × D``; returns ``B × D``. ``dropout``: of the attention blocks' residual updates.
    """

    def __init__(self, dim: int, num_heads: int = 4, dropout: float = 0.0) -> None:
        super().__init__()
        self.spatial = CrossAttentionBlock(dim, num_heads, dropout=dropout)
        self.bev = CrossAttentionBlock(dim, num_heads, dropout=dropout)
        self.temporal = CrossAttentionBlock(dim, num_heads, dropout=dropout)
        self.aggregate = nn.Sequential(nn.Linear(4 * dim, dim), nn.ReLU(), nn.Linear(dim, dim))

    def forward(
        self,
        target: Tensor,
        spatial: Tensor | None,
        spatial_mask: Tensor | None,
        bev: Tensor | None,
        temporal: Tensor,
        temporal_mask: Tensor,
    ) -> Tensor:
        q = target.unsqueeze(1)
        zeros = torch.zeros_like(target)
        x_s = zeros if spatial is None else self.spatial(q, spatial, spatial_mask).squeeze(1) - target
        x_b = (
            zeros
            if bev is None
            else self.bev(q, bev, torch.ones(bev.shape[:2], dtype=torch.bool, device=bev.device)).squeeze(1) - target
        )
        x_t = self.temporal(q, temporal, temporal_mask).squeeze(1) - target
        return target + self.aggregate(torch.cat([target, x_s, x_b, x_t], -1))
