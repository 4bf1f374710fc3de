"""Multimodal GRU encoder–decoder: history, neighbours and map polylines → K trajectories.

A host of the causal plug-in (encode → fuse → decode, :mod:`causaltraj.plugins.host`):

* encode: a GRU over the target history (X^h), a GRU over each neighbour history plus an agent-type
  embedding (T^h), a point-wise MLP with max-pooling over each map polyline (S^h);
* fuse: multi-head attention from the target token over neighbour and map tokens (the target token
  itself is always a key, so a scene without neighbours and map is well defined), then an MLP;
* decode: K learned mode embeddings condition a GRU unrolled over T_f steps that emits per-step
  displacements (summed into positions) and Laplace scales; an MLP scores the modes; two heads give
  lateral (3) and longitudinal (3) maneuver logits.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from einops import rearrange, repeat
from torch import Tensor, nn

from causaltraj.data.batch import AGENT_FEATURES, Prediction, SceneBatch
from causaltraj.plugins.host import SceneTokens

_NUM_AGENT_TYPES = 4


class GRUPredictor(nn.Module):
    """Args:
    future_steps: T_f.
    num_modes: K.
    hidden_dim: token width D.
    agent_features: F_a of the datamodule (6 for :data:`AGENT_FEATURES`).
    map_features: F_m of the datamodule's map points (8 on the synthetic benchmark).
    use_neighbours, use_map: switch branches off; ``use_map`` with a map-less dataset is an error.
    num_heads: attention heads in fuse.
    input_scale: multiplies positions/velocities before the encoders (metres are large numbers).
    """

    #: the modules that score the modes (what :func:`causaltraj.tasks.refit_mode_scores` refits)
    mode_score_heads: tuple[str, ...] = ("mode_score",)

    def __init__(
        self,
        future_steps: int = 12,
        num_modes: int = 6,
        hidden_dim: int = 64,
        agent_features: int = len(AGENT_FEATURES),
        map_features: int = 8,
        use_neighbours: bool = True,
        use_map: bool = True,
        num_heads: int = 4,
        input_scale: float = 0.1,
    ) -> None:
        super().__init__()
        d = hidden_dim
        self.future_steps, self.num_modes, self.hidden_dim = future_steps, num_modes, hidden_dim
        self.context_dim = hidden_dim
        self.use_neighbours, self.use_map, self.input_scale = use_neighbours, use_map, input_scale
        self.agent_in = nn.Linear(agent_features + 1, d)
        self.target_gru = nn.GRU(d, d, batch_first=True)
        self.neighbour_gru = nn.GRU(d, d, batch_first=True)
        self.type_embedding = nn.Embedding(_NUM_AGENT_TYPES + 1, d)  # last index: unknown
        self.map_point = nn.Sequential(nn.Linear(map_features, d), nn.ReLU(), nn.Linear(d, d))
        self.map_out = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, d))
        self.attention = nn.MultiheadAttention(d, num_heads, batch_first=True)
        self.fuse_mlp = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, d), nn.ReLU(), nn.Linear(d, d))
        self.mode_embedding = nn.Embedding(num_modes, d)
        self.decoder_gru = nn.GRU(d, d, batch_first=True)
        self.step_out = nn.Linear(d, 4)  # dx, dy, log scale x, log scale y
        self.mode_score = nn.Sequential(nn.Linear(2 * d, d), nn.ReLU(), nn.Linear(d, 1))
        self.lateral_head = nn.Linear(d, 3)
        self.longitudinal_head = nn.Linear(d, 3)

    # ---- host protocol
    def _scaled(self, x: Tensor) -> Tensor:
        return x * self.input_scale

    def _encode_agents(self, feats: Tensor, mask: Tensor, gru: nn.GRU) -> Tensor:
        """``… × T × F`` → ``… × D``: GRU final state over masked steps (masked inputs are zeroed)."""
        lead = feats.shape[:-2]
        x = torch.cat([self._scaled(feats) * mask.unsqueeze(-1), mask.unsqueeze(-1).to(feats.dtype)], -1)
        x = F.relu(self.agent_in(x.reshape(-1, *x.shape[-2:])))
        _, h = gru(x)
        return h[-1].reshape(*lead, -1)

    def encode_target(self, batch: SceneBatch) -> Tensor:
        """X^h alone (``B × D``), for history-level counterfactuals."""
        return self._encode_agents(batch.target_history, batch.target_history_mask, self.target_gru)

    def encode(self, batch: SceneBatch) -> SceneTokens:
        target = self._encode_agents(batch.target_history, batch.target_history_mask, self.target_gru)
        nb = self._encode_agents(batch.neighbour_history, batch.neighbour_history_mask, self.neighbour_gru)
        types = batch.neighbour_type.clamp(-1, _NUM_AGENT_TYPES - 1) % (_NUM_AGENT_TYPES + 1)
        nb = nb + self.type_embedding(types)
        # a conditional, not `mask & bool`, so the module stays TorchScript-compatible
        nb_mask = batch.neighbour_mask if self.use_neighbours else torch.zeros_like(batch.neighbour_mask)
        tokens = SceneTokens(target=target, neighbours=nb, neighbour_mask=nb_mask)
        if self.use_map:
            if batch.map_polylines is None or batch.map_polylines_mask is None:
                raise ValueError(
                    "GRUPredictor(use_map=True) got a batch without map polylines: this dataset "
                    "has no map; set use_map: false in the model config"
                )
            pts = batch.map_polylines.clone()
            pts[..., :2] = self._scaled(pts[..., :2])
            feat = self.map_point(pts)  # B × N_m × P × D
            feat = feat.masked_fill(~batch.map_polylines_mask.unsqueeze(-1), float("-inf")).amax(-2)
            feat = torch.where(batch.map_mask.unsqueeze(-1), feat, torch.zeros_like(feat))
            tokens.map, tokens.map_mask = self.map_out(feat), batch.map_mask
        return tokens

    def fuse(self, tokens: SceneTokens) -> Tensor:
        keys = [tokens.target.unsqueeze(1), tokens.neighbours]
        masks = [torch.ones_like(tokens.neighbour_mask[:, :1]), tokens.neighbour_mask]
        for extra, extra_mask in ((tokens.map, tokens.map_mask), (tokens.bev, tokens.bev_mask)):
            if extra is not None:
                keys.append(extra)
                masks.append(extra_mask)
        kv, valid = torch.cat(keys, 1), torch.cat(masks, 1)
        attended, _ = self.attention(tokens.target.unsqueeze(1), kv, kv, key_padding_mask=~valid)
        context = tokens.target + attended.squeeze(1)
        return context + self.fuse_mlp(context)

    def map_encoder_modules(self) -> list[nn.Module]:
        """The map encoder (frozen with the backdoor in step 2 of the two-step schedule)."""
        return [self.map_point, self.map_out]

    def decode_hidden(self, context: Tensor, batch: SceneBatch, copies: int = 1) -> Tensor:
        """Per-step states of the decoder GRU, ``B × K × T_f × D`` (``copies``·B rows in and out; the
        decoder draws no noise, so copies need no care)."""
        b, k, t = context.shape[0], self.num_modes, self.future_steps
        cond = context.unsqueeze(1) + self.mode_embedding.weight.unsqueeze(0)  # B × K × D
        inp = repeat(cond, "b k d -> (b k) t d", t=t)
        out, _ = self.decoder_gru(inp, rearrange(cond, "b k d -> 1 (b k) d").contiguous())
        return rearrange(out, "(b k) t d -> b k t d", b=b, k=k)

    def decode_readout(self, hidden: Tensor, context: Tensor, batch: SceneBatch) -> Prediction:
        """The output layer on decoder states ``B × K × T_f × D``: per-step displacements (summed into
        positions, m) and scales; mode scores and maneuver heads read ``context`` (``B × D``)."""
        b, k = context.shape[0], self.num_modes
        modes = self.mode_embedding.weight  # K × D
        step = self.step_out(hidden)  # B × K × T × 4
        traj = torch.cumsum(step[..., :2], dim=2)
        scales = F.softplus(step[..., 2:]) + 1e-3
        scores = self.mode_score(torch.cat([context.unsqueeze(1).expand(-1, k, -1), modes.expand(b, -1, -1)], -1))
        return Prediction(
            trajectories=traj,
            mode_logits=scores.squeeze(-1),
            scales=scales,
            lateral_logits=self.lateral_head(context),
            longitudinal_logits=self.longitudinal_head(context),
        )

    def decode(self, context: Tensor, batch: SceneBatch) -> Prediction:
        return self.decode_readout(self.decode_hidden(context, batch), context, batch)

    def forward(self, batch: SceneBatch) -> Prediction:
        return self.decode(self.fuse(self.encode(batch)), batch)
