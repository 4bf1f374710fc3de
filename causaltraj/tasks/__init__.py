"""LightningModules: the base :class:`TrajectoryTask` and per-dataset tasks."""

from causaltraj.tasks.apolloscape import ApolloScapeTask
from causaltraj.tasks.losses import TrajectoryLoss
from causaltraj.tasks.mode_score_refit import ModeScoreRefit, refit_mode_scores
from causaltraj.tasks.trajectory import NonFiniteLossError, TrajectoryTask

__all__ = [
    "ApolloScapeTask",
    "ModeScoreRefit",
    "NonFiniteLossError",
    "TrajectoryLoss",
    "TrajectoryTask",
    "refit_mode_scores",
]
