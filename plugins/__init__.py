"""Causal plug-in modules, installed as ``causaltraj.plugins``: the host protocol, the diffusion
backdoor, counterfactual strategies and :class:`CausalWrapper` (also ``from causaltraj import CausalWrapper``)."""

from causaltraj.plugins.counterfactual import COUNTERFACTUALS, CounterfactualHistory
from causaltraj.plugins.diffusion import DiffusionBackdoor, NoiseSchedule, TokenDenoiser
from causaltraj.plugins.host import CausalHost, SceneTokens
from causaltraj.plugins.wrapper import CausalWrapper

__all__ = ["COUNTERFACTUALS", "CausalHost", "CausalWrapper", "CounterfactualHistory", "DiffusionBackdoor",
           "NoiseSchedule", "SceneTokens", "TokenDenoiser"]
