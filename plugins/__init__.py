"""Causal plug-in modules, installed as ``causaltraj.plugins``.

The host protocol lives here; ``CausalWrapper`` and ``DiffusionBackdoor`` arrive with the plug-in
issue and are re-exported as ``from causaltraj import CausalWrapper``.
"""

from causaltraj.plugins.host import CausalHost, SceneTokens

__all__ = ["CausalHost", "SceneTokens"]
