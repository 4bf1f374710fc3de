"""Data: the batch contract, readers, datamodules, transforms and the synthetic benchmark."""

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
from causaltraj.data.synthetic_datamodule import SyntheticDataModule, SyntheticTrajectoryDataset

__all__ = [
    "AGENT_FEATURES", "AgentType", "BatchValidationError", "LateralManeuver", "LongitudinalManeuver",
    "Prediction", "SampleCollator", "SceneBatch", "SyntheticDataModule", "SyntheticTrajectoryDataset",
    "TrajectoryDataModule", "TrajectorySample", "collate_samples",
]
