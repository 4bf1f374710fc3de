"""Argoverse 2 motion-forecasting challenge submission writer (a Lightning ``BasePredictionWriter``).

Configured under ``trainer.callbacks``; active only in ``causaltraj predict``. The file is av2's own
``av2.datasets.motion_forecasting.eval.submission.ChallengeSubmission`` written with its
``to_parquet``: one row per (scenario, track, mode) with the mode's probability and its 60 predicted
x and y (city frame, m). It is written to a temporary name in the same folder and renamed at the end
of prediction (never half-written).

av2's submission is scenario-level: mode k of every track of a scenario forms "world" k, and the K
world probabilities are shared by the scenario's tracks. With one predicted track per scenario (the
focal agent, ``targets: focal``) that is exactly the track's modes and probabilities. With several
(``targets: scored``) the modes are predicted per track, not jointly: world k pairs every track's
k-th most probable mode and its probability is the mean of those tracks' k-th probabilities,
renormalised — a documented approximation, not a joint prediction.

More than ``max_modes`` (the challenge's 6) modes: the most probable are kept and renormalised.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from causaltraj.data.argoverse2.options import FUTURE_STEPS
from causaltraj.eval.submission_writer import SubmissionWriter


def split_sample_id(sample_id: str) -> tuple[str, str]:
    """``"<scenario_id>/<track_id>"`` → (scenario id, track id)."""
    scenario, sep, track = sample_id.partition("/")
    if not sep or not scenario or not track:
        raise ValueError(f"sample id {sample_id!r} is not an Argoverse 2 id '<scenario_id>/<track_id>'")
    return scenario, track


def to_challenge_submission(
    sample_ids: list[str], trajectories_global: torch.Tensor, probs: torch.Tensor, max_modes: int = 6
) -> Any:
    """av2 ``ChallengeSubmission`` from ``trajectories_global`` B × K × 60 × 2 (m, city frame) and
    ``probs`` B × K (module docstring for scenarios with several tracks)."""
    from av2.datasets.motion_forecasting.eval.submission import ChallengeSubmission

    traj, p = trajectories_global.detach().cpu().double(), probs.detach().cpu().double()
    if traj.dim() != 4 or traj.shape[2:] != (FUTURE_STEPS, 2):
        raise ValueError(
            f"Argoverse 2 submission: trajectories must be B x K x {FUTURE_STEPS} x 2, got "
            f"{tuple(traj.shape)} (the challenge scores 6 s at 10 Hz)"
        )
    if p.shape != traj.shape[:2]:
        raise ValueError(f"Argoverse 2 submission: probs must be B x K = {tuple(traj.shape[:2])}, got {tuple(p.shape)}")
    k = min(max_modes, traj.shape[1])
    order = p.argsort(dim=-1, descending=True)[:, :k]  # each track's modes, most probable first
    traj = traj.gather(1, order[:, :, None, None].expand(-1, -1, *traj.shape[2:]))
    p = p.gather(1, order)
    rows: dict[str, list[int]] = defaultdict(list)
    for i, sid in enumerate(sample_ids):
        rows[split_sample_id(sid)[0]].append(i)
    predictions = {}
    for scenario, idx in rows.items():
        world = p[idx].mean(0)
        tracks = {split_sample_id(sample_ids[i])[1]: traj[i].numpy() for i in idx}
        if len(tracks) != len(idx):
            raise ValueError(f"Argoverse 2 submission: scenario {scenario} has the same track predicted twice")
        predictions[scenario] = ((world / world.sum()).numpy(), tracks)
    return ChallengeSubmission(predictions=predictions)


def write_submission(submission: Any, path: str | Path) -> Path:
    """``submission.to_parquet`` written atomically onto ``path`` (:func:`causaltraj.io.atomic_write`:
    a temporary file beside it, fsync'ed and renamed; av2's writer hands the path to pandas, which
    also takes an open binary file)."""
    from causaltraj.io import atomic_write

    return atomic_write(path, submission.to_parquet)


class Argoverse2SubmissionWriter(SubmissionWriter):
    """Args:
    output_path: the submission parquet to write; a relative path is taken inside the run folder
        (``trainer.default_root_dir``, which the CLI points at the run's own folder).
    max_modes: modes kept per track (the challenge takes 6).
    """

    def __init__(self, output_path: str = "submission.parquet", max_modes: int = 6) -> None:
        super().__init__(output_path)
        self.max_modes = max_modes

    def write_file(self, sample_ids: list[str], trajectories_global: torch.Tensor, probs: torch.Tensor) -> str:
        submission = to_challenge_submission(sample_ids, trajectories_global, probs, self.max_modes)
        write_submission(submission, self.output_path)
        modes = {len(np.atleast_1d(p)) for p, _ in submission.predictions.values()}
        return (
            f"Argoverse 2 submission: {len(sample_ids)} tracks of {len(submission.predictions)} scenarios, "
            f"{sorted(modes)} modes, written to {self.output_path}"
        )
