"""The host protocol of the causal plug-in: encode → fuse → decode (DESIGN.md, "Predictors and the plug-in").

A host predictor exposes

* ``encode(batch) -> SceneTokens`` — target token X^h, neighbour tokens T^h, map tokens S^h and
  optional BEV tokens B^h, with masks;
* ``fuse(tokens) -> Tensor`` — the context ``B × D_ctx`` the decoder reads;
* ``decode(context, batch) -> Prediction``;

and keeps ``forward(batch) = decode(fuse(encode(batch)), batch)`` so that it works unwrapped.
``CausalWrapper`` (the plug-in issue) intervenes between these steps: it stratifies ``tokens.map``
with the diffusion backdoor and reruns ``fuse`` with the target token replaced by a counterfactual.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from torch import Tensor

from causaltraj.data.batch import Prediction, SceneBatch


@dataclass
class SceneTokens:
    """Encoded scene. ``D`` is the host's token width.

    * ``target``: ``B × D`` (X^h)
    * ``neighbours``: ``B × N_a × D`` (T^h), ``neighbour_mask``: ``B × N_a`` bool
    * ``map``: ``B × N_m × D`` (S^h) or ``None`` when the dataset has no map; ``map_mask``: ``B × N_m``
    * ``bev``: ``B × N_b × D`` (B^h) or ``None``; ``bev_mask``: ``B × N_b``
    """

    target: Tensor
    neighbours: Tensor
    neighbour_mask: Tensor
    map: Tensor | None = None
    map_mask: Tensor | None = None
    bev: Tensor | None = None
    bev_mask: Tensor | None = None

    def replace(self, **changes) -> SceneTokens:
        return dataclasses.replace(self, **changes)


@runtime_checkable
class CausalHost(Protocol):
    """What ``CausalWrapper`` needs from a host predictor."""

    num_modes: int

    def encode(self, batch: SceneBatch) -> SceneTokens: ...

    def fuse(self, tokens: SceneTokens) -> Tensor: ...

    def decode(self, context: Tensor, batch: SceneBatch) -> Prediction: ...
