"""Causal decoder: composite tokens → K trajectories, scales, mode and maneuver probabilities.

The composite token Ỹ = MLP([Q^i, G^i]) is built in the host's fuse step (so that the wrapper can
average it over strata and subtract its counterfactual twin); this module decodes Y = Ỹ − Ỹ_c with
a GRU unrolled over the horizon, per mode.

Mode scores read each mode's decoded trajectory beside its composite token. Scored from the token
alone (the first version), the 20-mode model on ETH/UCY learnt uniform mode probabilities and ranked
one of its worst modes first, although its tokens differ across modes about as much as across scenes
(``causaltraj eval modes``; docs/real_data.md, "Why the native model lost"): the score MLP did not
learn which trajectory the decoder's GRU makes of a token. The trajectory enters detached: the score
learns to rank the modes and does not pull them towards what is easy to rank. Where the joint fit
still leaves the ranking near chance (ETH/UCY with univ held out), refitting ``score`` and
``trajectory_embed`` on the frozen model recovers it (:func:`causaltraj.tasks.refit_mode_scores`).
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F
from einops import rearrange, repeat
from torch import Tensor, nn


class CausalDecoder(nn.Module):
    """``context`` B × K × D → trajectories B × K × T × 2 (m), scales, mode logits B × K, and
    lateral / longitudinal maneuver logits (B × 3 each) from the mode-pooled context.

    ``context_norm``: ``layer`` (a LayerNorm over the features of each token) or ``batch`` (a
    BatchNorm of each feature over the batch's tokens, running statistics in eval) before every use
    of the context (the GRU's input and initial state, the scores, the maneuver heads); ``none``
    (default) leaves it as the fusion made it. Neither norm helped the native model on ETH/UCY
    (docs/real_data.md, "The fix"); they stay as options for other datasets.

    ``mode_embeddings``: K > 0 adds a learned embedding per mode (``K × D``) to the context after
    the norm — the identity of mode k stays put, as in the GRU baseline, instead of arising only from
    small differences between the progressive fusion's mode tokens; 0 (default) adds none."""

    def __init__(
        self,
        dim: int,
        future_steps: int,
        output_scale: float = 10.0,
        score_trajectories: bool = True,
        score_shapes_tokens: bool = True,
        context_norm: Literal["none", "layer", "batch"] = "none",
        mode_embeddings: int = 0,
    ) -> None:
        super().__init__()
        self.future_steps, self.output_scale = future_steps, output_scale
        self.score_shapes_tokens = score_shapes_tokens
        self.gru = nn.GRU(dim, dim, batch_first=True)
        self.step = nn.Linear(dim, 4)
        self.score = nn.Sequential(nn.Linear(dim, dim), nn.ReLU(), nn.Linear(dim, 1))
        self.lateral = nn.Linear(dim, 3)
        self.longitudinal = nn.Linear(dim, 3)
        # created last, so that every other weight draws the same initial values as without it
        self.trajectory_embed = (
            nn.Sequential(nn.Linear(2 * future_steps, dim), nn.ReLU(), nn.Linear(dim, dim))
            if score_trajectories
            else None
        )
        # after trajectory_embed for the same reason; a LayerNorm starts as the identity up to scale
        if context_norm not in ("none", "layer", "batch"):
            raise ValueError(f"context_norm must be 'none', 'layer' or 'batch', got {context_norm!r}")
        norms = {"layer": lambda: nn.LayerNorm(dim), "batch": lambda: nn.BatchNorm1d(dim)}
        self.context_norm = norms[context_norm]() if context_norm != "none" else None
        # N(0, 1) as nn.Embedding's (the GRU baseline's mode embedding): large next to the token's
        # mode-to-mode differences from the start
        self.mode_embedding = nn.Parameter(torch.randn(mode_embeddings, dim)) if mode_embeddings else None

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:
        # weights saved before modes were scored from their trajectories (no trajectory_embed): load
        # them as the model they were trained as, token-only scores, so they predict as before
        # (a state dict without this decoder at all, e.g. a partial non-strict load, changes nothing)
        holds_decoder = any(k.startswith(prefix + "score.") for k in state_dict)
        has_scorer = any(k.startswith(prefix + "trajectory_embed.") for k in state_dict)
        if self.trajectory_embed is not None and holds_decoder and not has_scorer:
            self.trajectory_embed = None
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def _normed(self, context: Tensor) -> Tensor:
        if isinstance(self.context_norm, nn.BatchNorm1d):
            # over every token of the batch (B·K rows); hidden() and readout() both normalise, so
            # in training the running statistics take two (equal) updates per step
            context = self.context_norm(context.flatten(0, -2)).view_as(context)
        elif self.context_norm is not None:
            context = self.context_norm(context)
        return context if self.mode_embedding is None else context + self.mode_embedding

    def hidden(self, context: Tensor) -> Tensor:
        """Per-step GRU states ``B × K × T × D`` (the decoder's last nonlinearity)."""
        context = self._normed(context)
        b, k, _ = context.shape
        h0 = rearrange(context, "b k d -> 1 (b k) d").contiguous()
        out, _ = self.gru(repeat(context, "b k d -> (b k) t d", t=self.future_steps), h0)
        return rearrange(out, "(b k) t d -> b k t d", b=b)

    def readout(self, hidden: Tensor, context: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
        """Output layer on states ``B × K × T × D``: trajectories (m) and scales; mode and maneuver
        logits from ``context`` (``B × K × D``)."""
        context = self._normed(context)
        step = self.step(hidden)
        traj = torch.cumsum(step[..., :2], 2) * self.output_scale
        scales = (F.softplus(step[..., 2:]) + 1e-3) * self.output_scale
        pooled = context.amax(1)
        # without score_shapes_tokens the mode score's gradient stops at the token: the token also
        # drives that mode's trajectory, and pushing it towards a higher score moves the trajectory
        score_in = context if self.score_shapes_tokens else context.detach()
        if self.trajectory_embed is not None:  # positions in output units (10 m), detached: see the module doc
            score_in = score_in + self.trajectory_embed((traj.detach() / self.output_scale).flatten(-2))
        return traj, scales, self.score(score_in).squeeze(-1), self.lateral(pooled), self.longitudinal(pooled)

    def forward(self, context: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
        return self.readout(self.hidden(context), context)
