import lightning.pytorch as pl
import pytest
import torch

from causaltraj.baselines import ConstantVelocity, GRUPredictor
from causaltraj.data import SyntheticDataModule
from causaltraj.data.batch import Prediction
from causaltraj.metrics.functional import min_ade
from causaltraj.tasks import NonFiniteLossError, TrajectoryTask


def small_dm(**kw):
    return SyntheticDataModule(num_train=64, num_val=32, num_test=32, batch_size=16, **kw)


def trainer(**kw):
    return pl.Trainer(
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        **kw,
    )


def test_metric_names_follow_stage_slash_metric_and_skip_unreachable_k():
    task = TrajectoryTask(GRUPredictor(num_modes=6, hidden_dim=16))
    results = trainer().validate(task, datamodule=small_dm())[0]
    assert {"val/minADE_1", "val/minADE_5", "val/minFDE_5", "val/MR_5"} <= set(results)
    assert not any(k.endswith("_10") for k in results)  # 10 modes were asked for, the model has 6
    assert all(torch.isfinite(torch.tensor(v)) for v in results.values())


def test_constant_velocity_metrics_equal_the_functional_computation():
    dm = small_dm(with_map=False)
    task = TrajectoryTask(ConstantVelocity(12), eval_modes=(1,))
    results = trainer().test(task, datamodule=dm)[0]
    per = torch.cat([min_ade(task.model(b).trajectories, b.future, b.future_mask) for b in dm.test_dataloader()])
    assert results["test/minADE_1"] == pytest.approx(per.mean().item(), rel=1e-5)


def test_training_reduces_the_loss():
    torch.manual_seed(0)
    task = TrajectoryTask(GRUPredictor(num_modes=3, hidden_dim=32), optimizer=lambda p: torch.optim.Adam(p, lr=3e-3))
    dm = small_dm()
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    before = task.loss_fn(task(batch), batch)["l0"].item()
    trainer(max_epochs=15, limit_val_batches=0).fit(task, datamodule=dm)
    after = task.loss_fn(task(batch), batch)["l0"].item()
    assert after < 0.7 * before


class Exploding(torch.nn.Module):
    num_modes = 1

    def __init__(self):
        super().__init__()
        self.w = torch.nn.Parameter(torch.ones(()))

    def forward(self, batch):
        b, t = batch.future.shape[:2]
        return Prediction(trajectories=torch.full((b, 1, t, 2), float("nan")) * self.w, mode_logits=torch.zeros(b, 1))


def test_a_nan_loss_stops_training_with_the_step():
    with pytest.raises(NonFiniteLossError, match="global step 0"):
        trainer(max_epochs=1, num_sanity_val_steps=0).fit(TrajectoryTask(Exploding()), datamodule=small_dm())


def test_nan_predictions_in_evaluation_fail_clearly_instead_of_reporting_nan():
    with pytest.raises(ValueError, match="predictions hold NaN"):
        trainer().validate(TrajectoryTask(Exploding()), datamodule=small_dm())


def test_predict_returns_global_coordinates():
    dm = small_dm()
    task = TrajectoryTask(ConstantVelocity(12))
    first = trainer().predict(task, datamodule=dm)[0]
    assert first["trajectories"].shape == (16, 1, 12, 2) and len(first["sample_ids"]) == 16
    scenes = dm.datasets["predict"].scenes
    origin, heading = torch.tensor(scenes.origin[:16]), torch.tensor(scenes.heading[:16])
    local = first["trajectories"][:, 0]
    rot = torch.stack(
        [torch.stack([heading.cos(), -heading.sin()], -1), torch.stack([heading.sin(), heading.cos()], -1)], -2
    )
    expected = torch.einsum("bij,btj->bti", rot, local) + origin[:, None]
    assert torch.allclose(first["trajectories_global"][:, 0], expected, atol=1e-3)


def _guarded_fit(guard: bool, combine: str):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "plugins"))
    from test_own_predictor import TinyPredictor

    from causaltraj import CausalWrapper
    from causaltraj.plugins import DiffusionBackdoor

    pl.seed_everything(0, verbose=False)
    model = CausalWrapper(TinyPredictor(), backdoor=DiffusionBackdoor(32, sample_steps=2), n_strata=2, combine=combine)
    task = TrajectoryTask(model, sensitivity_guard=guard, optimizer=lambda p: torch.optim.Adam(p, lr=3e-3))
    trainer(max_steps=3, limit_val_batches=0).fit(task, datamodule=small_dm())
    return task


