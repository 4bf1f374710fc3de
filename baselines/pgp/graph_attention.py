"""Attention with a key mask per query (``B × Q × N``): graph attention over lane-graph neighbourhoods
and agent → node attention within a radius, on the blocks of :mod:`causaltraj.layers.attention`."""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor

from causaltraj.layers.attention import CrossAttentionBlock, MaskedMultiHeadAttention


class PerQueryMaskedAttention(MaskedMultiHeadAttention):
    """:class:`MaskedMultiHeadAttention` whose ``mask`` is ``B × Q × N`` (key n is visible to query q
    where true). Every query row must have a valid key."""

    def forward(self, query: Tensor, keys: Tensor, mask: Tensor) -> Tensor:
        b, nq, d = query.shape
        h = self.num_heads
        q = self.q(query).view(b, nq, h, d // h).transpose(1, 2)
        k, v = self.kv(keys).view(b, keys.shape[1], 2, h, d // h).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask[:, None])
        return self.out(out.transpose(1, 2).reshape(b, nq, d))


class GraphAttentionBlock(CrossAttentionBlock):
    """Pre-norm attention + feed-forward with residuals, queries ``B × Q × D`` over keys ``B × N × D``
    with a per-query mask ``B × Q × N``. A query with no visible key gets no attention update. With
    keys = queries and mask = adjacency this is one graph-attention layer (GAT-style neighbourhoods)."""

    def __init__(self, dim: int, num_heads: int = 4, ff_mult: int = 2) -> None:
        super().__init__(dim, num_heads, ff_mult)
        self.attn = PerQueryMaskedAttention(dim, num_heads)

    def forward(self, query: Tensor, keys: Tensor, mask: Tensor) -> Tensor:
        any_key = mask.any(-1, keepdim=True)  # B × Q × 1
        safe = mask | ~any_key  # attend to everything (then discard) where nothing is visible
        out = self.attn(self.norm_q(query), self.norm_kv(keys), safe)
        query = query + out * any_key
        return query + self.ff(self.norm_ff(query))
