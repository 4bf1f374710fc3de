"""The mode-score refit: only the score head changes, it keeps the epoch of lowest validation
minADE_1 (never worse than as trained), it learns a ranking the joint fit did not, and
``causaltraj sweep --rescore-from`` applies it to a finished host run's weights."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from torch import nn

from causaltraj.baselines import GRUPredictor
from causaltraj.data.synthetic import SyntheticDataModule
from causaltraj.eval.sweep import main as sweep
from causaltraj.metrics.functional import ade_per_mode
from causaltraj.tasks import refit_mode_scores
from causaltraj.tasks.mode_score_refit import mode_score_heads, validation_min_ade_1
from tests.quick_fit import quick_fit_args

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "synthetic"
TINY = quick_fit_args(48, 16, 16, train_batches=2, val_batches=1, epochs=2, progress_bar=None)


def _data() -> SyntheticDataModule:
    dm = SyntheticDataModule(num_train=128, num_val=64, num_test=16, batch_size=32, seed=0)
    dm.setup("fit")
    return dm


def _trained_gru(dm: SyntheticDataModule, steps: int = 300) -> GRUPredictor:
    """A small GRU whose modes are fitted (winner-takes-all ADE) and whose score head never was:
    its modes lie metres apart, so which one it ranks first matters, and it ranks them at random."""
    torch.manual_seed(0)
    model = GRUPredictor(num_modes=4, hidden_dim=32)
    opt = torch.optim.Adam(model.parameters(), 3e-3)
    batches = list(dm.train_dataloader())
    for i in range(steps):
        b = batches[i % len(batches)]
        pred = model(b)
        ade = ade_per_mode(pred.trajectories, b.future, b.future_mask)
        loss = ade.min(-1).values.mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return model


def _independent_min_ade_1(model: nn.Module, batches) -> float:
    """minADE_1 by hand: per sample the top mode's mean step error over the valid future steps."""
    errors = []
    with torch.no_grad():
        for b in batches:
            pred = model(b)
            top = pred.mode_logits.argmax(-1)
            traj = pred.trajectories[torch.arange(len(top)), top]  # B × T × 2
            step = (traj - b.future).norm(dim=-1)
            mask = b.future_mask.float()
            keep = mask.sum(-1) > 0
            errors.append(((step * mask).sum(-1) / mask.sum(-1).clamp(min=1))[keep])
    return float(torch.cat(errors).mean())


def test_the_refit_learns_the_ranking_and_changes_nothing_else():
    dm = _data()
    model = _trained_gru(dm)
    # one frozen weight in the trunk and one in the head: the refit must leave both flags as they are
    model.target_gru.weight_hh_l0.requires_grad_(False)
    model.mode_score[0].bias.requires_grad_(False)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    val = list(dm.val_dataloader())
    untrained_score = _independent_min_ade_1(model.eval(), val)
    with torch.no_grad():
        trajectories = model(val[0]).trajectories.clone()
    flags = {n: p.requires_grad for n, p in model.named_parameters()}

    done = refit_mode_scores(model, dm.train_dataloader, dm.val_dataloader, epochs=6, lr=1e-2)

    assert done.scores[0] == pytest.approx(untrained_score, rel=1e-5)
    assert done.epoch > 0 and done.scores[done.epoch] < untrained_score  # the ranking is learnt again
    assert done.scores[done.epoch] == min(done.scores)  # the kept epoch is the lowest point
    assert _independent_min_ade_1(model, val) == pytest.approx(done.scores[done.epoch], rel=1e-5)
    changed = {k for k, v in model.state_dict().items() if not torch.equal(v, before[k])}
    assert changed and all(k.startswith("mode_score.") for k in changed)
    with torch.no_grad():
        assert torch.equal(model(val[0]).trajectories, trajectories)
    assert {n: p.requires_grad for n, p in model.named_parameters()} == flags and not model.training


def test_on_a_tie_the_head_as_trained_is_kept():
    dm = _data()
    model = _trained_gru(dm)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    # a zero learning rate: every epoch validates as the trained head does, so epoch 0 is kept
    done = refit_mode_scores(model, dm.train_dataloader, dm.val_dataloader, epochs=2, lr=0.0)
    assert done.epoch == 0 and len(done.scores) == 3 and len(set(done.scores)) == 1
    assert all(torch.equal(v, before[k]) for k, v in model.state_dict().items())


def test_what_names_no_head_or_holds_no_future_is_refused():
    with pytest.raises(ValueError, match="names no mode-score modules"):
        mode_score_heads(nn.Linear(2, 2))
    model = GRUPredictor(num_modes=3, hidden_dim=16)
    assert mode_score_heads(model) == ["mode_score"]
    with pytest.raises(ValueError, match="epochs >= 1"):
        refit_mode_scores(model, list, list, epochs=0)
    with pytest.raises(ValueError, match="no sample with a future"):
        validation_min_ade_1(model, [])


