"""Training objective L = λ_0·L0 + λ_1·L_NLL + λ_man·L_man (paper "Learning Strategy").

* **L0** is the dataset's displacement loss (winner-takes-all over modes): ``min_ade`` (nuScenes,
  synthetic, ETH/UCY), ``wsade`` (ApolloScape: per-sample ADE weighted by the class weights
  0.20/0.58/0.22), ``mse`` (highway RMSE protocol: mean squared error of the best mode).
* **L_NLL** = Laplace negative log-likelihood of the best mode (per-step scales, floored at
  ``scale_floor``) + cross-entropy of the mode logits towards the best mode. The Laplace term is
  shifted by its lower bound 2·log(2·scale_floor) so that it is ≥ 0; a constant shift leaves the
  gradients unchanged but keeps the learnable weighting well posed.
* **L_man** = cross-entropy of lateral / longitudinal maneuver logits where labels exist (−1 = none).
* Auxiliary losses a predictor attaches to its :class:`Prediction` (the backdoor's L_back) are added
  as they are.

λ_0 and λ_1 are learnable as homoscedastic-uncertainty weights, term·exp(−s) + s with s clamped to
[−3, 3] (Kendall et al., 2018), when ``learnable_weights`` is true; otherwise fixed at 1.
"""

from __future__ import annotations

import math
from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from causaltraj.data.batch import Prediction, SceneBatch
from causaltraj.metrics.functional import ade_per_mode
from causaltraj.metrics.weighted_displacement import APOLLO_CLASSES

L0Name = Literal["min_ade", "wsade", "mse"]
ModeSelection = Literal["best", "maneuver"]


def _sample_mean(per_sample: Tensor, weights: Tensor | None) -> Tensor:
    """Mean over the batch, or the ``weights``-weighted mean (``B``)."""
    if weights is None:
        return per_sample.mean()
    return (per_sample * weights).sum() / weights.sum().clamp(min=1e-12)


def _step_mean(per_step: Tensor, mask: Tensor, weights: Tensor | None) -> Tensor:
    """Mean over the valid steps of the batch (``B × T``), each sample's steps weighted by its weight."""
    zero = torch.zeros_like(per_step)
    if weights is None:
        return torch.where(mask, per_step, zero).sum() / mask.sum().clamp(min=1)
    w = weights.unsqueeze(-1)
    return (torch.where(mask, per_step, zero) * w).sum() / (mask * w).sum().clamp(min=1e-12)


def _masked_ce(logits: Tensor | None, labels: Tensor) -> Tensor | None:
    if logits is None:
        return None
    ok = (labels >= 0) & (labels < logits.shape[-1])
    if not bool(ok.any()):
        return logits.sum() * 0.0  # keeps the graph, contributes nothing
    return F.cross_entropy(logits[ok], labels[ok])


