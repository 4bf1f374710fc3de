"""causaltraj: a PyTorch Lightning model zoo for trajectory prediction with plug-in causal modules."""

from causaltraj.data.batch import Prediction, SceneBatch, TrajectorySample, collate_samples

__version__ = "0.1.0"

__all__ = ["Prediction", "SceneBatch", "TrajectorySample", "__version__", "collate_samples"]