def test_the_native_model_and_the_wrapper_name_their_score_heads():
    from causaltraj.models import CausalTraj

    model = CausalTraj(num_modes=4, dim=16, map_features=None, bev_channels=None, variant="D", n_strata=1)
    assert mode_score_heads(model) == ["host.decoder.score", "host.decoder.trajectory_embed"]


def _sweep(out: Path, config: str, *extra: str) -> int:
    return sweep(["--configs", str(CONFIGS / config), "--seeds", "0", "--out", str(out), *extra, "--", *TINY])


def test_sweep_rescore_from_refits_the_host_weights_and_keeps_its_trajectories(tmp_path, capsys):
    out = tmp_path / "sweep"
    with pytest.raises(SystemExit):  # no finished host run yet
        _sweep(out, "gru_rescored.yaml", "--rescore-from", "gru")
    assert "--rescore-from: no finished host run" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # a refit config is not trained: refused before any run
        _sweep(tmp_path / "trained", "gru_rescored.yaml")
    assert "run it with --rescore-from HOST" in capsys.readouterr().err
    assert _sweep(out, "gru.yaml") == 0
    assert _sweep(out, "gru_rescored.yaml", "--rescore-from", "gru") == 0
    host = json.loads((out / "gru" / "all" / "seed0" / "result.json").read_text())
    got = json.loads((out / "gru_rescored" / "all" / "seed0" / "result.json").read_text())
    assert got["weights_from"] == host["folder"] and got["epochs"] == host["epochs"]
    assert len(got["rescore_scores"]) == 6 and got["rescore_scores"][got["rescore_epoch"]] == min(got["rescore_scores"])
    # the trajectories are the host's: every best-of-K figure is unchanged
    assert got["metrics"]["minADE_5"] == pytest.approx(host["metrics"]["minADE_5"], rel=1e-6)
    assert got["metrics"]["minFDE_5"] == pytest.approx(host["metrics"]["minFDE_5"], rel=1e-6)
    # the stored model is the host's but for the head, which is the kept epoch's (the host's at 0)
    ckpt = out / "gru_rescored" / "all" / "seed0" / "checkpoints" / "rescored.ckpt"
    refit = torch.load(ckpt, weights_only=True)["state_dict"]
    trained = torch.load(host["best_checkpoint"], weights_only=True)["state_dict"]
    model_keys = [k for k in trained if k.startswith("model.")]
    differ = {k for k in model_keys if not torch.equal(refit[k], trained[k])}
    assert all(k.startswith("model.mode_score.") for k in differ)
    assert bool(differ) == (got["rescore_epoch"] > 0)
    with pytest.raises(SystemExit):
        _sweep(out, "gru_rescored.yaml", "--rescore-from", "gru", "--tde-from", "gru")
    assert "one post-hoc step per call" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # a config that asks for no refit
        _sweep(out, "gru_causal.yaml", "--rescore-from", "gru")
    assert "needs a config with mode_score_refit_epochs > 0" in capsys.readouterr().err


def test_fit_refuses_a_refit_config(tmp_path, monkeypatch):
    from causaltraj.cli import main

    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match="refits the mode scores of a trained model"):
        main(["fit", "--config", str(CONFIGS / "gru_rescored.yaml"), *TINY])


def test_a_record_keeps_the_refit_curve_and_refuses_a_damaged_one():
    from causaltraj.experiment import RunRecord

    record = RunRecord("gru_rescored", "gru_rescored.yaml", 0, rescore_epoch=2, rescore_scores=[0.5, 0.4, 0.3])
    again = RunRecord.from_json(record.to_json())
    assert again.rescore_epoch == 2 and again.rescore_scores == [0.5, 0.4, 0.3]
    with pytest.raises(ValueError, match="rescore_scores"):
        RunRecord.from_dict({**record.to_dict(), "rescore_scores": {"0": 0.5}})


def test_the_readme_refit_lines_run_as_written():
    import re

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    block = next(b for b in re.findall(r"```python\n(.*?)```", readme, flags=re.S) if "refit_mode_scores(" in b)
    datamodule = _data()
    scope = {"model": _trained_gru(datamodule, steps=30), "datamodule": datamodule}
    exec(block.replace("epochs=20", "epochs=1"), scope)  # one epoch: the lines, not the budget
    assert scope["done"].epoch in (0, 1) and len(scope["done"].scores) == 2


def test_the_refit_applies_the_transforms_and_a_new_order_each_epoch():
    dm = _data()
    model = _trained_gru(dm, steps=30)
    loader = dm.train_dataloader()
    calls: list[bool] = []

    def transform(batch, training: bool):
        calls.append(training)
        return dm.transformed(batch, training)

    refit_mode_scores(model, lambda: loader, dm.val_dataloader, epochs=3, transform=transform)
    assert loader.sampler.epoch == 3  # set by the refit, one epoch number per pass
    per_pass_train, per_pass_val = len(loader), len(dm.val_dataloader())
    assert calls.count(True) == 3 * per_pass_train and calls.count(False) == 4 * per_pass_val
