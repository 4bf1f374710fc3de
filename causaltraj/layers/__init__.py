"""Building blocks shared by models and plug-ins (no dependency on either)."""

from causaltraj.layers.attention import CrossAttentionBlock, MaskedMultiHeadAttention, SelfAttentionBlock

__all__ = ["CrossAttentionBlock", "MaskedMultiHeadAttention", "SelfAttentionBlock"]
