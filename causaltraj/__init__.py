"""causaltraj: a PyTorch Lightning model zoo for trajectory prediction with plug-in causal modules.

The public names below are imported on first use (PEP 562), so that importing a light submodule —
the console script, ``causaltraj --help``, a tool's ``--help`` — does not pay for torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: public name → module that defines it
_LAZY = {
    "CausalWrapper": "causaltraj.plugins.wrapper",
    "Prediction": "causaltraj.data.batch",
    "SceneBatch": "causaltraj.data.batch",
    "TrajectorySample": "causaltraj.data.batch",
    "collate_samples": "causaltraj.data.batch",
}

__all__ = ["CausalWrapper", "Prediction", "SceneBatch", "TrajectorySample", "__version__", "collate_samples"]

if TYPE_CHECKING:
    from causaltraj.data.batch import Prediction, SceneBatch, TrajectorySample, collate_samples
    from causaltraj.plugins.wrapper import CausalWrapper


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value  # later lookups skip this function
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