class TrajectoryLoss(nn.Module):
    """Args:
    l0: displacement loss of the dataset (see module docstring).
    nll: add the Laplace NLL of the best mode and the mode-classification term.
    maneuver_weight: weight of the maneuver cross-entropy (0 disables it).
    learnable_weights: learn λ_0, λ_1 (else both are 1).
    scale_floor: minimum Laplace scale (m).
    mode_selection: which mode L0 and the NLL supervise: ``best`` (winner-takes-all, the mode
        closest to the ground truth) or ``maneuver`` (CS-LSTM: the mode conditioned on the
        labelled maneuver pair, from ``Prediction.mode_maneuvers``; samples without labels fall
        back to ``best``).
    """

    def __init__(
        self,
        l0: L0Name = "min_ade",
        nll: bool = True,
        maneuver_weight: float = 0.5,
        learnable_weights: bool = True,
        scale_floor: float = 0.05,
        mode_selection: ModeSelection = "best",
    ) -> None:
        super().__init__()
        if mode_selection not in ("best", "maneuver"):
            raise ValueError(f"mode_selection must be 'best' or 'maneuver', got {mode_selection!r}")
        self.mode_selection = mode_selection
        if l0 not in ("min_ade", "wsade", "mse"):
            raise ValueError(f"unknown L0 {l0!r}; expected 'min_ade', 'wsade' or 'mse'")
        self.l0, self.nll, self.maneuver_weight, self.scale_floor = l0, nll, maneuver_weight, scale_floor
        self.learnable_weights = learnable_weights
        self.log_vars = nn.Parameter(torch.zeros(2), requires_grad=learnable_weights)
        class_w = torch.zeros(4)
        for cid, _, w in APOLLO_CLASSES:
            class_w[cid] = w
        self.register_buffer("class_weights", class_w, persistent=False)

    def forward(self, pred: Prediction, batch: SceneBatch, sample_weights: Tensor | None = None) -> dict[str, Tensor]:
        """Returns ``loss`` (scalar to minimise) and its detached components for logging.

        ``sample_weights`` (``B``, ≥ 0, optional) turn every batch mean of L0 and L_NLL into a
        weighted mean — the hook of the group-robust objectives (:mod:`causaltraj.tasks.group_objectives`).
        Without it the loss is exactly the unweighted one."""
        parts = self._parts(pred, batch, sample_weights)
        terms = {"l0": parts["l0"]}
        if "laplace" in parts:
            terms["nll"] = parts["laplace"] + parts["mode_ce"] if "mode_ce" in parts else parts["laplace"]
        for name, value in parts.items():
            if name not in ("l0", "laplace", "mode_ce"):
                terms[name] = value
        # summed in the order of the first version, so that training is bit-for-bit what it was
        total = self._weighted(terms)
        if "maneuver" in terms:
            total = total + self.maneuver_weight * terms["maneuver"]
        for name in pred.auxiliary_losses:
            total = total + terms[name]
        out = {k: v.detach() for k, v in terms.items()}
        out["loss"] = total
        return out

    def _weighted(self, terms: dict[str, Tensor]) -> Tensor:
        s = self.log_vars.clamp(-3.0, 3.0)
        total = terms["l0"] * torch.exp(-s[0]) + s[0] if self.learnable_weights else terms["l0"]
        if "nll" in terms:
            total = total + (terms["nll"] * torch.exp(-s[1]) + s[1] if self.learnable_weights else terms["nll"])
        elif self.learnable_weights:
            total = total + 0.0 * s[1]  # keep λ_1 in the graph: DDP rejects parameters without gradients
        return total

    def contributions(
        self,
        pred: Prediction,
        batch: SceneBatch,
        sample_weights: Tensor | None = None,
        parts: dict[str, Tensor] | None = None,
    ) -> dict[str, Tensor]:
        """The loss as a sum of named scalars, each with its graph (what a gradient-flow probe
        differentiates one by one): ``l0`` (λ_0·L0), ``laplace`` and ``mode_ce`` (λ_1 times each
        part of L_NLL: the best mode's Laplace NLL, the cross-entropy of the mode logits),
        ``maneuver`` (its weight times L_man), each auxiliary loss, and ``weighting`` (s_0 + s_1 of
        the learnable weights; absent without them). Their sum is :meth:`forward`'s ``loss``."""
        parts = self._parts(pred, batch, sample_weights) if parts is None else parts
        s = self.log_vars.clamp(-3.0, 3.0)
        w0, w1 = (torch.exp(-s[0]), torch.exp(-s[1])) if self.learnable_weights else (1.0, 1.0)
        out = {"l0": parts["l0"] * w0}
        for name in ("laplace", "mode_ce"):
            if name in parts:
                out[name] = parts[name] * w1
        if self.learnable_weights:
            # s_1 stays in the graph without an NLL: DDP rejects parameters without gradients
            out["weighting"] = s[0] + (s[1] if "laplace" in parts else 0.0 * s[1])
        for name, value in parts.items():
            if name == "maneuver":
                out[name] = self.maneuver_weight * value
            elif name not in ("l0", "laplace", "mode_ce"):
                out[name] = value
        return out

    def _parts(self, pred: Prediction, batch: SceneBatch, sample_weights: Tensor | None) -> dict[str, Tensor]:
        """Unweighted parts of the loss: ``l0``, ``laplace`` and ``mode_ce`` (with an NLL and
        scales; ``mode_ce`` only with several modes), ``maneuver`` (labels and a positive weight),
        then the auxiliary losses of ``pred``."""
        if batch.future is None or batch.future_mask is None:
            raise ValueError("TrajectoryLoss needs batch.future; this batch has no ground truth")
        target, mask = batch.future, batch.future_mask
        traj = pred.trajectories  # B × K × T × 2
        ade = ade_per_mode(traj, target, mask)  # B × K
        best = ade.detach().argmin(-1)
        if self.mode_selection == "maneuver":
            if pred.mode_maneuvers is None:
                raise ValueError("mode_selection='maneuver' needs a predictor that sets Prediction.mode_maneuvers")
            labels = torch.stack([batch.lateral_maneuver, batch.longitudinal_maneuver], -1)  # B × 2
            match = (pred.mode_maneuvers.unsqueeze(0) == labels.unsqueeze(1)).all(-1)  # B × K
            best = torch.where(match.any(-1), match.long().argmax(-1), best)
        arange = torch.arange(traj.shape[0], device=traj.device)
        sw = sample_weights
        if self.l0 == "min_ade":
            l0 = _sample_mean(ade[arange, best], sw)
        elif self.l0 == "wsade":
            w = self.class_weights[batch.agent_type.clamp(min=0, max=3)] * (batch.agent_type >= 0)
            w = w if sw is None else w * sw
            l0 = (ade[arange, best] * w).sum() / w.sum().clamp(min=1e-6)
        else:
            se = ((traj[arange, best] - target) ** 2).sum(-1)
            l0 = _step_mean(se, mask, sw)
        parts = {"l0": l0}
        if self.nll and pred.scales is not None:
            scale = pred.scales[arange, best].clamp(min=self.scale_floor)  # B × T × 2
            err = (traj[arange, best] - target).abs()
            per_step = (torch.log(2 * scale) + err / scale).sum(-1) - 2 * math.log(2 * self.scale_floor)
            parts["laplace"] = _step_mean(per_step, mask, sw)
            if pred.num_modes > 1:
                ce = F.cross_entropy(pred.mode_logits, best, reduction="none" if sw is not None else "mean")
                parts["mode_ce"] = ce if sw is None else _sample_mean(ce, sw)
        man = [
            c
            for c in (
                _masked_ce(pred.lateral_logits, batch.lateral_maneuver),
                _masked_ce(pred.longitudinal_logits, batch.longitudinal_maneuver),
            )
            if c is not None
        ]
        if man and self.maneuver_weight > 0:
            parts["maneuver"] = sum(man)
        for name, value in pred.auxiliary_losses.items():  # e.g. the backdoor's L_back
            parts[name] = value
        return parts
