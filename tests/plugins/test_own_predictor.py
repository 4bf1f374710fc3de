"""The README's "Wrap your own predictor": a user-defined host, wrapped, trained, and still reading its map."""

import lightning.pytorch as pl
import pytest
import torch
from torch import nn

from causaltraj import CausalWrapper, Prediction, SceneBatch
from causaltraj.data import SyntheticDataModule
from causaltraj.data.synthetic import MAP_FEATURES
from causaltraj.plugins import DiffusionBackdoor, SceneTokens, VanishedInputWarning
from causaltraj.tasks import TrajectoryTask


class TinyPredictor(nn.Module):
    """MLP encoders, mean-pooled context, K straight-line-ish modes (the README's model, verbatim)."""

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


def _fit(model, dm, epochs):
    task = TrajectoryTask(model, optimizer=lambda p: torch.optim.Adam(p, lr=3e-3))
    pl.Trainer(
        max_epochs=epochs,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
    ).fit(task, datamodule=dm)
    return task


def test_readme_example_trains_calibrates_and_still_depends_on_its_map():
    torch.manual_seed(0)
    # the README's line, then its calibration step
    model = CausalWrapper(TinyPredictor(), backdoor=DiffusionBackdoor(32, sample_steps=2), n_strata=2)
    dm = SyntheticDataModule(num_train=64, num_val=32, num_test=32, batch_size=16)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    task = TrajectoryTask(model)
    before = task.loss_fn(task(batch), batch)["l0"].item()
    _fit(model, dm, 6)
    after = task.loss_fn(task(batch), batch)["l0"].item()
    assert after < 0.8 * before
    scores = model.calibrate_tde(dm.val_dataloader())
    assert set(scores) == {0.0, 0.25, 0.5, 0.75, 1.0} and model.tde_alpha == min(scores, key=scores.get)
    # the map must survive even the full counterfactual effect (α = 1): the decoder's ReLU keeps the
    # map's interaction with the target, which context subtraction cancels exactly (next test)
    for alpha in (model.tde_alpha, 1.0):
        model.tde_alpha = alpha
        report = model.check_sensitivity(batch, MAP_FEATURES, warn=False)
        assert report["map"]["wrapped"] > 0.1 * report["map"]["host"] > 0, (alpha, report["map"])


def test_context_subtraction_cancels_the_readme_models_map_and_the_guard_says_so(synthetic_batch):
    torch.manual_seed(0)
    model = CausalWrapper(TinyPredictor(), combine="context")
    with pytest.warns(VanishedInputWarning, match=r"'map' \(host .* m, wrapped .* m\).*combine='context'") as caught:
        report = model.check_sensitivity(synthetic_batch, MAP_FEATURES)
    # it says what it measured: these weights, not what training will make of them
    assert "Measured on the weights as they are now" in str(caught[0].message)
    assert report["map"]["vanished"] and report["map"]["wrapped"] < 1e-4 < report["map"]["host"]
    assert not report["history"]["vanished"]  # the target token is what survives
    assert report["neighbours"]["host"] == 0 and not report["neighbours"]["vanished"]  # never used: no warning
