"""Host predictors (plain ``nn.Module``s), installed as ``causaltraj.baselines``."""

from causaltraj.baselines.constant_velocity import ConstantVelocity
from causaltraj.baselines.cs_lstm import CSLSTM
from causaltraj.baselines.gru import GRUPredictor

__all__ = ["CSLSTM", "ConstantVelocity", "GRUPredictor"]
