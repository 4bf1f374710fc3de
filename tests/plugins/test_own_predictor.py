"""The README's "your own model in 30 lines": a user-defined host, wrapped and trained."""

import lightning.pytorch as pl
import torch
from torch import nn

from causaltraj import CausalWrapper, Prediction, SceneBatch
from causaltraj.data import SyntheticDataModule
from causaltraj.plugins import DiffusionBackdoor, SceneTokens
from causaltraj.tasks import TrajectoryTask


class TinyPredictor(nn.Module):
    """MLP encoders, mean-pooled context, K straight-line-ish modes."""

    num_modes, context_dim = 3, 32

    def __init__(self, steps: int = 12, hist: int = 6):
        super().__init__()
        self.steps = steps
        self.agent = nn.Linear(hist * 6, 32)
        self.lane = nn.Linear(8, 32)
        self.head = nn.Linear(32, self.num_modes * (steps * 2 + 1))

    def encode(self, batch: SceneBatch) -> SceneTokens:
        target = self.agent(batch.target_history.flatten(1) * 0.1)
        nbrs = self.agent(batch.neighbour_history.flatten(2) * 0.1)
        lanes = self.lane(batch.map_polylines * 0.1).amax(2)  # B × N_m × 32
        return SceneTokens(target, nbrs, batch.neighbour_mask, map=lanes, map_mask=batch.map_mask)

    def fuse(self, t: SceneTokens) -> torch.Tensor:
        m = t.map_mask.unsqueeze(-1).float()
        return t.target + (t.map * m).sum(1) / m.sum(1).clamp(min=1)

    def decode(self, context: torch.Tensor, batch: SceneBatch) -> Prediction:
        out = self.head(torch.relu(context)).view(-1, self.num_modes, self.steps * 2 + 1)
        traj = out[..., :-1].view(-1, self.num_modes, self.steps, 2).cumsum(2) * 10
        return Prediction(trajectories=traj, mode_logits=out[..., -1])

    def forward(self, batch: SceneBatch) -> Prediction:
        return self.decode(self.fuse(self.encode(batch)), batch)


def test_user_defined_host_trains_wrapped():
    torch.manual_seed(0)
    model = CausalWrapper(TinyPredictor(), backdoor=DiffusionBackdoor(32, sample_steps=2), n_strata=2)
    task = TrajectoryTask(model, optimizer=lambda p: torch.optim.Adam(p, lr=3e-3))
    dm = SyntheticDataModule(num_train=64, num_val=32, num_test=32, batch_size=16)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    before = task.loss_fn(task(batch), batch)["l0"].item()
    pl.Trainer(max_epochs=8, accelerator="cpu", logger=False, enable_checkpointing=False,
               enable_progress_bar=False, enable_model_summary=False, limit_val_batches=0).fit(task, datamodule=dm)
    after = task.loss_fn(task(batch), batch)["l0"].item()
    assert after < 0.8 * before
