"""causaltraj: a PyTorch Lightning model zoo for trajectory prediction with plug-in causal modules."""

from causaltraj.data.batch import Prediction, SceneBatch, TrajectorySample, collate_samples
from causaltraj.plugins.wrapper import CausalWrapper

__version__ = "0.1.0"

__all__ = ["CausalWrapper", "Prediction", "SceneBatch", "TrajectorySample", "__version__", "collate_samples"]
