"""CausalWrapper: backdoor adjustment + counterfactual analysis around any host predictor.

For a host with encode → fuse → decode (:class:`causaltraj.plugins.host.CausalHost`)::

    tokens = host.encode(batch)
    S^{h,1..n} = backdoor.strata(tokens.map)                        # n strata, one batched pass
    Ỹ   = 1/n Σ_i host.fuse(tokens with map = S^{h,i})               # P(s_i) = 1/n      (paper eq. 1)
    Ỹ_c = 1/n Σ_i host.fuse(tokens with target = X_c, map = S^{h,i})  # same strata, same noise

and then one of the ``combine`` options (paper eq. 2 read at different places). What each one
cancels is the point of choosing it; "additive in the target token" below means a part of a function
f(X, S, T) that does not change when X alone is replaced, f = g(X) + h(S, T):

* ``tde`` (the default) — *total direct effect* (Tang et al., CVPR 2020). Training is the factual
  model alone: prediction = decode(Ỹ), no counterfactual pass, so with ``backdoor=None`` training
  is exactly the host's. At inference::

      Y = decode(Ỹ) − α · (decode(Ỹ_c) − decode(Ȳ_c))

  on trajectories and on mode / maneuver logits (scales are the factual ones). Ȳ_c, the reference,
  is the mean counterfactual context over the calibration data, so the subtracted term is how much
  *this* scene's counterfactual prediction differs from the average one — a prediction, not a
  difference of trajectories, at every α. α = ``tde_alpha`` is 0 until :meth:`calibrate_tde`
  chooses it on validation data (α = 0 is a candidate, so calibration never selects a model worse
  than the factual one on that data). Cancels: a fraction α of the scene-specific part of the
  output that is additive in the target token *at the output*; 1 − α of it always survives.
* ``output`` — the same formula with α = 1, trained through (the loss sees Y). Ȳ_c is a running
  mean of the counterfactual contexts in training. Cancels: the part of the prediction that is
  additive in the target token at the output. For a decoder affine in its context this is all of
  h(S, T) again (as ``context``); with a nonlinear decoder the scene's effect survives wherever it
  interacts with the target through the decoder (e.g. the README host's ReLU head).
* ``hidden`` — CausalHTP's ``pred_hidden2pos(h − h_c)``: the host's decoder is split at its last
  nonlinearity, ``decode_hidden`` (e.g. the per-step states of a recurrent decoder) and
  ``decode_readout`` (the output layer); Y = readout(H(Ỹ) − H(Ỹ_c)), mode and maneuver heads read Ỹ.
  Needs those two host methods. Cancels: the part of the decoder *states* additive in the target
  token; through a recurrent decoder the states are nonlinear in the whole context, so the scene
  survives through its interaction with the target; the readout's bias acts as the reference.
* ``context`` (formerly ``subtract``) — Y = decode(Ỹ − Ỹ_c), the plug-in's first reading. Cancels
  *exactly* every part of the fused context additive in the target token: for a host whose fuse is
  ``target + pooled(map)`` the map is gone entirely (the wrapper's guard warns). Use it only for
  hosts whose fuse mixes the target and the scene nonlinearly (attention with the target as query).
* ``learned`` — decode(Ỹ − Ỹ_c + MLP([Ỹ, Ỹ_c])) with the MLP's last layer starting at zero: starts
  as ``context`` and can learn back what the subtraction removes.

Factual and counterfactual strata are fused together in a single host.fuse call of batch 2·n·B.
With ``backdoor=None``, ``counterfactual=None`` and ``n_strata=1`` the wrapper is exactly its host,
and so it is with the default ``combine="tde"`` and ``backdoor=None`` while α = 0.
In training, the backdoor's loss L_back (on detached map tokens) is attached to the prediction as an
auxiliary loss that :class:`causaltraj.tasks.TrajectoryLoss` adds to the objective.

:meth:`CausalWrapper.check_sensitivity` (called at the start and again at the end of every fit by
:class:`causaltraj.tasks.TrajectoryTask`) compares the wrapped model's response to each input group
with its host's and warns when a group the host uses has vanished.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import Literal

import torch
from torch import Tensor, nn

from causaltraj.data.batch import Prediction, SceneBatch
from causaltraj.plugins.counterfactual import CounterfactualHistory, CounterfactualName
from causaltraj.plugins.diffusion import DiffusionBackdoor
from causaltraj.plugins.host import CausalHost, SceneTokens

#: ``subtract`` is the old name of ``context``, still accepted (configs and checkpoints written before
#: the rename)
Combine = Literal["tde", "output", "hidden", "context", "learned", "subtract"]
COMBINES: tuple[str, ...] = ("tde", "output", "hidden", "context", "learned")
_COMBINE_ALIASES = {"subtract": "context"}
Stage = Literal["joint", "backdoor", "causal"]


class VanishedInputWarning(UserWarning):
    """The wrapped model no longer responds to an input group its host responds to."""


class CausalWrapper(nn.Module):
    """Args:
    host: a predictor implementing encode / fuse / decode.
    backdoor: a :class:`DiffusionBackdoor` over the host's map tokens, or ``None``.
    counterfactual: ``None`` or a strategy of :mod:`causaltraj.plugins.counterfactual`
        (``zeros`` by default, as the paper and CausalHTP).
    n_strata: n, the number of strata averaged (needs a backdoor when > 1).
    combine: ``tde`` (default), ``output``, ``hidden``, ``context`` or ``learned`` — see the
        module docstring for what each cancels. ``subtract`` is the old name of ``context``.
    tde_alpha: α of ``tde`` (0 until :meth:`calibrate_tde` sets it).
    backdoor_weight: weight of L_back in the training objective.
    stage: the paper's two-step learning strategy. ``joint`` (default for the plug-in): strata are
        used and L_back trains the denoiser alongside. ``backdoor`` (step 1): the host is trained
        on its own map tokens (no strata) while L_back trains the denoiser on those tokens, so the
        step-1 spatial tokens come from the host encoder being warmed up. ``causal`` (step 2): the
        backdoor *and the host's map encoder* (``host.map_encoder_modules()``, where the host
        declares it) are frozen, and the strata are drawn from detached map tokens, so the frozen
        denoiser keeps seeing the token distribution it was trained on; everything else trains.
    reference_momentum: of the running mean counterfactual context (``output``).
    """

    reference_context: Tensor
    tde_alpha_value: Tensor

    def __init__(
        self,
        host: nn.Module,
        backdoor: DiffusionBackdoor | None = None,
        counterfactual: CounterfactualName | None = "zeros",
        n_strata: int = 1,
        combine: Combine = "tde",
        tde_alpha: float = 0.0,
        backdoor_weight: float = 1.0,
        stage: Stage = "joint",
        reference_momentum: float = 0.01,
    ) -> None:
        super().__init__()
        if not isinstance(host, CausalHost):
            raise TypeError(
                f"{type(host).__name__} is not a causal host: it needs num_modes, context_dim, "
                "encode(batch), fuse(tokens) and decode(context, batch) (causaltraj.plugins.host)"
            )
        if n_strata < 1 or (n_strata > 1 and backdoor is None):
            raise ValueError(f"n_strata={n_strata}: more than one stratum needs a backdoor")
        combine = _COMBINE_ALIASES.get(combine, combine)  # type: ignore[assignment]
        if combine not in COMBINES:
            raise ValueError(f"combine must be one of {COMBINES}, got {combine!r}")
        has_hidden = hasattr(host, "decode_hidden") and hasattr(host, "decode_readout")
        if combine in ("tde", "output") and not getattr(host, "aligned_modes", True) and not has_hidden:
            raise ValueError(
                f"combine={combine!r} subtracts the counterfactual prediction mode by mode, but "
                f"{type(host).__name__}'s modes are not aligned across inputs (aligned_modes = False) "
                "and it has no decode_hidden / decode_readout to subtract per sample before its "
                "modes are formed; use combine='context' or 'learned'"
            )
        if combine == "hidden" and not has_hidden:
            raise ValueError(
                f"combine='hidden' needs {type(host).__name__}.decode_hidden(context, batch, copies) "
                "and decode_readout(hidden, context, batch) (causaltraj.plugins.host); use "
                "combine='output' or 'tde' for a host without them"
            )
        self.host, self.backdoor, self.n_strata = host, backdoor, n_strata
        self.counterfactual = None if counterfactual is None else CounterfactualHistory(counterfactual)
        self.combine, self.backdoor_weight = combine, backdoor_weight
        self.reference_momentum = reference_momentum
        self.register_buffer("reference_context", torch.zeros(0))
        # α in the state dict, so that a calibrated wrapper keeps it in its checkpoint; a float
        # mirror keeps the forward free of device synchronisation
        self.register_buffer("tde_alpha_value", torch.tensor(float(tde_alpha)))
        self._tde_alpha = float(tde_alpha)
        self.set_stage(stage)
        self.combiner: nn.Module | None = None
        if combine == "learned":
            d = host.context_dim
            self.combiner = nn.Sequential(nn.Linear(2 * d, d), nn.ReLU(), nn.Linear(d, d))
            nn.init.zeros_(self.combiner[-1].weight)
            nn.init.zeros_(self.combiner[-1].bias)
        self._last_parts = 1  # passes fused together in the last forward (1 or 2), for subclasses

    @property
    def tde_alpha(self) -> float:
        """α of ``combine="tde"`` (saved with the weights)."""
        return self._tde_alpha

    @tde_alpha.setter
    def tde_alpha(self, value: float) -> None:
        self._tde_alpha = float(value)
        self.tde_alpha_value.fill_(float(value))

    @property
    def mode_score_heads(self) -> list[str]:
        """The host's mode-score modules (its ``mode_score_heads``), as paths from the wrapper."""
        return [f"host.{name}" for name in getattr(self.host, "mode_score_heads", ())]

    @property
    def num_modes(self) -> int:
        return self.host.num_modes

    @property
    def context_dim(self) -> int:
        return self.host.context_dim

    @property
    def _strata_in_use(self) -> int:
        return self.n_strata if self.backdoor is not None and self.stage != "backdoor" else 1

    def set_stage(self, stage: Stage) -> None:
        """Switch the two-step schedule's stage in place (step 1 → step 2 within one process): in
        ``causal`` the backdoor and the host's map encoder are frozen (``requires_grad`` off); in the
        other stages they train. Build a fresh optimizer after switching."""
        if stage not in ("joint", "backdoor", "causal"):
            raise ValueError(f"stage must be 'joint', 'backdoor' or 'causal', got {stage!r}")
        self.stage = stage
        if self.backdoor is not None:
            trainable = stage != "causal"
            self.backdoor.requires_grad_(trainable)
            for module in self._map_encoder_modules():
                module.requires_grad_(trainable)

    def _map_encoder_modules(self) -> list[nn.Module]:
        hook = getattr(self.host, "map_encoder_modules", None)
        return [] if hook is None else list(hook())

    def _stratified(self, tokens: SceneTokens, noise: Tensor | None) -> SceneTokens:
        """Tokens repeated n times along the batch, the map replaced by the strata."""
        if self.backdoor is None or self.stage == "backdoor":
            return tokens
        if tokens.map is None or tokens.map_mask is None:
            raise ValueError(
                f"backdoor adjustment needs map tokens, but {type(self.host).__name__}.encode "
                "returned none (map-less dataset or host): set backdoor: null"
            )
        # step 2: no gradient reaches the map encoder through the strata (straight-through is off)
        source = tokens.map.detach() if self.stage == "causal" else tokens.map
        strata = self.backdoor.strata(source, tokens.map_mask, self.n_strata, noise)  # n × B × N × D
        return tokens.repeat(self.n_strata).replace(map=strata.flatten(0, 1))

    def _counterfactual_tokens(self, tokens: SceneTokens, batch: SceneBatch) -> SceneTokens:
        """The tokens of do(X = X_c), ``B`` rows: the target replaced, and anything else the host drew
        from the factual history (its ``counterfactual_scene`` hook: the native model's BEV) redrawn."""
        assert self.counterfactual is not None
        cf_batch: SceneBatch | None = None
        if not self.counterfactual.needs_reencoding:
            x_c = self.counterfactual.token(tokens.target)
        else:
            cf_batch = self.counterfactual.batch(batch)
            encode_target = getattr(self.host, "encode_target", None)  # optional: skips re-encoding the scene
            x_c = encode_target(cf_batch) if encode_target is not None else self.host.encode(cf_batch).target
        cf = tokens.replace(target=x_c)
        scene_hook = getattr(self.host, "counterfactual_scene", None)
        return cf if scene_hook is None else scene_hook(cf, batch, cf_batch)

    def contexts(
        self,
        batch: SceneBatch,
        noise: Tensor | None = None,
        with_counterfactual: bool = True,
    ) -> tuple[Tensor, Tensor | None, SceneTokens]:
        """Factual context Ỹ (``B × D`` or ``B × K × D``), counterfactual context Ỹ_c (``None``
        without a counterfactual or when ``with_counterfactual`` is false), and the factual tokens."""
        tokens = self.host.encode(batch)
        b = tokens.target.shape[0]
        stratified = self._stratified(tokens, noise)
        n = self._strata_in_use
        parts = [stratified]
        if self.counterfactual is not None and with_counterfactual:
            cf = self._counterfactual_tokens(tokens, batch)
            # the factual stratified tokens with only what do(X = X_c) changed replaced: the same
            # strata in both passes (and the same autograd graph as before the BEV hook existed)
            changed = {
                f.name: getattr(cf, f.name).repeat(n, *([1] * (getattr(cf, f.name).dim() - 1)))
                for f in dataclasses.fields(SceneTokens)
                if f.name not in ("extras", "map", "map_mask")
                and getattr(cf, f.name) is not getattr(tokens, f.name)
                and getattr(cf, f.name) is not None
            }
            parts.append(stratified.replace(**changed))
        self._last_parts = len(parts)
        fused = self.host.fuse(parts[0] if len(parts) == 1 else SceneTokens.concatenate(parts))
        fused = fused.reshape(len(parts), n, b, *fused.shape[1:])  # contexts may be B × D or B × K × D
        # P(s_i) = 1/n; the mean over one stratum is skipped so that n = 1 is bit-exact
        means = fused[:, 0] if n == 1 else fused.mean(1)
        return means[0], (means[1] if len(parts) == 2 else None), tokens

    # ---- combination
    def _needs_counterfactual(self) -> bool:
        if self.counterfactual is None:
            return False
        if self.combine == "tde":  # trained factual-only; at inference only when α ≠ 0
            return not self.training and self.tde_alpha != 0.0
        return True

    def _update_reference(self, counterfactual: Tensor) -> None:
        """Running mean of the counterfactual contexts over training batches (``output``)."""
        with torch.no_grad():
            mean = counterfactual.detach().mean(0)
            if self.reference_context.shape != mean.shape:
                self.reference_context = mean.clone()
            else:
                self.reference_context.mul_(1 - self.reference_momentum).add_(self.reference_momentum * mean)

    def _reference(self, counterfactual: Tensor) -> Tensor:
        """Ȳ_c expanded to the batch (zeros before any training batch or calibration)."""
        ref = self.reference_context
        if ref.shape != counterfactual.shape[1:]:
            ref = torch.zeros_like(counterfactual[0])
        return ref.to(counterfactual.dtype).unsqueeze(0).expand_as(counterfactual)

    def _remove_effect(
        self, factual: Tensor, counterfactual: Tensor, batch: SceneBatch, alpha: float | Tensor
    ) -> Prediction:
        """Y = Y_f − α·(Y_c − Y_ref), Y_ref the prediction for the reference context Ȳ_c.

        ``alpha``: a number, or ``A`` candidates (a 1-d tensor), which gives ``A·B`` rows, α-major.
        For a host with aligned modes, Y is the decoded prediction: trajectories and every logit
        (scales, maneuver codes and auxiliary losses are the factual pass's); three decode calls of
        B rows each, because the host protocol lets decode read the batch row by row. For a host
        whose modes are clusters of samples (``aligned_modes = False``), the subtraction happens on
        the samples before clustering: ``decode_hidden`` of the three passes in one call (shared
        noise), then one ``decode_readout``.
        """
        alphas = torch.as_tensor(alpha, dtype=factual.dtype, device=factual.device).reshape(-1)
        a = alphas.numel()
        ref = self._reference(counterfactual)
        if not getattr(self.host, "aligned_modes", True):
            hidden = self.host.decode_hidden(torch.cat([factual, counterfactual, ref], 0), batch, 3)
            h_f, h_c, h_r = hidden.chunk(3, 0)
            w = alphas.reshape(a, *([1] * h_f.dim()))
            h = (h_f.unsqueeze(0) - w * (h_c - h_r).unsqueeze(0)).flatten(0, 1)
            return self.host.decode_readout(h, factual.repeat(a, *([1] * (factual.dim() - 1))), batch)
        pf, pc, pr = (self.host.decode(x, batch) for x in (factual, counterfactual, ref))

        def tde(f: Tensor | None, c: Tensor | None, r: Tensor | None) -> Tensor | None:
            if f is None or c is None or r is None:
                return None
            return (f.unsqueeze(0) - alphas.reshape(a, *([1] * f.dim())) * (c - r).unsqueeze(0)).flatten(0, 1)

        def rep(x: Tensor | None) -> Tensor | None:
            return None if x is None or a == 1 else x.repeat(a, *([1] * (x.dim() - 1)))

        return Prediction(
            trajectories=tde(pf.trajectories, pc.trajectories, pr.trajectories),
            mode_logits=tde(pf.mode_logits, pc.mode_logits, pr.mode_logits),
            scales=pf.scales if a == 1 else rep(pf.scales),
            lateral_logits=tde(pf.lateral_logits, pc.lateral_logits, pr.lateral_logits),
            longitudinal_logits=tde(pf.longitudinal_logits, pc.longitudinal_logits, pr.longitudinal_logits),
            auxiliary_losses=dict(pf.auxiliary_losses),
            mode_maneuvers=pf.mode_maneuvers,
        )

    def _hidden_level(self, factual: Tensor, counterfactual: Tensor, batch: SceneBatch) -> Prediction:
        # one decode_hidden call over both passes, so a host that draws noise there (PGP's z) draws
        # it once per sample for both (CausalHTP shares z between the passes)
        hidden = self.host.decode_hidden(torch.cat([factual, counterfactual], 0), batch, 2)
        h_f, h_c = hidden.chunk(2, 0)
        return self.host.decode_readout(h_f - h_c, factual, batch)

    def forward(self, batch: SceneBatch, noise: Tensor | None = None) -> Prediction:
        """``noise``: optional ``n × B × N_m × D`` starting noise of the strata (reproducibility)."""
        if self.backdoor is None and not self._needs_counterfactual():
            self._last_parts = 1  # one pass (a calibration may have fused two just before)
            return self.host(batch)  # nothing to intervene on: exactly the host
        factual, counterfactual, tokens = self.contexts(batch, noise, self._needs_counterfactual())
        if counterfactual is None:
            pred = self.host.decode(factual, batch)
        elif self.combine in ("context", "learned"):
            context = factual - counterfactual
            if self.combiner is not None:
                context = context + self.combiner(torch.cat([factual, counterfactual], -1))
            pred = self.host.decode(context, batch)
        elif self.combine == "hidden":
            pred = self._hidden_level(factual, counterfactual, batch)
        else:
            if self.training:  # ``output``: the reference follows the counterfactual contexts
                self._update_reference(counterfactual)
            alpha = 1.0 if self.combine == "output" else self.tde_alpha
            pred = self._remove_effect(factual, counterfactual, batch, alpha)
        if self.training and self.backdoor is not None and self.stage != "causal" and tokens.map is not None:
            l_back = self.backdoor.loss(tokens.map.detach(), tokens.map_mask)
            pred.auxiliary_losses = {**pred.auxiliary_losses, "backdoor": self.backdoor_weight * l_back}
        return pred

    # ---- TDE calibration
    @torch.no_grad()
    def calibrate_tde(
        self,
        batches: Iterable[SceneBatch],
        alphas: Sequence[float] = (0.0, 0.25, 0.5, 0.75, 1.0),
        k: int | None = None,
        seed: int = 0,
    ) -> dict[float, float]:
        """Choose α of ``tde`` on held-out data; sets ``tde_alpha`` and the reference Ȳ_c.

        Two passes over ``batches`` (each with a future; a re-iterable such as a DataLoader is read
        twice — so it must yield the same batches each time: no shuffling, no random augmentation —
        and a one-shot iterator is stored first): the first averages the counterfactual
        context over every sample (Ȳ_c), the second scores every α in one go — the factual and
        counterfactual passes are computed once per batch and the candidates are a broadcast axis
        (Y(α) = Y_f − α·E). The score is minADE_k over the ``k`` most likely modes of Y(α) (``k`` = all
        modes by default), in metres; the lowest wins (ties: the smaller α). The strata of batch i
        are drawn with seed ``seed + i`` in both passes; the caller's random state is restored.

        Returns ``{α: minADE_k}``.
        """
        if self.combine != "tde" or self.counterfactual is None:
            raise ValueError(f"calibrate_tde needs combine='tde' and a counterfactual (combine={self.combine!r})")
        if isinstance(batches, Iterator):  # one-shot: the two passes need it stored
            batches = list(batches)
        was_training = self.training
        self.eval()
        try:
            # the strata are seeded per batch (torch.manual_seed also reseeds CUDA): restore both
            device = next(self.parameters(), torch.empty(0)).device
            with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
                scores = self._score_alphas(batches, torch.tensor(list(alphas), dtype=torch.float32), k, seed)
        finally:
            self.train(was_training)
        best = min(range(len(scores)), key=lambda j: (scores[j], float(alphas[j])))
        self.tde_alpha = float(alphas[best])
        return {float(x): v for x, v in zip(alphas, scores)}

    @torch.no_grad()
    def tde_predictions(self, batch: SceneBatch, alphas: Tensor) -> Prediction:
        """Y(α) = Y_f − α·(Y_c − Ȳ_ref) of ``combine="tde"`` for ``A`` candidate α at once: ``A·B``
        rows, α-major, from one factual and one counterfactual pass (the reference Ȳ_c is the one
        :meth:`calibrate_tde` stored). Row block j is what ``forward`` predicts with
        ``tde_alpha = alphas[j]``, computed through the subtraction even at α = 0 (there ``forward``
        returns the host's own prediction: the same numbers for a deterministic decoder)."""
        if self.combine != "tde" or self.counterfactual is None:
            raise ValueError(f"tde_predictions needs combine='tde' and a counterfactual (combine={self.combine!r})")
        factual, counterfactual, _ = self.contexts(batch)
        return self._remove_effect(factual, counterfactual, batch, alphas.to(factual.device))

    def _score_alphas(self, batches: Iterable[SceneBatch], alphas: Tensor, k: int | None, seed: int) -> list[float]:
        from causaltraj.metrics.functional import ade_per_mode, top_k_modes

        total, count = None, 0
        for i, batch in enumerate(batches):
            torch.manual_seed(seed + i)  # the strata of batch i are the same in both passes
            _, cf, _ = self.contexts(batch)
            total = cf.sum(0) if total is None else total + cf.sum(0)
            count += cf.shape[0]
        if total is None:
            raise ValueError("calibrate_tde got no batches")
        with torch.inference_mode(False):  # a normal tensor even when called inside a validation loop
            self.reference_context = (total / count).clone()
        a = len(alphas)
        sums, n = torch.zeros(a, dtype=torch.float64), 0
        for i, batch in enumerate(batches):
            if batch.future is None:
                raise ValueError("calibrate_tde needs batches with a ground-truth future")
            torch.manual_seed(seed + i)
            pred = self.tde_predictions(batch, alphas)  # A·B rows, α-major
            kk = pred.trajectories.shape[1] if k is None else min(k, pred.trajectories.shape[1])
            top = top_k_modes(pred.trajectories, pred.probs, kk)
            fut, mask = batch.future.repeat(a, 1, 1), batch.future_mask.repeat(a, 1)
            ade = ade_per_mode(top, fut, mask).amin(-1).view(a, -1).cpu().double()  # A × B
            sums += ade.nansum(1)
            n += ade.shape[1]
        return (sums / max(n, 1)).tolist()

    # ---- guard
    def check_sensitivity(
        self,
        batch: SceneBatch,
        map_features: Sequence[str] | None = None,
        vanish_ratio: float = 0.05,
        min_effect: float = 1e-3,
        warn: bool = True,
        seed: int = 0,
    ) -> dict[str, dict[str, float | bool]]:
        """How far the wrapped model's and its host's predictions move (m, mean over modes and steps)
        when each input group is removed (:func:`causaltraj.data.batch_interventions.default_interventions`).

        A group *vanishes* when the host moves by more than ``min_effect`` m and the wrapped model by
        less than ``vanish_ratio`` of that; a :class:`VanishedInputWarning` names each such group and
        the likely reason. The host here is the wrapper's own host module (same weights), so at the
        start of a fresh fit this is a check of the structure, not of anything learned. Eval mode, no
        gradient, the random state is restored (the probe forks it). Returns, per group,
        ``{"host": m, "wrapped": m, "vanished": bool}``.
        """
        from causaltraj.data.batch_interventions import default_interventions
        from causaltraj.plugins.sensitivity import input_sensitivity

        interventions = default_interventions(batch, map_features)
        wrapped = input_sensitivity(self, batch, interventions, seed=seed)
        host = input_sensitivity(self.host, batch, interventions, seed=seed)
        report: dict[str, dict[str, float | bool]] = {}
        for name in interventions:
            h, w = host[name]["all_modes"], wrapped[name]["all_modes"]
            report[name] = {"host": h, "wrapped": w, "vanished": h > min_effect and w < vanish_ratio * h}
        gone = [name for name, r in report.items() if r["vanished"]]
        if gone and warn:
            by_reason: dict[str, list[str]] = {}
            for name in gone:
                by_reason.setdefault(self._vanish_reason(name), []).append(
                    f"{name!r} (host {report[name]['host']:.3g} m, wrapped {report[name]['wrapped']:.3g} m)"
                )
            lines = [f"{', '.join(groups)}: {reason}" for reason, groups in by_reason.items()]
            warnings.warn(
                f"CausalWrapper around {type(self.host).__name__}: the wrapped model no longer responds to "
                "input groups its host uses (mean displacement when the group is removed): "
                + " ".join(lines)
                + " (Measured on the weights as they are now: at the start of a fresh fit, the untrained structure. "
                "Training can route a group through what the combination does not cancel; "
                "`causaltraj eval sensitivity` measures a trained checkpoint.)",
                VanishedInputWarning,
                stacklevel=2,
            )
        return report

    def _vanish_reason(self, group: str) -> str:
        if (
            group.startswith("map")
            and self.backdoor is not None
            and self.stage != "backdoor"
            and self.backdoor.stratifies
        ):
            return (
                "The backdoor draws its strata from the learned prior (strength=1.0), so the observed map "
                "no longer enters the map tokens; the map must reach the model another way (a BEV raster) "
                "or use a regulariser strength < 1."
            )
        if self.counterfactual is not None and self.combine in ("context", "learned"):
            return (
                f"combine={self.combine!r} subtracts the counterfactual context Ỹ_c from Ỹ, and every part of "
                f"{type(self.host).__name__}'s fused context that is additive in the target token cancels "
                "exactly; use combine='output', 'hidden' or 'tde'."
            )
        if self.counterfactual is not None:
            return (
                f"combine={self.combine!r} subtracts the counterfactual prediction, which cancels the part of "
                "the output that does not interact with the target (all of it for a decoder affine in its "
                "context); use combine='tde' with a smaller α."
            )
        return "The backdoor's strata replace the map tokens the host reads."

    # ---- state
    def _load_from_state_dict(self, state_dict: Mapping, prefix: str, *args, **kwargs) -> None:
        # checkpoints from before these buffers existed: no reference yet, α as constructed
        # (load_state_dict hands each module its own copy of the dict)
        state_dict.setdefault(prefix + "reference_context", torch.zeros(0))
        state_dict.setdefault(prefix + "tde_alpha_value", self.tde_alpha_value.clone())
        # the reference's shape is only known after the first batch
        self.reference_context = torch.empty_like(state_dict[prefix + "reference_context"])
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
        self._tde_alpha = float(self.tde_alpha_value)
