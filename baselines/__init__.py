"""Host predictors (plain ``nn.Module``s), installed as ``causaltraj.baselines``."""

from causaltraj.baselines.constant_velocity import ConstantVelocity
from causaltraj.baselines.cs_lstm import CSLSTM
from causaltraj.baselines.gru import GRUPredictor
from causaltraj.baselines.pgp import PGP

__all__ = ["CSLSTM", "PGP", "ConstantVelocity", "GRUPredictor"]
