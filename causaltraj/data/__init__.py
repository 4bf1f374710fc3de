"""Data: the batch contract, readers, datamodules, transforms and the synthetic benchmark."""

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

__all__ = [
    "APOLLO_AGENT_FEATURES", "AGENT_FEATURES", "ApolloScapeDataModule", "ApolloScapeDataset",
    "EthUcyDataModule", "EthUcyDataset", "AgentType", "BatchValidationError", "LateralManeuver", "LongitudinalManeuver",
    "Prediction", "SampleCollator", "SceneBatch", "SyntheticDataModule", "SyntheticTrajectoryDataset",
    "TrajectoryDataModule", "TrajectorySample", "collate_samples",
]
