"""``causaltraj eval gradients``: per-group gradient norms against ``backward()``, and the command end to end."""

from __future__ import annotations

import pytest
import torch

from causaltraj.cli import main
from causaltraj.eval.gradient_flow import gradient_flow, module_groups, summary_line
from causaltraj.tasks.losses import TrajectoryLoss


def _batches(synthetic_dataset, n=2):
    from causaltraj.data.batch import collate_samples

    return [
        collate_samples([synthetic_dataset[i] for i in range(s, s + 8)], require_future=True)
        for s in range(0, 8 * n, 8)
    ]


def test_groups_drop_the_wrapper_prefix_and_cut_at_depth():
    from causaltraj.models import CausalTraj

    model = CausalTraj(num_modes=4, dim=16, variant="D")
    groups = module_groups(model, depth=2)
    assert "decoder.score" in groups and "progressive.scene" in groups
    assert all(not g.startswith("host.") for g in groups)
    assert sum(len(v) for v in groups.values()) == sum(1 for p in model.parameters() if p.requires_grad)
    assert set(module_groups(model, depth=1)) >= {"decoder", "progressive", "temporal"}
    with pytest.raises(ValueError, match="depth"):
        module_groups(model, depth=0)


def test_norms_and_cosine_equal_backward_of_each_part(synthetic_dataset):
    from causaltraj.baselines import GRUPredictor

    torch.manual_seed(0)
    model = GRUPredictor(num_modes=4, hidden_dim=8)
    loss_fn = TrajectoryLoss()
    batches = _batches(synthetic_dataset)
    flow = gradient_flow(model, loss_fn, batches, depth=1)
    groups = module_groups(model, depth=1)

    # independent: backward() of one part at a time, reading .grad, per batch, then the mean
    def grad_of(part: str, batch) -> dict[str, torch.Tensor]:
        model.zero_grad()
        loss_fn.contributions(model(batch), batch)[part].backward()
        return {
            g: torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1) for _, p in members])
            for g, members in groups.items()
        }

    l0 = [grad_of("l0", b) for b in batches]
    ce = [grad_of("mode_ce", b) for b in batches]
    # the regression reaches the decoder; both parts reach the shared encoder (their cosine is defined)
    want = sum(float(x["decoder_gru"].norm()) for x in l0) / len(batches)
    assert flow["decoder_gru"]["|∇ l0|"] == pytest.approx(want, rel=1e-5)
    cos = [
        float(a["target_gru"] @ b["target_gru"] / (a["target_gru"].norm() * b["target_gru"].norm()))
        for a, b in zip(l0, ce)
    ]
    assert flow["target_gru"]["cos(l0, mode_ce)"] == pytest.approx(sum(cos) / len(cos), rel=1e-4, abs=1e-6)
    assert "cos(l0, mode_ce)" not in flow["decoder_gru"]  # the mode score never reaches the decoder
    line = summary_line(flow)
    shared = sorted(r["cos(l0, mode_ce)"] for r in flow.values() if "cos(l0, mode_ce)" in r)
    assert f"over the {len(shared)} groups" in line and f"negative in {sum(c < 0 for c in shared)} of" in line
    own = flow["mode_score"]["|∇ mode_ce|"]  # the GRU's score MLP, one group at depth 1
    assert line.endswith(f"added: {own:.3g}.")
    # the mode score head is read only by the mode cross-entropy: no l0 or laplace gradient there
    assert "|∇ l0|" not in flow["mode_score"] and flow["mode_score"]["|∇ mode_ce|"] > 0
    theta = float(torch.cat([p.detach().reshape(-1) for _, p in groups["decoder_gru"]]).norm())
    assert flow["decoder_gru"]["|θ|"] == pytest.approx(theta, rel=1e-6)
    assert flow["decoder_gru"]["|∇|/|θ|"] == pytest.approx(flow["decoder_gru"]["|∇ loss|"] / theta, rel=1e-6)


def test_eval_gradients_runs_on_a_trained_checkpoint(tmp_path, monkeypatch):
    from tests.quick_fit import quick_checkpoint, quick_fit_args

    monkeypatch.chdir(tmp_path)
    quick = quick_fit_args(64, 32, 32, val_batches=1)
    config, ckpt = quick_checkpoint(tmp_path, "causaltraj.yaml", quick)
    out = tmp_path / "grads"
    args = ["eval", "gradients", "--config", config, "--ckpt", str(ckpt), "--num-batches", "2", "--out", str(out)]
    assert main([*args, "--", *quick[:6]]) == 0
    text = (out / "gradients.md").read_text()
    assert "### causaltraj" in text and "| decoder.score |" in text and "|∇ mode_ce|" in text
    # the auxiliary losses are parts of their own: the backdoor's reaches only the denoiser
    assert "|∇ intention|" in text and "|∇ backdoor|" in text
    header = next(line for line in text.splitlines() if line.startswith("| group |"))
    assert header.index("|∇ loss|") < header.index("|∇ l0|") < header.index("cos(l0, mode_ce)")
    with pytest.raises(SystemExit):
        main([*args[:2], "--config", config, "--ckpt", str(tmp_path / "missing.ckpt")])
