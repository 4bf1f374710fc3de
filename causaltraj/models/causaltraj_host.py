"""The native CausalTraj model as a host: encoders (encode), multi-view attention, progressive and
dual-scale fusion into composite tokens (fuse), causal decoder (decode).

The causal interventions are not here: :class:`causaltraj.models.causaltraj.CausalTraj` wraps this
host in the same :class:`causaltraj.plugins.CausalWrapper` users put around their own predictors.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
from torch import Tensor, nn

from causaltraj.data.batch import AGENT_FEATURES, Prediction, SceneBatch
from causaltraj.data.bev import agent_layer
from causaltraj.layers.attention import residual_dropout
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
    bev_counterfactual: what the counterfactual pass do(X = X_c) sees of the BEV, whose agent
        layer was drawn from the *factual* target history: ``redraw`` (default) rasterises the
        agent channels again from the neighbours and the counterfactual history (the target is
        left out for a token-level counterfactual, which has no history), with
        :func:`causaltraj.data.bev.agent_layer` — the synthetic benchmark's layout; ``mask`` zeroes
        the agent channels (any layout; the neighbours then reach that pass through T^h only);
        ``none`` keeps the factual raster (the history leaks into the counterfactual — for
        ablations only).
    bev_agent_channels: the raster channels drawn from agent positions (synthetic: channel 0).
    bev_resolution: metres per BEV cell (for ``redraw``).
    score_trajectories: mode scores read each mode's decoded trajectory beside its composite token
        (:class:`CausalDecoder`); only with several modes (one mode needs no score).
    score_shapes_tokens: let the mode score's gradient reach the composite tokens (off: it trains
        the score head only).
    context_norm: ``none``, ``layer`` or ``batch``: the decoder's normalisation of its context (:class:`CausalDecoder`).
    mode_embeddings: the decoder adds a learned embedding per mode to its context (:class:`CausalDecoder`).
    input_scale: multiplies the agents' positions and velocities (m, m/s) before the temporal encoder.
    output_scale: metres per unit of the decoder's outputs (steps and Laplace scales, :class:`CausalDecoder`).
    dropout: in training, the probability of zeroing each unit of every attention block's residual
        update (multi-view attention, progressive fusion, the spatial encoder's graph attention) and
        of the composite tokens Ỹ before the decoder; 0 (default) draws no mask at all. In the
        wrapped model the factual and counterfactual passes draw independent masks.
    composite_residual: the composite tokens are Q + MLP([Q, G]) instead of MLP([Q, G]), so the
        progressive fusion's mode tokens (and through them the target's encoding) reach the decoder
        past the ReLU bottleneck, as the GRU baseline's context does (off by default: the paper's
        composition, bit for bit).
    """

    def __init__(
        self,
        future_steps: int = 12,
        num_modes: int = 6,
        dim: int = 64,
        agent_features: int = len(AGENT_FEATURES),
        map_features: int | None = 8,
        bev_channels: int | None = 3,
        progressive_stages: int = 2,
        dual_scale: bool = True,
        spatial_layers: int = 1,
        num_heads: int = 4,
        bev_counterfactual: Literal["redraw", "mask", "none"] = "redraw",
        bev_agent_channels: Sequence[int] = (0,),
        bev_resolution: float = 2.0,
        score_trajectories: bool = True,
        score_shapes_tokens: bool = True,
        context_norm: Literal["none", "layer", "batch"] = "none",
        mode_embeddings: bool = False,
        input_scale: float = 0.1,
        output_scale: float = 10.0,
        dropout: float = 0.0,
        composite_residual: bool = False,
    ) -> None:
        super().__init__()
        if bev_counterfactual not in ("redraw", "mask", "none"):
            raise ValueError(f"bev_counterfactual must be 'redraw', 'mask' or 'none', got {bev_counterfactual!r}")
        self.bev_counterfactual, self.bev_resolution = bev_counterfactual, bev_resolution
        self.bev_agent_channels = [int(c) for c in bev_agent_channels]
        self.num_modes, self.context_dim, self.future_steps = num_modes, dim, future_steps
        self.temporal = TemporalEncoder(agent_features, dim, input_scale)
        self.context_dropout = residual_dropout(dropout)  # checks 0 ≤ dropout < 1 first
        self.spatial = (
            None
            if map_features is None
            else SpatialEncoder(map_features, dim, spatial_layers, num_heads, dropout=dropout)
        )
        self.bev_encoder = None if bev_channels is None else BEVEncoder(bev_channels, dim)
        self.multi_view = TargetedMultiViewAttention(dim, num_heads, dropout=dropout)
        self.progressive = CrossModalProgressiveFusion(dim, num_modes, progressive_stages, num_heads, dropout=dropout)
        self.dual_scale = DualScaleFusion(dim) if dual_scale else None
        self.composite = nn.Sequential(nn.Linear(2 * dim if dual_scale else dim, dim), nn.ReLU(), nn.Linear(dim, dim))
        self.composite_residual = composite_residual
        self.decoder = CausalDecoder(
            dim,
            future_steps,
            score_trajectories=score_trajectories and num_modes > 1,
            score_shapes_tokens=score_shapes_tokens,
            context_norm=context_norm,
            mode_embeddings=num_modes if mode_embeddings else 0,
            output_scale=output_scale,
        )

    def encode_target(self, batch: SceneBatch) -> Tensor:
        """X^h alone (``B × D``): the counterfactual pass re-encodes only the target."""
        return self.temporal.encode_target(batch.target_history, batch.target_history_mask)

    @property
    def mode_score_heads(self) -> list[str]:
        """The decoder's score MLP and, when modes are scored from their trajectories, its
        trajectory embedding (what :func:`causaltraj.tasks.refit_mode_scores` refits)."""
        return ["decoder.score"] + (["decoder.trajectory_embed"] if self.decoder.trajectory_embed is not None else [])

    def map_encoder_modules(self) -> list[nn.Module]:
        """The spatial encoder (frozen with the backdoor in step 2 of the two-step schedule)."""
        return [] if self.spatial is None else [self.spatial]

    def counterfactual_bev(self, batch: SceneBatch, cf_batch: SceneBatch | None) -> Tensor:
        """The raster of do(X = X_c), ``B × C × H × W``: the agent channels redrawn from the
        neighbours and ``cf_batch``'s target history (no target where ``cf_batch`` is ``None``), or
        zeroed (``mask``). Nothing of the factual target history remains in it."""
        assert batch.bev is not None
        bev = batch.bev.clone()
        ch = self.bev_agent_channels
        if self.bev_counterfactual == "mask":
            bev[:, ch] = 0.0
            return bev
        if bev.shape[-1] != bev.shape[-2]:
            raise ValueError(
                f"bev_counterfactual='redraw' redraws the synthetic benchmark's square agent raster "
                f"(causaltraj.data.bev), but this raster is {tuple(bev.shape[-2:])}: set "
                "bev_counterfactual: mask (and bev_agent_channels), or none for a raster that holds "
                "nothing of the target's history"
            )
        xy, mask = batch.neighbour_history[..., :2], batch.neighbour_history_mask & batch.neighbour_mask.unsqueeze(-1)
        if cf_batch is not None:
            xy = torch.cat([cf_batch.target_history[:, None, :, :2], xy], 1)
            mask = torch.cat([cf_batch.target_history_mask[:, None], mask], 1)
        layer = agent_layer(xy, mask, bev.shape[-1], self.bev_resolution)
        bev[:, ch] = layer.unsqueeze(1).expand(-1, len(ch), -1, -1)
        return bev

    def counterfactual_scene(self, tokens: SceneTokens, batch: SceneBatch, cf_batch: SceneBatch | None) -> SceneTokens:
        """Wrapper hook: the counterfactual pass's tokens with the BEV tokens of
        :meth:`counterfactual_bev` (``tokens.target`` is already X_c)."""
        if self.bev_encoder is None or batch.bev is None or self.bev_counterfactual == "none":
            return tokens
        return tokens.replace(bev=self.bev_encoder(self.counterfactual_bev(batch, cf_batch)))

    def encode(self, batch: SceneBatch) -> SceneTokens:
        x, t = self.temporal(
            batch.target_history,
            batch.target_history_mask,
            batch.neighbour_history,
            batch.neighbour_history_mask,
            batch.neighbour_type,
        )
        tokens = SceneTokens(target=x, neighbours=t, neighbour_mask=batch.neighbour_mask)
        if self.spatial is not None:
            if batch.map_polylines is None or batch.map_polylines_mask is None:
                raise ValueError(
                    "CausalTrajHost has a spatial encoder (map_features set) but the batch has no "
                    "map polylines: set map_features: null for a map-less dataset"
                )
            tokens.map = self.spatial(batch.map_polylines, batch.map_polylines_mask)
            tokens.map_mask = batch.map_mask
        if self.bev_encoder is not None:
            if batch.bev is None:
                raise ValueError(
                    "CausalTrajHost has a BEV encoder (bev_channels set) but the batch has no BEV "
                    "raster: enable the datamodule's BEV (with_bev: true) or set bev_channels: null"
                )
            tokens.bev = self.bev_encoder(batch.bev)
            tokens.bev_mask = torch.ones(tokens.bev.shape[:2], dtype=torch.bool, device=tokens.bev.device)
        return tokens

    def fuse(self, tokens: SceneTokens) -> Tensor:
        """Composite tokens Ỹ, ``B × K × D``. The progressive fusion's endpoints of this call are kept
        in ``last_endpoints`` (rows as in ``tokens``) for the intention loss of :class:`CausalTraj`."""
        context, self.last_endpoints = self._fuse(tokens)
        return context

    def _fuse(self, tokens: SceneTokens) -> tuple[Tensor, Tensor]:
        x_attn = self.multi_view(
            tokens.target, tokens.map, tokens.map_mask, tokens.bev, tokens.neighbours, tokens.neighbour_mask
        )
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
        composite = self.composite(torch.cat(parts, -1))
        if self.composite_residual:
            composite = q + composite
        return self.context_dropout(composite), endpoints

    def decode_hidden(self, context: Tensor, batch: SceneBatch, copies: int = 1) -> Tensor:
        """The causal decoder's per-step GRU states, ``B × K × T_f × D`` (no noise is drawn)."""
        return self.decoder.hidden(context)

    def decode_readout(self, hidden: Tensor, context: Tensor, batch: SceneBatch) -> Prediction:
        traj, scales, logits, lateral, longitudinal = self.decoder.readout(hidden, context)
        return Prediction(
            trajectories=traj,
            mode_logits=logits,
            scales=scales,
            lateral_logits=lateral,
            longitudinal_logits=longitudinal,
        )

    def decode(self, context: Tensor, batch: SceneBatch) -> Prediction:
        return self.decode_readout(self.decode_hidden(context, batch), context, batch)

    def forward(self, batch: SceneBatch) -> Prediction:
        return self.decode(self.fuse(self.encode(batch)), batch)
