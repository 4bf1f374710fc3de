"""CausalTraj, the paper's full model: :class:`CausalTrajHost` inside :class:`CausalWrapper`.

The causal parts are the plug-in classes users wrap around their own predictors — one implementation
of each mechanism: the diffusion backdoor stratifies the spatial tokens, the counterfactual replaces
the target's history by zeros (``zero_history``, the paper's wording) and reruns multi-view
attention, progressive fusion and dual-scale fusion — with the BEV's agent layer redrawn from the
counterfactual history, so that pass sees nothing of the factual one — and the decoder reads Ỹ − Ỹ_c
(``combine="context"``, the paper's reading; the other options of CausalWrapper apply as well).

Objective (with :class:`causaltraj.tasks.TrajectoryLoss`): L = λ_int·L_int + λ_0·L0 + λ_1·L_NLL
(+ L_back in the backdoor stages). L_int is the winner-takes-all distance between the progressive
fusion's intended endpoints (every stage, factual pass) and the ground-truth final position;
λ_int = ``intention_weight`` is fixed, λ_0 and λ_1 are learnable (see TrajectoryLoss). λ_traj of the
paper is absorbed in λ_0, λ_1.

Ablations (paper Table 7): A no BEV encoder; B single-stage anchor (T_rec = 1); C no dual-scale
fusion; D no causal inference (no backdoor, no counterfactual, no dual-scale: the plain path);
E the full model.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
from torch import Tensor

from causaltraj.data.batch import AGENT_FEATURES, Prediction, SceneBatch
from causaltraj.metrics.functional import last_valid_index
from causaltraj.models.causaltraj_host import CausalTrajHost
from causaltraj.plugins.counterfactual import CounterfactualName
from causaltraj.plugins.diffusion import DiffusionBackdoor
from causaltraj.plugins.wrapper import CausalWrapper, Combine

Variant = Literal["A", "B", "C", "D", "E"]


class CausalTraj(CausalWrapper):
    """Args:
    future_steps, num_modes, dim, agent_features, map_features, bev_channels: as CausalTrajHost
        (``map_features=None`` / ``bev_channels=None`` for datasets without map / raster).
    variant: ablation A–E (E = full).
    n_strata: n. sample_steps, strength, diffusion_steps, denoiser_layers: of the DiffusionBackdoor.
    counterfactual: strategy of the counterfactual pass.
    combine: how the two passes are combined (:class:`CausalWrapper`); ``context`` is the paper's
        reading (the decoder reads Ỹ − Ỹ_c of the composite tokens) and stays this model's default.
    bev_counterfactual, bev_agent_channels, bev_resolution: what the counterfactual pass sees of
        the BEV's agent layers, which were drawn from the factual history: ``redraw`` (default;
        the synthetic benchmark's raster), ``mask`` (any raster: nuScenes' agent channels 3–5) or
        ``none`` (a raster without the target, e.g. the highway occupancy grid), see
        :class:`CausalTrajHost`.
    progressive_stages: T_rec of the full model.
    score_trajectories: mode scores read the decoded trajectories too (see CausalDecoder).
    score_shapes_tokens: the mode score's gradient reaches the composite tokens (see CausalTrajHost).
    context_norm: ``none``, ``layer`` or ``batch``: the decoder's normalisation of its context (see CausalDecoder).
    mode_embeddings: the decoder adds a learned embedding per mode to its context (see CausalDecoder).
    input_scale: multiplies positions and velocities before the temporal encoder (see CausalTrajHost).
    output_scale: metres per unit of the decoder's outputs (see CausalTrajHost).
    dropout: of the attention blocks' residual updates and the composite tokens, in training (see CausalTrajHost).
    composite_residual: composite tokens Q + MLP([Q, G]) (see CausalTrajHost; off: the paper's MLP([Q, G])).
    stage: ``joint``, ``backdoor`` (step 1) or ``causal`` (step 2), see CausalWrapper.
    intention_weight: λ_int.
    backdoor_loss: ``norm`` (the paper's E‖ε − ε_θ‖) or ``squared``, see DiffusionBackdoor.
    """

    def __init__(
        self,
        future_steps: int = 12,
        num_modes: int = 6,
        dim: int = 64,
        agent_features: int = len(AGENT_FEATURES),
        map_features: int | None = 8,
        bev_channels: int | None = 3,
        variant: Variant = "E",
        n_strata: int = 3,
        sample_steps: int = 2,
        strength: float = 0.2,
        diffusion_steps: int = 100,
        denoiser_layers: int = 1,
        counterfactual: CounterfactualName = "zero_history",
        progressive_stages: int = 2,
        stage: Literal["joint", "backdoor", "causal"] = "joint",
        intention_weight: float = 0.5,
        combine: Combine = "context",
        bev_counterfactual: Literal["redraw", "mask", "none"] = "redraw",
        bev_agent_channels: Sequence[int] = (0,),
        bev_resolution: float = 2.0,
        backdoor_loss: Literal["norm", "squared"] = "norm",
        score_trajectories: bool = True,
        score_shapes_tokens: bool = True,
        context_norm: Literal["none", "layer", "batch"] = "none",
        mode_embeddings: bool = False,
        input_scale: float = 0.1,
        output_scale: float = 10.0,
        dropout: float = 0.0,
        composite_residual: bool = False,
    ) -> None:
        if variant not in ("A", "B", "C", "D", "E"):
            raise ValueError(f"variant must be one of A-E, got {variant!r}")
        host = CausalTrajHost(
            future_steps=future_steps,
            num_modes=num_modes,
            dim=dim,
            agent_features=agent_features,
            map_features=map_features,
            bev_channels=None if variant == "A" else bev_channels,
            progressive_stages=1 if variant == "B" else progressive_stages,
            dual_scale=variant not in ("C", "D"),
            bev_counterfactual=bev_counterfactual,
            bev_agent_channels=bev_agent_channels,
            bev_resolution=bev_resolution,
            score_trajectories=score_trajectories,
            score_shapes_tokens=score_shapes_tokens,
            context_norm=context_norm,
            mode_embeddings=mode_embeddings,
            input_scale=input_scale,
            output_scale=output_scale,
            dropout=dropout,
            composite_residual=composite_residual,
        )
        causal = variant != "D"
        backdoor = (
            DiffusionBackdoor(
                dim,
                num_steps=diffusion_steps,
                sample_steps=sample_steps,
                strength=strength,
                num_layers=denoiser_layers,
                loss=backdoor_loss,
            )
            if causal and map_features is not None
            else None
        )
        super().__init__(
            host,
            backdoor=backdoor,
            counterfactual=counterfactual if causal else None,
            n_strata=n_strata if backdoor is not None else 1,
            combine=combine,
            stage=stage,
        )
        self.variant, self.intention_weight = variant, intention_weight

    def forward(self, batch: SceneBatch, noise: Tensor | None = None) -> Prediction:
        pred = super().forward(batch, noise)
        if self.training and self.intention_weight > 0 and batch.future is not None:
            endpoints = self.host.last_endpoints  # rows: [factual strata..., counterfactual strata...]
            b = batch.batch_size
            factual = endpoints[: endpoints.shape[0] // self._last_parts][:b]  # first stratum, factual pass
            idx = last_valid_index(batch.future_mask)
            goal = batch.future[torch.arange(b, device=idx.device), idx] / 10.0  # endpoints are in 10 m units
            dist = (factual - goal[:, None, None, :]).norm(dim=-1)  # B × stages × K
            has_goal = batch.future_mask.any(-1)  # a sample without any valid future has no endpoint
            l_int = (dist.min(-1).values.mean(-1) * has_goal).sum() / has_goal.sum().clamp(min=1)
            pred.auxiliary_losses = {**pred.auxiliary_losses, "intention": self.intention_weight * l_int}
        return pred
