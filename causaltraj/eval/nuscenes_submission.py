"""nuScenes prediction-challenge submission writer (a Lightning ``BasePredictionWriter``).

Configured under ``trainer.callbacks``; active only in ``causaltraj predict``. For every predicted
agent (``sample_id`` = the challenge token ``<instance>_<sample>``) it builds the devkit's
``nuscenes.eval.prediction.data_classes.Prediction`` — K × T_f × 2 global coordinates (m), the mode
probabilities — and writes the list of their ``serialize()`` dicts as one JSON file, the format
``nuscenes/eval/prediction/compute_metrics.py`` reads. More than ``max_modes`` (the devkit's limit, 25)
modes: the most probable ones are kept and their probabilities renormalised. The file is written to a
temporary name in the same folder and renamed at the end of prediction (never half-written).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from causaltraj.eval.submission_writer import SubmissionWriter
from causaltraj.io_files import atomic_write_bytes


def to_devkit_predictions(
    tokens: list[str], trajectories_global: torch.Tensor, probs: torch.Tensor, max_modes: int = 25
) -> list[Any]:
    """Devkit ``Prediction`` objects from ``trajectories_global`` B × K × T × 2 (m) and ``probs`` B × K."""
    from nuscenes.eval.prediction.data_classes import MAX_NUMBER_OF_MODES, Prediction

    if max_modes > MAX_NUMBER_OF_MODES:
        raise ValueError(f"max_modes {max_modes} exceeds the devkit's limit of {MAX_NUMBER_OF_MODES} modes")
    traj, p = trajectories_global.detach().cpu().double(), probs.detach().cpu().double()
    if traj.shape[1] > max_modes:
        top = p.topk(max_modes, dim=-1).indices
        traj = traj.gather(1, top[:, :, None, None].expand(-1, -1, *traj.shape[2:]))
        p = p.gather(1, top)
        p = p / p.sum(-1, keepdim=True)
    out = []
    for tok, t, q in zip(tokens, traj.numpy(), p.numpy()):
        parts = tok.split("_")
        if len(parts) != 2:
            raise ValueError(f"sample id {tok!r} is not a nuScenes challenge token '<instance>_<sample>'")
        out.append(
            Prediction(
                instance=parts[0],
                sample=parts[1],
                prediction=np.ascontiguousarray(t),
                probabilities=np.ascontiguousarray(q),
            )
        )
    return out


def write_submission(predictions: list[Any], path: str | Path) -> Path:
    """Serialise devkit ``Prediction`` objects to ``path`` (JSON list), atomically."""
    # fsynced temporary file + rename (causaltraj.io.atomic_write)
    return atomic_write_bytes(Path(path), json.dumps([p.serialize() for p in predictions]).encode())


class NuScenesSubmissionWriter(SubmissionWriter):
    """Args:
    output_path: the submission JSON to write; a relative path is taken inside the run folder
        (``trainer.default_root_dir``, which the CLI points at the run's own folder).
    max_modes: modes kept per agent (≤ 25, the challenge's limit).
    """

    def __init__(self, output_path: str = "submission.json", max_modes: int = 25) -> None:
        super().__init__(output_path)
        self.max_modes = max_modes

    def write_file(self, sample_ids: list[str], trajectories_global: torch.Tensor, probs: torch.Tensor) -> str:
        predictions = to_devkit_predictions(sample_ids, trajectories_global, probs, self.max_modes)
        write_submission(predictions, self.output_path)
        modes = {p.number_of_modes for p in predictions}
        return f"nuScenes submission: {len(predictions)} agents, {sorted(modes)} modes, written to {self.output_path}"