def test_the_guard_warns_at_fit_start_when_the_wrapper_cancels_an_input():
    from causaltraj.plugins import VanishedInputWarning

    with pytest.warns(VanishedInputWarning, match="'map: crosswalks'"):  # map attributes named by the datamodule
        task = _guarded_fit(True, "context")
    assert task.sensitivity_report["map"]["vanished"]
    assert _guarded_fit(False, "context").sensitivity_report is None


def test_the_guard_measures_the_trained_weights_again_at_fit_end():
    from causaltraj.plugins import VanishedInputWarning

    # context subtraction cancels the map by construction, so training cannot bring it back: the
    # end-of-fit measurement warns again, on the weights training produced
    with pytest.warns(VanishedInputWarning, match="after training.*'map'"):
        cancelled = _guarded_fit(True, "context")
    assert cancelled.trained_sensitivity_report["map"]["vanished"]
    # the default-style combination keeps the map; the end report is a second measurement on the same
    # batch (same groups), of different weights (different numbers)
    kept = _guarded_fit(True, "output")
    start, end = kept.sensitivity_report, kept.trained_sensitivity_report
    assert end is not None and set(end) == set(start) and not end["map"]["vanished"]
    assert any(end[g]["wrapped"] != start[g]["wrapped"] for g in start)
    assert _guarded_fit(False, "output").trained_sensitivity_report is None


def _spied_fit(monkeypatch, reports=None):
    # the guard's calls, with a copy of each batch; ``reports`` replaces the measurements (start, end)
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "plugins"))
    from test_own_predictor import TinyPredictor

    from causaltraj import CausalWrapper

    pl.seed_everything(0, verbose=False)
    model = CausalWrapper(TinyPredictor(), combine="output")
    calls = []
    real = model.check_sensitivity

    def spy(batch, map_features=None, **kw):
        calls.append(batch.target_history.clone())
        return reports[len(calls) - 1] if reports else real(batch, map_features, **kw)

    monkeypatch.setattr(model, "check_sensitivity", spy)
    task = TrajectoryTask(model, optimizer=lambda p: torch.optim.Adam(p, lr=3e-3))
    trainer(max_steps=3, limit_val_batches=0).fit(task, datamodule=small_dm())
    return task, calls


def test_the_guard_measures_the_start_batch_again_and_lets_go_of_it(monkeypatch):
    task, calls = _spied_fit(monkeypatch)
    assert len(calls) == 2 and torch.equal(calls[0], calls[1])  # the same batch, start and end
    assert task._guard_batch is None
    # a second fit starts from nothing of the first: its own batch, its own two reports
    trainer(max_steps=6, limit_val_batches=0).fit(task, datamodule=small_dm())
    assert task.trained_sensitivity_report is not None and task._guard_batch is None


def test_the_guard_says_which_groups_training_brought_back_and_which_it_lost(monkeypatch, caplog):
    import logging

    from causaltraj.plugins import VanishedInputWarning

    def row(host: float, wrapped: float, vanished: bool) -> dict:
        return {"host": host, "wrapped": wrapped, "vanished": vanished}

    start = {"map": row(1.0, 0.0, True), "history": row(1.0, 1.0, False), "neighbours": row(1.0, 0.0, True)}
    # map comes back; history is newly lost; the trained host stopped using the neighbours, and so
    # did the wrapped model: not "back"
    end = {"map": row(1.0, 0.5, False), "history": row(1.0, 0.0, True), "neighbours": row(0.0, 0.0, False)}
    with caplog.at_level(logging.INFO), pytest.warns(VanishedInputWarning) as warned:
        _spied_fit(monkeypatch, reports=[start, end])
    after = [str(w.message) for w in warned if "after training" in str(w.message)]
    assert len(after) == 1 and "no longer responds to 'history'" in after[0] and "still" not in after[0]
    info = [r.getMessage() for r in caplog.records if "respond after training" in r.getMessage()]
    assert len(info) == 1 and "'map'" in info[0] and "'neighbours'" not in info[0]


