"""The native CausalTraj model as a host: encoders (encode), multi-view attention, progressive and
dual-scale fusion into composite tokens (fuse), causal decoder (decode).

The causal interventions are not here: :class:`causaltraj.models.causaltraj.CausalTraj` wraps this
host in the same :class:`causaltraj.plugins.CausalWrapper` users put around their own predictors.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from causaltraj.data.batch import AGENT_FEATURES, Prediction, SceneBatch
from causaltraj.models.bev_encoder import BEVEncoder
from causaltraj.models.causal_decoder import CausalDecoder
from causaltraj.models.dual_scale_fusion import DualScaleFusion
from causaltraj.models.multi_view_attention import TargetedMultiViewAttention
from causaltraj.models.progressive_fusion import CrossModalProgressiveFusion
from causaltraj.models.spatial_encoder import SpatialEncoder
from causaltraj.models.temporal_encoder import TemporalEncoder
from causaltraj.plugins.host import SceneTokens


class CausalTrajHost(nn.Module):
    """Args:
        future_steps: T_f. num_modes: K. dim: D.
        agent_features, map_features: input widths; ``map_features=None`` switches the spatial branch off.
        bev_channels: raster channels; ``None`` switches the BEV branch off (ablation A).
        progressive_stages: T_rec (1 = single-stage anchor, ablation B).
        dual_scale: use dual-scale fusion (off = ablation C).
        spatial_layers: graph-attention layers of the spatial encoder.
    """

    def __init__(self, future_steps: int = 12, num_modes: int = 6, dim: int = 64,
                 agent_features: int = len(AGENT_FEATURES), map_features: int | None = 8,
                 bev_channels: int | None = 3, progressive_stages: int = 2, dual_scale: bool = True,
                 spatial_layers: int = 1, num_heads: int = 4) -> None:
        super().__init__()
        self.num_modes, self.context_dim, self.future_steps = num_modes, dim, future_steps
        self.temporal = TemporalEncoder(agent_features, dim)
        self.spatial = None if map_features is None else SpatialEncoder(map_features, dim, spatial_layers, num_heads)
        self.bev_encoder = None if bev_channels is None else BEVEncoder(bev_channels, dim)
        self.multi_view = TargetedMultiViewAttention(dim, num_heads)
        self.progressive = CrossModalProgressiveFusion(dim, num_modes, progressive_stages, num_heads)
        self.dual_scale = DualScaleFusion(dim) if dual_scale else None
        self.composite = nn.Sequential(nn.Linear(2 * dim if dual_scale else dim, dim), nn.ReLU(), nn.Linear(dim, dim))
        self.decoder = CausalDecoder(dim, future_steps)

    def encode_target(self, batch: SceneBatch) -> Tensor:
        """X^h alone (``B × D``): the counterfactual pass re-encodes only the target."""
        return self.temporal.encode_target(batch.target_history, batch.target_history_mask)

    def encode(self, batch: SceneBatch) -> SceneTokens:
        x, t = self.temporal(batch.target_history, batch.target_history_mask, batch.neighbour_history,
                             batch.neighbour_history_mask, batch.neighbour_type)
        tokens = SceneTokens(target=x, neighbours=t, neighbour_mask=batch.neighbour_mask)
        if self.spatial is not None:
            if batch.map_polylines is None or batch.map_polylines_mask is None:
                raise ValueError("CausalTrajHost has a spatial encoder (map_features set) but the batch has no "
                                 "map polylines: set map_features: null for a map-less dataset")
            tokens.map = self.spatial(batch.map_polylines, batch.map_polylines_mask)
            tokens.map_mask = batch.map_mask
        if self.bev_encoder is not None:
            if batch.bev is None:
                raise ValueError("CausalTrajHost has a BEV encoder (bev_channels set) but the batch has no BEV "
                                 "raster: enable the datamodule's BEV (with_bev: true) or set bev_channels: null")
            tokens.bev = self.bev_encoder(batch.bev)
            tokens.bev_mask = torch.ones(tokens.bev.shape[:2], dtype=torch.bool, device=tokens.bev.device)
        return tokens

    def fuse(self, tokens: SceneTokens) -> Tensor:
        """Composite tokens Ỹ, ``B × K × D``. The progressive fusion's endpoints of this call are kept
        in ``last_endpoints`` (rows as in ``tokens``) for the intention loss of :class:`CausalTraj`."""
        context, self.last_endpoints = self._fuse(tokens)
        return context

    def _fuse(self, tokens: SceneTokens) -> tuple[Tensor, Tensor]:
        x_attn = self.multi_view(tokens.target, tokens.map, tokens.map_mask, tokens.bev, tokens.neighbours,
                                 tokens.neighbour_mask)
        memory = [x_attn.unsqueeze(1), tokens.neighbours]
        masks = [torch.ones_like(tokens.neighbour_mask[:, :1]), tokens.neighbour_mask]
        for extra, extra_mask in ((tokens.map, tokens.map_mask), (tokens.bev, tokens.bev_mask)):
            if extra is not None:
                memory.append(extra)
                masks.append(extra_mask)
        q, endpoints = self.progressive(x_attn, torch.cat(memory, 1), torch.cat(masks, 1))
        parts = [q]
        if self.dual_scale is not None:
            g = self.dual_scale(x_attn, tokens.neighbours, tokens.neighbour_mask)
            parts.append(g.unsqueeze(1).expand_as(q))
        return self.composite(torch.cat(parts, -1)), endpoints

    def decode(self, context: Tensor, batch: SceneBatch) -> Prediction:
        traj, scales, logits, lateral, longitudinal = self.decoder(context)
        return Prediction(trajectories=traj, mode_logits=logits, scales=scales, lateral_logits=lateral,
                          longitudinal_logits=longitudinal)

    def forward(self, batch: SceneBatch) -> Prediction:
        return self.decode(self.fuse(self.encode(batch)), batch)
