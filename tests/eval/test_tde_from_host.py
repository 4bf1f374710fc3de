"""A TDE wrapper evaluated on its host's weights (``causaltraj sweep --tde-from``), and the premise
that makes it exact: a TDE-wrapped config trains bit for bit as its host."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
import torch

from causaltraj.cli import main
from causaltraj.eval.sweep import main as sweep
from causaltraj.experiment.tde_from_host import host_state_for_wrapper
from tests.quick_fit import quick_fit_args

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "synthetic"
TINY = quick_fit_args(48, 16, 16, train_batches=2, val_batches=1, epochs=2, progress_bar=None)


def test_a_tde_wrapped_config_trains_exactly_as_its_host(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for name in ("gru", "gru_causal"):
        assert main(["fit", "--config", str(CONFIGS / f"{name}.yaml"), *TINY, "--run_name", name]) == 0
    host, wrapped = (
        torch.load(next((tmp_path / "runs").rglob(f"{n}/checkpoints/last.ckpt")), weights_only=True)["state_dict"]
        for n in ("gru", "gru_causal")
    )
    moved = host_state_for_wrapper(host, "gru")
    model_keys = [k for k in moved if k.startswith("model.")]
    assert model_keys and all(torch.equal(moved[k], wrapped[k]) for k in model_keys)


def _sweep(out: Path, config: str, *extra: str, seeds: tuple[str, ...] = ("0",)) -> int:
    return sweep(["--configs", str(CONFIGS / config), "--seeds", *seeds, "--out", str(out), *extra, "--", *TINY])


def test_sweep_tde_from_reuses_the_host_weights(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert _sweep(out, "gru.yaml", seeds=("0", "1")) == 0
    assert _sweep(out, "gru_causal.yaml", "--tde-from", "gru", seeds=("0", "1")) == 0
    host = json.loads((out / "gru" / "all" / "seed0" / "result.json").read_text())
    got = json.loads((out / "gru_causal" / "all" / "seed0" / "result.json").read_text())
    assert got["weights_from"] == host["folder"] and got["epochs"] == host["epochs"]
    assert got["tde_alpha"] is not None and got["val_monitor"] and got["val_score"] is not None
    # the calibration's whole curve is recorded, and the chosen α is its lowest point (ties: smaller α)
    scores = {float(a): v for a, v in got["tde_scores"].items()}
    assert sorted(scores) == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert got["tde_alpha"] == min(scores, key=lambda a: (scores[a], a))
    assert (out / "gru_causal" / "all" / "seed0" / "checkpoints" / "tde.ckpt").is_file()
    assert "| gru_causal − gru | minADE_5 | 2 |" in (out / "summary.md").read_text()  # paired as any X / X_causal
    # the evaluation is reused while its host holds the weights it evaluated: a host record made
    # again from the same checkpoint (resumed, tested again) is fine; other weights are refused
    host_record = out / "gru" / "all" / "seed0" / "result.json"
    best = Path(json.loads(host_record.read_text())["best_checkpoint"])
    assert got["weights_digest"] == hashlib.sha256(best.read_bytes()).hexdigest()
    host_record.unlink()
    assert _sweep(out, "gru.yaml") == 0
    assert json.loads(host_record.read_text())["best_checkpoint"] == str(best)
    assert _sweep(out, "gru_causal.yaml", "--tde-from", "gru") == 0
    ckpt = torch.load(best, weights_only=True)
    key = next(k for k in ckpt["state_dict"] if k.startswith("model."))
    ckpt["state_dict"][key] = ckpt["state_dict"][key] + 1.0
    torch.save(ckpt, best)
    with pytest.raises(SystemExit):
        _sweep(out, "gru_causal.yaml", "--tde-from", "gru")
    assert "holds other weights than" in capsys.readouterr().err
    # α fixed at 0: the wrapper is its host, so every test metric equals the host run's
    zero = tmp_path / "zero"
    assert _sweep(zero, "gru.yaml") == 0
    args = ["--configs", str(CONFIGS / "gru_causal.yaml"), "--seeds", "0", "--out", str(zero), "--tde-from", "gru"]
    assert sweep([*args, "--", *TINY, "--model.init_args.tde_alphas", "[0.0]"]) == 0
    at_zero = json.loads((zero / "gru_causal" / "all" / "seed0" / "result.json").read_text())
    host0 = json.loads((zero / "gru" / "all" / "seed0" / "result.json").read_text())
    assert at_zero["tde_alpha"] == 0.0 and at_zero["metrics"] == host0["metrics"]
    assert list(at_zero["tde_scores"]) == ["0"]


def test_tde_from_refuses_what_it_cannot_reuse(tmp_path):
    out = tmp_path / "sweep"
    with pytest.raises(SystemExit):  # no finished host run
        _sweep(out, "gru_causal.yaml", "--tde-from", "gru")
    assert _sweep(out, "gru.yaml") == 0
    with pytest.raises(ValueError, match="combine: tde"):  # the first version is not a TDE wrapper
        _sweep(out, "gru_causal_v1.yaml", "--tde-from", "gru")
    import shutil

    shutil.copytree(out / "gru", out / "cslstm")  # "cslstm" runs that hold a GRU's weights
    with pytest.raises(ValueError, match="does not fit the host"):
        _sweep(out, "cslstm_causal.yaml", "--tde-from", "cslstm")


def test_a_wrapped_checkpoint_is_not_taken_for_a_host():
    for part in ("model.counterfactual.running_history", "model.backdoor.denoiser.w"):
        with pytest.raises(ValueError, match="wrapped model with causal parts"):
            host_state_for_wrapper({"model.host.w": torch.zeros(1), part: torch.zeros(1)}, "x.ckpt")
    # a wrapper without causal parts (native variant D) is its host: its keys stay, its wrapper state goes
    d = {
        "model.host.w": torch.zeros(1),
        "model.reference_context": torch.zeros(3),
        "model.tde_alpha_value": torch.ones(()),
    }
    assert set(host_state_for_wrapper(d, "d.ckpt")) == {"model.host.w"}
    assert set(host_state_for_wrapper({"model.w": torch.zeros(1), "loss_fn.log_vars": torch.zeros(2)}, "x")) == {
        "model.host.w",
        "loss_fn.log_vars",
    }


def test_a_host_record_without_its_weights_says_how_to_train_it_again(tmp_path):
    from causaltraj.experiment import RunRecord
    from causaltraj.experiment.host_weights import evaluate_on_host_weights
    from causaltraj.experiment.tde_from_host import TDE_CALIBRATION

    host_folder = tmp_path / "gru" / "all" / "seed0"
    host = RunRecord("gru", str(CONFIGS / "gru.yaml"), 0, folder=str(host_folder))
    host.best_checkpoint = str(host_folder / "checkpoints" / "best.ckpt")  # restored: the file is not there
    with pytest.raises(ValueError, match=r"no tested checkpoint .*remove .*seed0/result\.json"):
        folder = tmp_path / "gru_causal" / "all" / "seed0"
        evaluate_on_host_weights(str(CONFIGS / "gru_causal.yaml"), 0, folder, [], [], host, TDE_CALIBRATION)
    assert not (tmp_path / "gru_causal").exists()  # nothing written for a run that cannot be made


def test_a_finished_evaluation_of_another_host_run_is_refused(tmp_path):
    from causaltraj.experiment.host_weights import check_same_weights
    from causaltraj.experiment.record import RunRecord

    folder = tmp_path / "gru_causal" / "all" / "seed0"
    folder.mkdir(parents=True)
    RunRecord("gru_causal", "gru_causal.yaml", 0, weights_from="/old/sweep/gru/all/seed0", weights_digest="ab").save(
        folder / "result.json"
    )
    same = RunRecord("gru", "gru.yaml", 0, folder="/new/place/gru/all/seed0")
    check_same_weights(folder, same, "ab")  # the same run, moved: reused
    check_same_weights(folder, same, None)  # its checkpoint not on this machine: not checked
    with pytest.raises(ValueError, match="holds other weights"):
        check_same_weights(folder, same, "cd")
    with pytest.raises(ValueError, match="evaluated the weights of /old/sweep/gru/all/seed0"):
        check_same_weights(folder, RunRecord("gru", "gru.yaml", 1, folder="/new/place/gru/all/seed1"), "ab")


def test_a_sweep_names_every_host_without_weights_before_it_evaluates_any(tmp_path, capsys):
    # a host record restored without its checkpoint cannot be evaluated: the sweep says so for
    # every such host before the first evaluation, instead of stopping at the first one mid-way
    out = tmp_path / "sweep"
    assert _sweep(out, "gru.yaml", seeds=("0", "1", "2")) == 0
    for seed in ("0", "2"):
        for ckpt in (out / "gru" / "all" / f"seed{seed}" / "checkpoints").glob("*.ckpt"):
            ckpt.unlink()
    with pytest.raises(SystemExit):
        _sweep(out, "gru_causal.yaml", "--tde-from", "gru", seeds=("0", "1", "2"))
    err = capsys.readouterr().err
    assert "2 host run(s) hold a record but not its tested checkpoint" in err
    assert "gru/all/seed0/result.json" in err and "gru/all/seed2/result.json" in err and "seed1" not in err
    assert not (out / "gru_causal").exists()  # nothing was evaluated, not even seed 1
    assert _sweep(out, "gru_causal.yaml", "--tde-from", "gru", seeds=("1",)) == 0  # the host with weights


def test_every_causal_part_leaves_state_that_marks_a_wrapped_checkpoint():
    # host_state_for_wrapper tells a causal wrapper from a bare one by these keys: each
    # counterfactual strategy, the backdoor and the learned combination must leave some
    from causaltraj import CausalWrapper
    from causaltraj.models.causaltraj_host import CausalTrajHost
    from causaltraj.plugins import DiffusionBackdoor
    from causaltraj.plugins.counterfactual import COUNTERFACTUALS

    def keys(**kw) -> set[str]:
        host = CausalTrajHost(num_modes=2, dim=16, bev_channels=None)
        return {f"model.{k}" for k in CausalWrapper(host, **kw).state_dict()}

    for strategy in COUNTERFACTUALS:
        with pytest.raises(ValueError, match="causal parts"):
            host_state_for_wrapper(dict.fromkeys(keys(counterfactual=strategy), torch.zeros(1)), strategy)
    for kw in ({"backdoor": DiffusionBackdoor(16, sample_steps=2), "counterfactual": None}, {"combine": "learned"}):
        with pytest.raises(ValueError, match="causal parts"):
            host_state_for_wrapper(dict.fromkeys(keys(**kw), torch.zeros(1)), str(kw))
    bare = keys(counterfactual=None)
    assert set(host_state_for_wrapper(dict.fromkeys(bare, torch.zeros(1)), "bare")) == {
        k for k in bare if k.startswith("model.host.")
    }


def test_native_d_weights_load_into_its_tde_twin_which_at_alpha_zero_is_native_d(synthetic_batch):
    # native D is a CausalWrapper without causal parts; its plug-in twin (variant C's host, which is
    # D's, with the zero counterfactual and combine: tde) takes D's checkpoint as a host's
    from causaltraj.models import CausalTraj

    kw = {"num_modes": 3, "dim": 16, "map_features": None, "bev_channels": None, "output_scale": 1.0}
    d = CausalTraj(variant="D", **kw).eval()
    twin = CausalTraj(variant="C", counterfactual="zeros", combine="tde", **kw).eval()
    for p in d.parameters():  # trained-looking weights, not the twin's initialisation
        torch.nn.init.normal_(p, std=0.2)
    task_state = {f"model.{k}": v for k, v in d.state_dict().items()}
    moved = host_state_for_wrapper(task_state, "d.ckpt")
    missing, unexpected = twin.load_state_dict({k[len("model.") :]: v for k, v in moved.items()}, strict=False)
    assert not unexpected
    assert set(missing) <= {"reference_context", "tde_alpha_value", "counterfactual.running_history"}
    assert twin.tde_alpha == 0.0
    with torch.no_grad():
        a, b = d(synthetic_batch), twin(synthetic_batch)
    assert torch.equal(a.trajectories, b.trajectories) and torch.equal(a.mode_logits, b.mode_logits)
    assert torch.equal(a.scales, b.scales)
