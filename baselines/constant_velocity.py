"""Constant-velocity baseline: the last observed step's displacement, repeated. No parameters."""

from __future__ import annotations

import torch
from torch import nn

from causaltraj.data.batch import Prediction, SceneBatch


class ConstantVelocity(nn.Module):
    """Extrapolates the displacement between the last two observed steps (one mode).

    Args:
        future_steps: T_f to predict.

    If either of the last two steps is unobserved, the velocity features (x, y, vx, vy, … with the
    step length ``dt``) are not trusted either and the agent is predicted to stand still.
    """

    num_modes = 1

    def __init__(self, future_steps: int = 12) -> None:
        super().__init__()
        self.future_steps = future_steps

    def forward(self, batch: SceneBatch) -> Prediction:
        xy = batch.target_history[..., :2]  # B × T_h × 2
        ok = (batch.target_history_mask[:, -1] & batch.target_history_mask[:, -2]).unsqueeze(-1)
        step = (xy[:, -1] - xy[:, -2]) * ok  # m per step
        t = torch.arange(1, self.future_steps + 1, device=xy.device, dtype=xy.dtype)
        traj = xy[:, -1, None, :] + t[None, :, None] * step[:, None, :]
        b = xy.shape[0]
        return Prediction(trajectories=traj.unsqueeze(1), mode_logits=xy.new_zeros(b, 1))
