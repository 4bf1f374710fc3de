"""CausalWrapper: backdoor adjustment + counterfactual analysis around any host predictor.

For a host with encode → fuse → decode (:class:`causaltraj.plugins.host.CausalHost`)::

    tokens = host.encode(batch)
    S^{h,1..n} = backdoor.strata(tokens.map)                    # n strata, one batched pass
    Ỹ   = 1/n Σ_i host.fuse(tokens with map = S^{h,i})           # P(s_i) = 1/n      (paper eq. 1)
    Ỹ_c = 1/n Σ_i host.fuse(tokens with target = X_c, map = S^{h,i})   # same strata, same noise
    Y   = Ỹ − Ỹ_c            (combine="subtract", paper eq. 2)
        = Ỹ − Ỹ_c + MLP([Ỹ, Ỹ_c])   (combine="learned"; the MLP's last layer starts at zero)
    prediction = host.decode(Y, batch)

Factual and counterfactual strata are fused together in a single host.fuse call of batch 2·n·B.
With ``backdoor=None``, ``counterfactual=None`` and ``n_strata=1`` the wrapper is exactly its host.
In training mode, the backdoor's loss L_back (on detached map tokens) is attached to the prediction
as an auxiliary loss that :class:`causaltraj.tasks.TrajectoryLoss` adds to the objective.

Caution with ``subtract``: any part of the host's context that does not depend on the target token
cancels exactly in Ỹ − Ỹ_c. A host whose fuse concatenates a target-independent part (CS-LSTM's
social pooling) loses that part entirely; use ``combine="learned"`` for such hosts.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor, nn

from causaltraj.data.batch import Prediction, SceneBatch
from causaltraj.plugins.counterfactual import CounterfactualHistory, CounterfactualName
from causaltraj.plugins.diffusion import DiffusionBackdoor
from causaltraj.plugins.host import CausalHost, SceneTokens


class CausalWrapper(nn.Module):
    """Args:
        host: a predictor implementing encode / fuse / decode.
        backdoor: a :class:`DiffusionBackdoor` over the host's map tokens, or ``None``.
        counterfactual: ``None`` or a strategy of :mod:`causaltraj.plugins.counterfactual`
            (``zeros`` by default, as the paper and CausalHTP).
        n_strata: n, the number of strata averaged (needs a backdoor when > 1).
        combine: ``subtract`` (Ỹ − Ỹ_c) or ``learned``.
        backdoor_weight: weight of L_back in the training objective.
        stage: the paper's two-step learning strategy. ``joint`` (default for the plug-in): strata are
            used and L_back trains the denoiser alongside. ``backdoor`` (step 1): the host is trained
            on its own map tokens (no strata) while L_back trains the denoiser on those tokens, so the
            step-1 spatial tokens come from the host encoder being warmed up. ``causal`` (step 2): the
            backdoor is frozen (no gradient, no L_back) and every other part trains through the strata.
    """

    def __init__(self, host: nn.Module, backdoor: DiffusionBackdoor | None = None,
                 counterfactual: CounterfactualName | None = "zeros", n_strata: int = 1,
                 combine: Literal["subtract", "learned"] = "subtract", backdoor_weight: float = 1.0,
                 stage: Literal["joint", "backdoor", "causal"] = "joint") -> None:
        super().__init__()
        if not isinstance(host, CausalHost):
            raise TypeError(f"{type(host).__name__} is not a causal host: it needs num_modes, context_dim, "
                            "encode(batch), fuse(tokens) and decode(context, batch) (causaltraj.plugins.host)")
        if n_strata < 1 or (n_strata > 1 and backdoor is None):
            raise ValueError(f"n_strata={n_strata}: more than one stratum needs a backdoor")
        if combine not in ("subtract", "learned"):
            raise ValueError(f"combine must be 'subtract' or 'learned', got {combine!r}")
        self.host, self.backdoor, self.n_strata = host, backdoor, n_strata
        self.counterfactual = None if counterfactual is None else CounterfactualHistory(counterfactual)
        if stage not in ("joint", "backdoor", "causal"):
            raise ValueError(f"stage must be 'joint', 'backdoor' or 'causal', got {stage!r}")
        self.combine, self.backdoor_weight, self.stage = combine, backdoor_weight, stage
        if backdoor is not None and stage == "causal":
            backdoor.requires_grad_(False)
        self.combiner: nn.Module | None = None
        if combine == "learned":
            d = host.context_dim
            self.combiner = nn.Sequential(nn.Linear(2 * d, d), nn.ReLU(), nn.Linear(d, d))
            nn.init.zeros_(self.combiner[-1].weight)
            nn.init.zeros_(self.combiner[-1].bias)

    @property
    def num_modes(self) -> int:
        return self.host.num_modes

    @property
    def context_dim(self) -> int:
        return self.host.context_dim

    @property
    def _strata_in_use(self) -> int:
        return self.n_strata if self.backdoor is not None and self.stage != "backdoor" else 1

    def _stratified(self, tokens: SceneTokens, noise: Tensor | None) -> SceneTokens:
        """Tokens repeated n times along the batch, the map replaced by the strata."""
        if self.backdoor is None or self.stage == "backdoor":
            return tokens
        if tokens.map is None or tokens.map_mask is None:
            raise ValueError(f"backdoor adjustment needs map tokens, but {type(self.host).__name__}.encode "
                             "returned none (map-less dataset or host): set backdoor: null")
        strata = self.backdoor.strata(tokens.map, tokens.map_mask, self.n_strata, noise)  # n × B × N × D
        return tokens.repeat(self.n_strata).replace(map=strata.flatten(0, 1))

    def _counterfactual_target(self, tokens: SceneTokens, batch: SceneBatch) -> Tensor:
        assert self.counterfactual is not None
        if not self.counterfactual.needs_reencoding:
            return self.counterfactual.token(tokens.target)
        cf_batch = self.counterfactual.batch(batch)
        encode_target = getattr(self.host, "encode_target", None)  # optional: skips re-encoding the scene
        return encode_target(cf_batch) if encode_target is not None else self.host.encode(cf_batch).target

    def contexts(self, batch: SceneBatch, noise: Tensor | None = None) -> tuple[Tensor, Tensor | None, SceneTokens]:
        """Factual context Ỹ (``B × D``), counterfactual context Ỹ_c (or ``None``), and the tokens."""
        tokens = self.host.encode(batch)
        b = tokens.target.shape[0]
        stratified = self._stratified(tokens, noise)
        n = self._strata_in_use
        parts = [stratified]
        if self.counterfactual is not None:
            x_c = self._counterfactual_target(tokens, batch).repeat(n, 1)
            parts.append(stratified.replace(target=x_c))
        fused = self.host.fuse(parts[0] if len(parts) == 1 else SceneTokens.concatenate(parts))
        fused = fused.reshape(len(parts), n, b, *fused.shape[1:])  # contexts may be B × D or B × K × D
        # P(s_i) = 1/n; the mean over one stratum is skipped so that n = 1 is bit-exact
        means = fused[:, 0] if n == 1 else fused.mean(1)
        return means[0], (means[1] if len(parts) == 2 else None), tokens

    def forward(self, batch: SceneBatch, noise: Tensor | None = None) -> Prediction:
        """``noise``: optional ``n × B × N_m × D`` starting noise of the strata (reproducibility)."""
        if self.backdoor is None and self.counterfactual is None:
            return self.host(batch)  # n = 1, nothing to intervene on: exactly the host
        factual, counterfactual, tokens = self.contexts(batch, noise)
        context = factual
        if counterfactual is not None:
            context = factual - counterfactual
            if self.combiner is not None:
                context = context + self.combiner(torch.cat([factual, counterfactual], -1))
        pred = self.host.decode(context, batch)
        if self.training and self.backdoor is not None and self.stage != "causal" and tokens.map is not None:
            l_back = self.backdoor.loss(tokens.map.detach(), tokens.map_mask)
            pred.auxiliary_losses = {**pred.auxiliary_losses, "backdoor": self.backdoor_weight * l_back}
        return pred
