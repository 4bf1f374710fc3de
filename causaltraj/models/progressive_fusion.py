"""Cross-modal progressive fusion: anchor-free queries refined over T_rec stages into Q^i.

K learned mode queries Q_0 (anchor-free) are conditioned on X_attn; at each stage they attend to the
scene (X_attn and the spatial, BEV and temporal tokens), attend to each other, and predict an
intended endpoint — the adaptive anchor — whose embedding becomes part of the next stage's query.
The endpoints of every stage are returned for the intention loss L_int.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from causaltraj.layers.attention import CrossAttentionBlock, SelfAttentionBlock


class CrossModalProgressiveFusion(nn.Module):
    """Args: dim: D. num_modes: K. stages: T_rec (1 = the single-stage anchor of ablation B).
    dropout: of the attention blocks' residual updates (training only)."""

    def __init__(self, dim: int, num_modes: int, stages: int = 2, num_heads: int = 4, dropout: float = 0.0) -> None:
        super().__init__()
        self.queries = nn.Parameter(torch.randn(num_modes, dim) * 0.1)
        self.scene = nn.ModuleList(CrossAttentionBlock(dim, num_heads, dropout=dropout) for _ in range(stages))
        self.modes = nn.ModuleList(SelfAttentionBlock(dim, num_heads, dropout=dropout) for _ in range(stages))
        self.endpoint = nn.ModuleList(nn.Linear(dim, 2) for _ in range(stages))
        self.anchor_embed = nn.Sequential(nn.Linear(2, dim), nn.ReLU(), nn.Linear(dim, dim))

    def forward(self, x_attn: Tensor, memory: Tensor, memory_mask: Tensor) -> tuple[Tensor, Tensor]:
        """``x_attn`` B × D, ``memory`` B × M × D → Q B × K × D and endpoints B × stages × K × 2
        (target frame, in units of 10 m)."""
        b = x_attn.shape[0]
        q = self.queries.unsqueeze(0) + x_attn.unsqueeze(1)
        all_modes = torch.ones(b, q.shape[1], dtype=torch.bool, device=q.device)
        endpoints = []
        for scene, modes, head in zip(self.scene, self.modes, self.endpoint):
            q = modes(scene(q, memory, memory_mask), all_modes)
            anchor = head(q)
            endpoints.append(anchor)
            q = q + self.anchor_embed(anchor)
        return q, torch.stack(endpoints, 1)
