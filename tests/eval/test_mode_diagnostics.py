"""``causaltraj eval modes``: its per-sample figures against a direct loop, and the command end to end."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from causaltraj.cli import main
from causaltraj.eval.mode_diagnostics import COLUMNS, mode_statistics


def _direct(traj: np.ndarray, probs: np.ndarray, fut: np.ndarray, mask: np.ndarray) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {c: [] for c in COLUMNS}
    for i in range(traj.shape[0]):
        valid = np.flatnonzero(mask[i])
        if valid.size == 0:
            continue
        ade = [float(np.mean([np.hypot(*(traj[i, k, t] - fut[i, t])) for t in valid])) for k in range(traj.shape[1])]
        top, best = int(np.argmax(probs[i])), int(np.argmin(ade))
        end = traj[i, :, valid[-1]]
        out["minADE_1"].append(ade[top])
        out["minADE_K"].append(ade[best])
        out["top = best"].append(float(top == best))
        out["rank of top"].append(float(sum(a < ade[top] for a in ade)))
        out["p(best)"].append(float(probs[i, best]))
        out["entropy"].append(float(-sum(p * math.log(p) for p in probs[i]) / math.log(traj.shape[1])))
        out["mode spread"].append(float(np.mean(np.linalg.norm(end - end.mean(0), axis=-1))))
        out["mean-mode ADE"].append(float(np.mean(ade)))
    return out


def test_mode_statistics_equal_a_direct_loop():
    g = torch.Generator().manual_seed(3)
    b, k, t = 9, 5, 7
    traj = torch.randn(b, k, t, 2, generator=g) * 3
    probs = torch.softmax(torch.randn(b, k, generator=g), -1)
    fut = torch.randn(b, t, 2, generator=g) * 3
    mask = torch.rand(b, t, generator=g) > 0.3
    mask[2] = False  # no valid step: dropped
    mask[4, 5:] = False  # the last valid step is not the horizon's
    got = mode_statistics(traj, probs, fut, mask)
    want = _direct(traj.numpy(), probs.numpy(), fut.numpy(), mask.numpy())
    for c in COLUMNS:
        assert got[c].tolist() == pytest.approx(want[c], rel=1e-5, abs=1e-6), c
    assert got["minADE_1"].shape == (b - 1,)


def test_collapsed_modes_have_no_spread_and_a_certain_model_no_entropy():
    traj = torch.ones(2, 4, 3, 2)
    probs = torch.tensor([[1.0, 0, 0, 0], [0.25, 0.25, 0.25, 0.25]])
    stats = mode_statistics(traj, probs, torch.zeros(2, 3, 2), torch.ones(2, 3, dtype=torch.bool))
    assert stats["mode spread"].tolist() == [0.0, 0.0]
    assert stats["entropy"].tolist() == pytest.approx([0.0, 1.0], abs=1e-6)


def test_eval_modes_runs_on_a_trained_checkpoint(tmp_path, monkeypatch):

    from tests.quick_fit import quick_checkpoint, quick_fit_args

    monkeypatch.chdir(tmp_path)
    quick = quick_fit_args(64, 32, 32, val_batches=1)
    config, ckpt = quick_checkpoint(tmp_path, "gru.yaml", quick)
    out = tmp_path / "modes"
    args = ["eval", "modes", "--config", config, "--ckpt", str(ckpt), "--out", str(out), "--", *quick[:6]]
    assert main(args) == 0
    text = (out / "modes.md").read_text()
    assert "| gru | 6 | 32 |" in text  # the config's 6 modes, every val sample
    with pytest.raises(SystemExit):
        main(["eval", "modes", "--config", config, "--ckpt", str(tmp_path / "missing.ckpt")])


def test_token_spread_is_the_modes_spread_over_the_scenes_spread(synthetic_dataset):
    from causaltraj.data.batch import collate_samples
    from causaltraj.eval.mode_diagnostics import mode_diagnostics
    from causaltraj.models import CausalTraj

    torch.manual_seed(0)
    model = CausalTraj(num_modes=4, dim=16, variant="D").eval()
    batches = [collate_samples([synthetic_dataset[i] for i in range(s, s + 8)], require_future=True) for s in (0, 8)]
    got = mode_diagnostics(model, batches)["token spread"]
    with torch.no_grad():
        tokens = torch.cat([model.host.fuse(model.host.encode(b)) for b in batches]).double().numpy()  # 16 × 4 × 16
    across_modes = tokens.std(1, ddof=1).mean(-1).mean()
    across_scenes = tokens.mean(1).std(0, ddof=1).mean()
    assert got == pytest.approx(across_modes / across_scenes, rel=1e-6)
    from causaltraj.baselines import GRUPredictor

    assert "token spread" not in mode_diagnostics(GRUPredictor(num_modes=4, hidden_dim=8).eval(), batches)
