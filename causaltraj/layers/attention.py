"""Masked attention blocks on ``scaled_dot_product_attention`` (fused kernels, boolean masks)."""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor, nn


class MaskedMultiHeadAttention(nn.Module):
    """Multi-head attention of queries ``B × Q × D`` over keys ``B × N × D`` valid where ``mask``
    (``B × N`` bool). Every row of ``mask`` must have a valid key (the blocks below ensure it)."""

    def __init__(self, dim: int, num_heads: int = 4) -> None:
        super().__init__()
        if dim % num_heads:
            raise ValueError(f"dim {dim} is not divisible by num_heads {num_heads}")
        self.num_heads = num_heads
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(dim, 2 * dim)
        self.out = nn.Linear(dim, dim)

    def forward(self, query: Tensor, keys: Tensor, mask: Tensor) -> Tensor:
        b, nq, d = query.shape
        h = self.num_heads
        q = self.q(query).view(b, nq, h, d // h).transpose(1, 2)
        k, v = self.kv(keys).view(b, keys.shape[1], 2, h, d // h).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask[:, None, None, :])
        return self.out(out.transpose(1, 2).reshape(b, nq, d))


def residual_dropout(p: float) -> nn.Module:
    """``nn.Dropout(p)``, or ``nn.Identity`` for ``p = 0`` (no mask drawn: the unregularised
    model computes exactly what it did without the option). Neither holds state, so checkpoints
    load whatever ``p`` is. Raises ``ValueError`` unless ``0 ≤ p < 1``."""
    if not 0.0 <= p < 1.0:
        raise ValueError(f"dropout must be in [0, 1), got {p!r}")
    return nn.Dropout(p) if p > 0 else nn.Identity()


class CrossAttentionBlock(nn.Module):
    """Pre-norm cross-attention + feed-forward with residuals: queries ``B × Q × D`` attend to
    ``B × N × D`` keys where ``mask`` (``B × N`` bool) is true. A query row whose keys are all masked
    gets no attention update (instead of the NaN that softmax over nothing would give).
    ``dropout``: the probability of zeroing each unit of the attention's and the feed-forward's
    update before it is added to the residual (training only)."""

    def __init__(self, dim: int, num_heads: int = 4, ff_mult: int = 2, dropout: float = 0.0) -> None:
        super().__init__()
        self.norm_q, self.norm_kv, self.norm_ff = nn.LayerNorm(dim), nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.attn = MaskedMultiHeadAttention(dim, num_heads)
        self.ff = nn.Sequential(nn.Linear(dim, ff_mult * dim), nn.GELU(), nn.Linear(ff_mult * dim, dim))
        self.dropout = residual_dropout(dropout)

    def forward(self, query: Tensor, keys: Tensor, mask: Tensor) -> Tensor:
        any_key = mask.any(-1)  # B
        safe = mask | ~any_key.unsqueeze(-1)  # attend to padding (then discard) where nothing is valid
        out = self.attn(self.norm_q(query), self.norm_kv(keys), safe)
        query = query + self.dropout(out) * any_key[:, None, None]
        return query + self.dropout(self.ff(self.norm_ff(query)))


class SelfAttentionBlock(CrossAttentionBlock):
    """Self-attention over a token set with a validity mask (``B × N``); padded tokens come out 0."""

    def forward(self, tokens: Tensor, mask: Tensor) -> Tensor:  # type: ignore[override]
        return super().forward(tokens, tokens, mask) * mask.unsqueeze(-1)
