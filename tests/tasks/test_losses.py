import math

import pytest
import torch

from causaltraj.data.batch import Prediction
from causaltraj.tasks.losses import TrajectoryLoss


def prediction_for(batch, k=3, requires_grad=True):
    traj = batch.future.unsqueeze(1).repeat(1, k, 1, 1) + torch.randn(batch.batch_size, k, *batch.future.shape[1:])
    traj.requires_grad_(requires_grad)
    scales = torch.ones_like(traj)
    return Prediction(
        trajectories=traj,
        mode_logits=torch.zeros(batch.batch_size, k, requires_grad=True),
        scales=scales,
        lateral_logits=torch.zeros(batch.batch_size, 3, requires_grad=True),
        longitudinal_logits=torch.zeros(batch.batch_size, 3, requires_grad=True),
    )


def test_min_ade_l0_picks_the_best_mode(synthetic_batch):
    pred = prediction_for(synthetic_batch)
    pred.trajectories.data[:, 1] = synthetic_batch.future  # mode 1 is perfect
    out = TrajectoryLoss(nll=False, maneuver_weight=0, learnable_weights=False)(pred, synthetic_batch)
    assert out["l0"].abs() < 1e-6


def test_nll_is_shifted_to_be_non_negative_and_mode_ce_targets_the_best_mode(synthetic_batch):
    pred = prediction_for(synthetic_batch)
    pred.trajectories.data[:, 2] = synthetic_batch.future
    pred.scales[:] = 0.05  # at the floor with zero error: the Laplace term is exactly 0
    out = TrajectoryLoss(maneuver_weight=0, learnable_weights=False)(pred, synthetic_batch)
    assert out["nll"] == pytest.approx(math.log(3), abs=1e-5)  # only the uniform mode CE remains


def test_gradients_flow_and_maneuver_labels_absent_give_zero_not_nan(synthetic_batch):
    pred = prediction_for(synthetic_batch)
    batch = synthetic_batch.replace(
        lateral_maneuver=torch.full_like(synthetic_batch.lateral_maneuver, -1),
        longitudinal_maneuver=torch.full_like(synthetic_batch.lateral_maneuver, -1),
    )
    loss_fn = TrajectoryLoss()
    out = loss_fn(pred, batch)
    assert torch.isfinite(out["loss"]) and out["maneuver"] == 0
    out["loss"].backward()
    assert pred.trajectories.grad.abs().sum() > 0 and loss_fn.log_vars.grad is not None


def test_wsade_weights_by_class_and_mse(synthetic_batch):
    pred = prediction_for(synthetic_batch)
    batch = synthetic_batch.replace(agent_type=torch.full_like(synthetic_batch.agent_type, 3))  # "other"
    with pytest.raises(ValueError, match="unknown L0"):
        TrajectoryLoss(l0="rmse")
    out = TrajectoryLoss(l0="wsade", learnable_weights=False)(pred, batch)
    assert out["l0"] == 0  # class "other" carries no weight in WSADE
    out = TrajectoryLoss(l0="mse", learnable_weights=False)(pred, synthetic_batch)
    assert out["l0"] > 0


def test_every_learnable_weight_gets_a_gradient_even_without_scales(synthetic_batch):
    # DDP fails on parameters that receive no gradient; a host without scales must not leave λ_1 out
    pred = prediction_for(synthetic_batch)
    pred.scales = None
    loss_fn = TrajectoryLoss()
    loss_fn(pred, synthetic_batch)["loss"].backward()
    assert loss_fn.log_vars.grad is not None and loss_fn.log_vars.grad.shape == (2,)


def test_maneuver_mode_selection_supervises_the_labelled_maneuver_mode(synthetic_batch):
    from causaltraj.baselines import CSLSTM

    pred = CSLSTM(future_steps=12, num_longitudinal=3)(synthetic_batch)
    pred.trajectories.data[:] = 50.0
    lat, lon = synthetic_batch.lateral_maneuver, synthetic_batch.longitudinal_maneuver
    labelled = lat * 3 + lon  # lateral-major mode index
    pred.trajectories.data[torch.arange(16), labelled] = synthetic_batch.future  # only that mode is perfect
    wrong = (labelled + 1) % 9
    pred.trajectories.data[torch.arange(16), wrong] = synthetic_batch.future + 0.01  # nearly perfect too
    out = TrajectoryLoss(mode_selection="maneuver", learnable_weights=False, nll=False, maneuver_weight=0)(
        pred, synthetic_batch
    )
    assert out["l0"] < 1e-5
    batch = synthetic_batch.replace(lateral_maneuver=torch.full_like(lat, -1))  # no labels: winner-takes-all
    out = TrajectoryLoss(mode_selection="maneuver", learnable_weights=False, nll=False, maneuver_weight=0)(pred, batch)
    assert out["l0"] < 1e-5


@pytest.mark.parametrize("learnable", [True, False])
def test_contributions_sum_to_the_loss_and_split_the_nll(synthetic_batch, learnable):
    pred = prediction_for(synthetic_batch)
    pred.auxiliary_losses = {"back": torch.tensor(0.7, requires_grad=True)}
    loss_fn = TrajectoryLoss(learnable_weights=learnable)
    with torch.no_grad():
        loss_fn.log_vars.copy_(torch.tensor([0.3, -0.4]))
    out, parts = loss_fn(pred, synthetic_batch), loss_fn.contributions(pred, synthetic_batch)
    assert float(sum(parts.values())) == pytest.approx(float(out["loss"]), rel=1e-6)
    # independent computation of the mode cross-entropy: logits all 0 → log K, weighted by exp(-s1)
    w1 = math.exp(0.4) if learnable else 1.0
    assert float(parts["mode_ce"]) == pytest.approx(w1 * math.log(3), rel=1e-6)
    assert float(parts["laplace"] + parts["mode_ce"]) == pytest.approx(w1 * float(out["nll"]), rel=1e-6)
    assert ("weighting" in parts) == learnable and float(parts["back"]) == pytest.approx(0.7)
    # each part keeps its graph: the cross-entropy reaches the logits and not the trajectories
    g_traj, g_logits = torch.autograd.grad(parts["mode_ce"], [pred.trajectories, pred.mode_logits], allow_unused=True)
    assert g_traj is None and g_logits.abs().sum() > 0