def test_the_guard_changes_nothing_about_training():
    # it measures on the first batch the loader yields, without gradient, and restores the random
    # state (the strata draw numbers): the trained weights are bit-identical with and without it
    a, b = _guarded_fit(True, "output"), _guarded_fit(False, "output")
    assert a.sensitivity_report is not None and not a.sensitivity_report["map"]["vanished"]
    sa, sb = a.model.state_dict(), b.model.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


def test_tde_alpha_is_chosen_on_validation_in_fit_and_saved_with_the_checkpoint(tmp_path):
    """A ``combine="tde"`` wrapper trained by the task leaves fit with the α validation prefers
    (here among candidates that exclude its initial 0, so an uncalibrated model cannot pass), the
    same α that an independent calibration of the final weights picks, and that α in the checkpoint."""
    from lightning.pytorch.callbacks import ModelCheckpoint

    from causaltraj.plugins import CausalWrapper

    torch.manual_seed(0)
    model = CausalWrapper(GRUPredictor(num_modes=3, hidden_dim=16), combine="tde")
    task = TrajectoryTask(model, eval_modes=[1, 3], tde_alphas=(0.5, 1.0))
    checkpoint = ModelCheckpoint(dirpath=tmp_path, save_last=True)
    fit = pl.Trainer(
        accelerator="cpu",
        logger=False,
        max_epochs=1,
        callbacks=[checkpoint],
        enable_progress_bar=False,
        enable_model_summary=False,
    )
    dm = small_dm()
    fit.fit(task, datamodule=dm)
    assert set(task.tde_scores) == {0.5, 1.0} and model.tde_alpha == min(task.tde_scores, key=task.tde_scores.get)
    assert fit.callback_metrics["val/tde_alpha"] == model.tde_alpha
    chosen, reference = model.tde_alpha, model.reference_context.clone()
    assert reference.numel() > 0
    again = model.calibrate_tde(dm.val_dataloader(), alphas=(0.5, 1.0))
    assert again == pytest.approx(task.tde_scores) and model.tde_alpha == chosen
    state = torch.load(tmp_path / "last.ckpt", weights_only=True)["state_dict"]
    assert float(state["model.tde_alpha_value"]) == chosen
    assert torch.equal(state["model.reference_context"], reference)

    # with worker processes (persistent, so a second iter() of the loop's loader would reset the loop's
    # iterator) the validation loop still scores every batch
    seen = []

    class CountBatches(pl.Callback):
        def on_validation_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0):
            if not trainer.sanity_checking:
                seen.append(batch_idx)

    task = TrajectoryTask(model, eval_modes=[1, 3], tde_alphas=(0.5, 1.0))
    trainer(max_epochs=1, callbacks=[CountBatches()]).fit(task, datamodule=small_dm(num_workers=1))
    assert seen == [0, 1]  # 32 validation scenes in batches of 16

    off = CausalWrapper(GRUPredictor(num_modes=3, hidden_dim=16), combine="tde")
    task = TrajectoryTask(off, eval_modes=[1, 3], tde_calibration=False)
    trainer(max_epochs=1).fit(task, datamodule=small_dm())
    assert task.tde_scores is None and off.tde_alpha == 0.0 and off.reference_context.numel() == 0


def test_reduce_lr_on_plateau_steps_on_the_monitored_validation_metric():
    # a rate too small to move the metric by ReduceLROnPlateau's relative threshold (1e-4): every
    # epoch after the first is a plateau, and with patience 0 each halves the rate
    task = TrajectoryTask(
        GRUPredictor(num_modes=1, hidden_dim=8),
        eval_modes=(1,),
        optimizer=lambda p: torch.optim.SGD(p, lr=1e-12),
        lr_scheduler=lambda o: torch.optim.lr_scheduler.ReduceLROnPlateau(o, factor=0.5, patience=0),
        lr_monitor="val/minADE_1",
    )
    fit = trainer(max_epochs=3, limit_train_batches=1, limit_val_batches=1)
    fit.fit(task, datamodule=small_dm())
    assert fit.lr_scheduler_configs[0].monitor == "val/minADE_1"
    assert fit.optimizers[0].param_groups[0]["lr"] == pytest.approx(0.25e-12)
