"""Refit a trained model's mode-score head with the rest of the model frozen.

A multimodal predictor learns two things at once: K trajectories (winner-takes-all regression) and
a score per mode (cross-entropy towards the mode closest to the truth). The score head chases a
moving target while the modes still move, and on ETH/UCY with univ held out the native model ended
training with scores no better than random (rank of its top mode 9.9 of 0–19 on validation, where
random scores give 9.5), although its best-of-20 matched the GRU's (docs/real_data.md, "The native
model's mode scores, refit"). Once the modes are fixed, the same head learns the ranking in a few
epochs.

:func:`refit_mode_scores` trains only the head's parameters (the modules the model names in its
``mode_score_heads``) on the cross-entropy towards the best mode, with every other weight frozen and
the model in eval mode (dropout off, normalisation statistics fixed), and keeps the epoch with the
lowest validation minADE_1 — epoch 0 is the head as trained, so validation never gets worse. The
trajectories do not change, so every best-of-K metric stays exactly as it was.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from causaltraj.data.batch import Prediction, SceneBatch
from causaltraj.metrics.functional import ade_per_mode


@dataclass
class ModeScoreRefit:
    """What a refit did: ``epoch`` (the one kept; 0 = the head as trained), ``scores`` (validation
    minADE_1 in m after each epoch, index 0 before the first), ``seconds`` (wall time)."""

    epoch: int
    scores: list[float]
    seconds: float


def mode_score_heads(model: nn.Module) -> list[str]:
    """Names (``model.get_submodule`` paths) of the modules that score ``model``'s modes, from its
    ``mode_score_heads`` attribute. Raises ``ValueError`` when the model names none, or names a
    module it does not have."""
    names = list(getattr(model, "mode_score_heads", ()) or ())
    if not names:
        raise ValueError(
            f"{type(model).__name__} names no mode-score modules (a `mode_score_heads` attribute): "
            "pass heads=[...] with the names of the modules that score its modes"
        )
    for name in names:
        try:
            model.get_submodule(name)
        except AttributeError as err:
            raise ValueError(f"{type(model).__name__}: no module {name!r} to refit ({err})") from None
    return names


def _best_mode_ade(pred: Prediction, batch: SceneBatch) -> tuple[Tensor, Tensor]:
    """ADE per mode ``N × K`` (m) and mode logits ``N × K`` of the ``N`` samples with a future."""
    if batch.future is None or batch.future_mask is None:
        raise ValueError("refitting mode scores needs batches with ground truth (batch.future)")
    keep = batch.future_mask.any(-1)
    return ade_per_mode(pred.trajectories, batch.future, batch.future_mask)[keep], pred.mode_logits[keep]


Transform = Callable[[SceneBatch, bool], SceneBatch]


def _prepared(batches: Iterable[SceneBatch], device: torch.device, transform: Transform | None, training: bool):
    for batch in batches:
        batch = batch.to(device)
        yield batch if transform is None else transform(batch, training)


@torch.no_grad()
def validation_min_ade_1(model: nn.Module, batches: Iterable[SceneBatch], transform: Transform | None = None) -> float:
    """minADE_1 (m): the ADE of the top-scored mode, averaged over every sample with a future (the
    batches moved to the model's device, then ``transform(batch, False)`` when given). Raises
    ``ValueError`` when no batch holds one (never a NaN)."""
    device = next(model.parameters()).device
    total, count = 0.0, 0
    for batch in _prepared(batches, device, transform, training=False):
        ade, logits = _best_mode_ade(model(batch), batch)
        total += float(ade.gather(1, logits.argmax(-1, keepdim=True)).sum())
        count += ade.shape[0]
    if count == 0:
        raise ValueError("refitting mode scores: the validation batches hold no sample with a future")
    return total / count


def refit_mode_scores(
    model: nn.Module,
    train_batches: Callable[[], Iterable[SceneBatch]],
    val_batches: Callable[[], Iterable[SceneBatch]],
    epochs: int,
    lr: float = 1e-3,
    heads: Sequence[str] | None = None,
    transform: Transform | None = None,
) -> ModeScoreRefit:
    """Train the mode-score ``heads`` of ``model`` (default :func:`mode_score_heads`) for ``epochs``
    passes over ``train_batches()`` with Adam at ``lr``, everything else frozen, and leave ``model``
    with the head of the epoch whose ``val_batches()`` minADE_1 was lowest (ties: the earlier).

    ``model`` maps a :class:`SceneBatch` to a :class:`Prediction` with ``K > 1`` modes. Batches are
    moved to the model's device, then passed through ``transform(batch, training)`` when given (a
    datamodule's :meth:`~causaltraj.data.datamodule.TrajectoryDataModule.transformed`: its training
    augmentation, its evaluation transforms); a loader whose sampler has ``set_epoch`` gets each
    refit epoch's number, so every epoch draws its own order. On return the model is in eval mode
    and every parameter's ``requires_grad`` is as it was; if the refit raises, the head is restored
    as it was before."""
    if epochs < 1:
        raise ValueError(f"refitting mode scores needs epochs >= 1, got {epochs}")
    names = list(heads) if heads is not None else mode_score_heads(model)
    modules = [model.get_submodule(n) for n in names]
    trained = [p for m in modules for p in m.parameters()]
    if not trained:
        raise ValueError(f"{type(model).__name__}: the modules {names} hold no parameters to refit")
    flags = {p: p.requires_grad for p in model.parameters()}
    device = trained[0].device
    start = time.perf_counter()
    initial = [copy.deepcopy(m.state_dict()) for m in modules]
    kept = (0, initial)
    finished = False
    try:
        model.eval()
        for p in model.parameters():
            p.requires_grad_(False)
        for p in trained:
            p.requires_grad_(True)
        optimiser = torch.optim.Adam(trained, lr=lr)
        scores = [validation_min_ade_1(model, val_batches(), transform)]
        for epoch in range(1, epochs + 1):
            loader = train_batches()
            sampler = getattr(loader, "sampler", None)
            if hasattr(sampler, "set_epoch"):
                sampler.set_epoch(epoch)  # type: ignore[union-attr]
            for batch in _prepared(loader, device, transform, training=True):
                ade, logits = _best_mode_ade(model(batch), batch)
                if ade.shape[0] == 0:
                    continue
                if logits.shape[-1] < 2:
                    raise ValueError(f"{type(model).__name__} predicts one mode: there is no ranking to refit")
                loss = F.cross_entropy(logits, ade.argmin(-1))
                optimiser.zero_grad(set_to_none=True)
                loss.backward()
                optimiser.step()
            scores.append(validation_min_ade_1(model, val_batches(), transform))
            if scores[-1] < scores[kept[0]]:
                kept = (epoch, [copy.deepcopy(m.state_dict()) for m in modules])
        finished = True
    finally:
        # the kept epoch's head; after an error, the head as it was
        for module, state in zip(modules, kept[1] if finished else initial, strict=True):
            module.load_state_dict(state)
        for p, flag in flags.items():
            p.requires_grad_(flag)
    return ModeScoreRefit(epoch=kept[0], scores=scores, seconds=time.perf_counter() - start)
