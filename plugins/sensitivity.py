"""How far a predictor's output moves when one input group is removed or replaced.

:func:`input_sensitivity` is the probe behind ``causaltraj eval sensitivity`` and the plug-in's
guard: a group whose removal moves the prediction by about 0 m is one the model does not use. A
host that reads the map but whose wrapped version shows ~0 m for the map has had the map cancelled.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torch import Tensor, nn

from causaltraj.data.batch import SceneBatch
from causaltraj.data.batch_interventions import BatchIntervention
from causaltraj.metrics.functional import ade_per_mode


def _forward(model: nn.Module, batch: SceneBatch, seed: int) -> tuple[Tensor, Tensor]:
    # random parts (diffusion strata) draw the same numbers for the factual and the intervened batch,
    # so what moves is caused by the intervention, not by a new draw
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        pred = model(batch)
    return pred.trajectories, pred.probs


@torch.no_grad()
def input_sensitivity(
    model: nn.Module, batch: SceneBatch, interventions: Mapping[str, BatchIntervention], seed: int = 0
) -> dict[str, dict[str, float]]:
    """Mean displacement of the predictions (m) under each intervention, in eval mode.

    For each group: ``best_mode`` — the mean over samples and future steps of the distance between
    the most likely mode before and after; ``all_modes`` — the same averaged over every mode k
    (mode k before vs mode k after); ``expected`` — between the probability-weighted mean
    trajectories. Where the batch has a ground-truth future, also the error's response: ``ade_factual``
    — the ADE (m) of the most likely mode without intervention, and ``ade_change`` — that ADE under
    the intervention minus it, both averaged over the samples with a valid future step (a positive
    change: the group carries information the prediction needs; negative: removing it helps). The
    model's training mode is restored afterwards.
    """
    was_training = model.training
    model.eval()
    try:
        traj, probs = _forward(model, batch, seed)  # B × K × T × 2, B × K
        best = probs.argmax(-1)
        ar = torch.arange(traj.shape[0])
        future, future_mask = batch.future, batch.future_mask
        scored = None if future is None or future_mask is None else future_mask.any(-1)  # B: a valid step

        def top_mode_ade(t: Tensor, top: Tensor) -> Tensor:  # B': the top mode's ADE where scored
            return ade_per_mode(t[ar, top], future, future_mask).squeeze(1)[scored]

        factual = None if scored is None or not scored.any() else top_mode_ade(traj, best)
        out: dict[str, dict[str, float]] = {}
        for name, intervene in interventions.items():
            t2, p2 = _forward(model, intervene(batch), seed)
            b2 = p2.argmax(-1)
            error = {}
            if factual is not None:
                error = {
                    "ade_factual": float(factual.mean()),
                    "ade_change": float((top_mode_ade(t2, b2) - factual).mean()),
                }
            out[name] = {
                "best_mode": float((traj[ar, best] - t2[ar, b2]).norm(dim=-1).mean()),
                "all_modes": float((traj - t2).norm(dim=-1).mean()),
                "expected": float(
                    ((traj * probs[..., None, None]).sum(1) - (t2 * p2[..., None, None]).sum(1)).norm(dim=-1).mean()
                ),
                **error,
            }
        return out
    finally:
        model.train(was_training)
