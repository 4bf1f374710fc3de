"""LightningModules: the base :class:`TrajectoryTask` and per-dataset tasks."""

from causaltraj.tasks.apolloscape import ApolloScapeTask
from causaltraj.tasks.losses import TrajectoryLoss
from causaltraj.tasks.trajectory import NonFiniteLossError, TrajectoryTask

__all__ = ["ApolloScapeTask", "NonFiniteLossError", "TrajectoryLoss", "TrajectoryTask"]
