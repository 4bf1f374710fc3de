"""Data: the batch contract, readers, datamodules, transforms and the synthetic benchmark.

The names below are imported on first use (PEP 562): ``causaltraj.data.check`` and other light
modules of this package load without torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: public name → module that defines it
_LAZY = {
    **dict.fromkeys(("APOLLO_AGENT_FEATURES", "ApolloScapeDataModule", "ApolloScapeDataset"),
                    "causaltraj.data.apolloscape"),
    **dict.fromkeys(("AGENT_FEATURES", "AgentType", "BatchValidationError", "LateralManeuver",
                     "LongitudinalManeuver", "Prediction", "SampleCollator", "SceneBatch", "TrajectorySample",
                     "collate_samples"), "causaltraj.data.batch"),
    "TrajectoryDataModule": "causaltraj.data.datamodule",
    **dict.fromkeys(("EthUcyDataModule", "EthUcyDataset"), "causaltraj.data.ethucy"),
    **dict.fromkeys(("SyntheticDataModule", "SyntheticTrajectoryDataset"), "causaltraj.data.synthetic_datamodule"),
}

__all__ = [
    "AGENT_FEATURES", "APOLLO_AGENT_FEATURES", "AgentType", "ApolloScapeDataModule",
    "ApolloScapeDataset", "BatchValidationError", "EthUcyDataModule", "EthUcyDataset",
    "LateralManeuver", "LongitudinalManeuver", "Prediction", "SampleCollator", "SceneBatch",
    "SyntheticDataModule", "SyntheticTrajectoryDataset", "TrajectoryDataModule",
    "TrajectorySample", "collate_samples",
]

if TYPE_CHECKING:
    from causaltraj.data.apolloscape import (
        APOLLO_AGENT_FEATURES,
        ApolloScapeDataModule,
        ApolloScapeDataset,
    )
    from causaltraj.data.batch import (
        AGENT_FEATURES,
        AgentType,
        BatchValidationError,
        LateralManeuver,
        LongitudinalManeuver,
        Prediction,
        SampleCollator,
        SceneBatch,
        TrajectorySample,
        collate_samples,
    )
    from causaltraj.data.datamodule import TrajectoryDataModule
    from causaltraj.data.ethucy import EthUcyDataModule, EthUcyDataset
    from causaltraj.data.synthetic_datamodule import SyntheticDataModule, SyntheticTrajectoryDataset


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value  # later lookups skip this function
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
