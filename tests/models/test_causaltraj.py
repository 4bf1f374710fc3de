"""The native CausalTraj model: component shapes, the causal identities, two-step training, overfitting."""

import pytest
import torch

from causaltraj.data.batch import collate_samples
from causaltraj.models import (
    BEVEncoder,
    CausalDecoder,
    CausalTraj,
    CausalTrajHost,
    CrossModalProgressiveFusion,
    DualScaleFusion,
    SpatialEncoder,
    TargetedMultiViewAttention,
    TemporalEncoder,
)
from causaltraj.tasks import TrajectoryLoss


def small(**kw):
    torch.manual_seed(0)
    return CausalTraj(dim=32, n_strata=kw.pop("n_strata", 2), **kw)


def test_component_shapes(synthetic_batch):
    b = synthetic_batch
    s = SpatialEncoder(8, 32)(b.map_polylines, b.map_polylines_mask)
    assert s.shape == (*b.map_mask.shape, 32) and s[~b.map_mask].abs().sum() == 0
    x, t = TemporalEncoder(6, 32)(
        b.target_history, b.target_history_mask, b.neighbour_history, b.neighbour_history_mask, b.neighbour_type
    )
    assert x.shape == (16, 32) and t.shape == (*b.neighbour_mask.shape, 32)
    bev = BEVEncoder(3, 32, grid=4)(b.bev)
    assert bev.shape == (16, 16, 32)
    x_attn = TargetedMultiViewAttention(32)(x, s, b.map_mask, bev, t, b.neighbour_mask)
    assert x_attn.shape == (16, 32)
    memory = torch.cat([s, t], 1)
    q, ends = CrossModalProgressiveFusion(32, 6, stages=3)(x_attn, memory, torch.cat([b.map_mask, b.neighbour_mask], 1))
    assert q.shape == (16, 6, 32) and ends.shape == (16, 3, 6, 2)
    assert DualScaleFusion(32)(x_attn, t, b.neighbour_mask).shape == (16, 32)
    traj, scales, logits, lat, lon = CausalDecoder(32, 12)(q)
    assert traj.shape == (16, 6, 12, 2) and scales.min() > 0 and logits.shape == (16, 6) and lat.shape == (16, 3)


def test_variant_d_is_exactly_the_plain_host_path(synthetic_batch):
    model = small(variant="D").eval()
    assert model.backdoor is None and model.counterfactual is None and model.host.dual_scale is None
    with torch.no_grad():
        a = model(synthetic_batch)
        b = model.host.decode(model.host.fuse(model.host.encode(synthetic_batch)), synthetic_batch)
    assert torch.equal(a.trajectories, b.trajectories)


def with_history(batch, new_history):
    """``batch`` with another target history and the BEV's agent layer drawn again for it, as the
    dataset would have drawn it (neighbours unchanged)."""
    from causaltraj.data.bev import agent_layer

    xy = torch.cat([new_history[:, None, :, :2], batch.neighbour_history[..., :2]], 1)
    mask = torch.cat(
        [batch.target_history_mask[:, None], batch.neighbour_history_mask & batch.neighbour_mask.unsqueeze(-1)], 1
    )
    bev = batch.bev.clone()
    bev[:, 0] = agent_layer(xy, mask, bev.shape[-1], 2.0)
    return batch.replace(target_history=new_history, bev=bev)


def test_redrawing_the_factual_history_reproduces_the_datasets_raster(synthetic_batch):
    redrawn = with_history(synthetic_batch, synthetic_batch.target_history)
    assert torch.equal(redrawn.bev, synthetic_batch.bev)


@pytest.mark.parametrize("counterfactual", ["zero_history", "zeros"])
def test_the_counterfactual_branch_does_not_see_the_factual_history(synthetic_batch, counterfactual):
    # change the history *and* the BEV's target layer with it: the counterfactual branch's output must
    # not move (the factual one must); with the factual raster kept (the first version's leak) it moves
    other = with_history(synthetic_batch, synthetic_batch.target_history.flip(1) * 2)
    assert not torch.equal(other.bev, synthetic_batch.bev)

    def branches(model):
        model.eval()
        tokens = model.host.encode(synthetic_batch)
        noise = torch.randn(2, *tokens.map.shape, generator=torch.Generator().manual_seed(1))
        with torch.no_grad():
            (f1, c1, _), (f2, c2, _) = (model.contexts(b, noise) for b in (synthetic_batch, other))
            out = [model.host.decode(c, synthetic_batch).trajectories for c in (c1, c2)]
        return f1, f2, out

    f1, f2, (y1, y2) = branches(small(counterfactual=counterfactual))
    assert torch.allclose(y1, y2, atol=1e-5) and not torch.allclose(f1, f2, atol=1e-3)
    _, _, (y1, y2) = branches(small(counterfactual=counterfactual, bev_counterfactual="none"))
    assert not torch.allclose(y1, y2, atol=1e-3)
    _, _, (y1, y2) = branches(small(counterfactual=counterfactual, bev_counterfactual="mask"))
    assert torch.allclose(y1, y2, atol=1e-5)


def test_step_two_freezes_the_backdoor_with_the_spatial_encoder_and_trains_everything_else(synthetic_batch):
    step1 = small(stage="backdoor").train()
    pred = step1(synthetic_batch)
    assert {"backdoor", "intention"} <= set(pred.auxiliary_losses)
    step2 = small(stage="causal")
    step2.load_state_dict(step1.state_dict())
    frozen = {
        **{f"backdoor.{k}": v.clone() for k, v in step2.backdoor.state_dict().items()},
        **{f"spatial.{k}": v.clone() for k, v in step2.host.spatial.state_dict().items()},
    }
    step2.train()
    opt = torch.optim.AdamW([p for p in step2.parameters() if p.requires_grad], lr=0.1)
    loss_fn = TrajectoryLoss()
    pred = step2(synthetic_batch)
    assert "backdoor" not in pred.auxiliary_losses
    loss_fn(pred, synthetic_batch)["loss"].backward()
    opt.step()
    after = {
        **{f"backdoor.{k}": v for k, v in step2.backdoor.state_dict().items()},
        **{f"spatial.{k}": v for k, v in step2.host.spatial.state_dict().items()},
    }
    # the denoiser, its running token statistics and the encoder whose tokens it was trained on stay
    # as step 1 left them: the frozen denoiser keeps seeing the token distribution it learned
    assert all(torch.equal(frozen[k], after[k]) for k in frozen)
    assert not any(p.requires_grad for p in [*step2.backdoor.parameters(), *step2.host.spatial.parameters()])
    # the mode scores' last bias is added to every mode's logit alike, and the softmax ignores a shift
    # common to all modes: its gradient is zero in exact arithmetic (a rounding residue on some CPUs)
    shift = dict(step2.named_parameters())["host.decoder.score.2.bias"]
    assert shift.grad is not None and shift.grad.abs().max() < 1e-5
    no_grad = [
        n
        for n, p in step2.named_parameters()
        if p.requires_grad and p is not shift and (p.grad is None or p.grad.abs().sum() == 0)
    ]
    assert no_grad == []


def test_missing_modalities_are_clear_errors(synthetic_batch):
    with pytest.raises(ValueError, match="no BEV raster"):
        small()(synthetic_batch.replace(bev=None))
    with pytest.raises(ValueError, match="map_features: null"):
        small()(synthetic_batch.replace(map_polylines=None, map_polylines_mask=None, map_mask=None))
    out = small(map_features=None, bev_channels=None)(synthetic_batch.replace(bev=None, map_polylines=None))
    assert torch.isfinite(out.trajectories).all()


def test_full_model_overfits_a_small_batch(synthetic_dataset):
    batch = collate_samples([synthetic_dataset[i] for i in range(8)], require_future=True)
    model = small().train()
    loss_fn = TrajectoryLoss()
    opt = torch.optim.Adam([*model.parameters(), *loss_fn.parameters()], lr=3e-3)
    first = None
    for _ in range(150):
        out = loss_fn(model(batch), batch)
        first = first if first is not None else out["l0"].item()
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
    assert out["l0"].item() < 0.25 * first


def test_mode_scores_tell_apart_modes_whose_tokens_are_alike():
    # the failure this guards against: composite tokens nearly equal across modes, trajectories
    # metres apart (the decoder amplifies), and a score that reads only the token ranks at random
    torch.manual_seed(0)
    context = torch.randn(3, 1, 16).expand(3, 4, 16)  # the same token for every mode
    hidden = torch.randn(3, 4, 12, 16, requires_grad=True)  # different decoder states
    token_only = CausalDecoder(16, 12, score_trajectories=False)
    with_paths = CausalDecoder(16, 12, score_trajectories=True)
    with_paths.load_state_dict(
        {
            **token_only.state_dict(),
            **{k: v for k, v in with_paths.state_dict().items() if k.startswith("trajectory_embed")},
        }
    )
    _, _, same, _, _ = token_only.readout(hidden, context)
    traj, _, logits, _, _ = with_paths.readout(hidden, context)
    assert torch.allclose(same, same[:, :1].expand_as(same))  # token only: one score for every mode
    assert (logits.std(1) > 1e-3).all()  # the trajectories separate them
    # the trajectory enters detached: the score's gradient does not reach the decoder states
    (grad,) = torch.autograd.grad(logits.sum(), hidden, allow_unused=True)
    assert grad is None or grad.abs().max() == 0
    assert traj.requires_grad


def test_a_single_mode_host_has_no_trajectory_scorer():
    # one mode needs no score: the module is not built, so such a host's weights and their
    # initial values are those of the first version (the causal testbed's native runs pair with it)
    one, many = CausalTrajHost(num_modes=1), CausalTrajHost(num_modes=6)
    assert one.decoder.trajectory_embed is None and many.decoder.trajectory_embed is not None
    assert not any("trajectory_embed" in k for k in one.state_dict())


def test_weights_saved_before_trajectory_scores_load_as_the_model_they_were():
    torch.manual_seed(0)
    old = CausalTrajHost(num_modes=6, score_trajectories=False, map_features=None, bev_channels=None).eval()
    new = CausalTrajHost(num_modes=6, map_features=None, bev_channels=None)
    new.load_state_dict(old.state_dict())  # strict: no missing key
    assert new.decoder.trajectory_embed is None
    context = torch.randn(2, 6, 64)
    assert torch.equal(new.eval().decode(context, None).mode_logits, old.decode(context, None).mode_logits)


@pytest.mark.parametrize("shapes", [True, False])
def test_the_mode_scores_gradient_reaches_the_tokens_only_when_asked(shapes):
    decoder = CausalDecoder(16, 12, score_shapes_tokens=shapes)
    context = torch.randn(2, 3, 16, requires_grad=True)
    hidden = decoder.hidden(context).detach()  # the trajectory path is cut here, the score's is not
    _, _, logits, _, _ = decoder.readout(hidden, context)
    (grad,) = torch.autograd.grad(logits.sum(), context, allow_unused=True)
    reached = grad is not None and grad.abs().max() > 0
    assert reached == shapes


def test_a_partial_state_dict_without_the_decoder_keeps_the_trajectory_scorer():
    host = CausalTrajHost(num_modes=6, map_features=None, bev_channels=None)
    partial = {k: v for k, v in host.state_dict().items() if k.startswith("temporal.")}
    host.load_state_dict(partial, strict=False)  # e.g. warm-starting the encoder only
    assert host.decoder.trajectory_embed is not None


def test_the_context_norm_makes_the_decoder_blind_to_the_tokens_scale():
    # with the norm (default weights: the identity affine) a token and 10× that token decode alike;
    # without it they do not
    torch.manual_seed(0)
    context = torch.randn(2, 3, 16)
    for norm in ("layer", "none"):
        decoder = CausalDecoder(16, 12, context_norm=norm)
        small, large = (decoder(c)[0] for c in (context, 10 * context))
        assert torch.allclose(small, large, atol=1e-4) == (norm == "layer")
    default = CausalTrajHost(num_modes=6, map_features=None, bev_channels=None)
    assert default.decoder.context_norm is None  # off unless asked: earlier weights and runs unchanged


def test_a_tde_model_trains_after_a_two_pass_call(synthetic_batch):
    # TDE trains factual-only; its calibration (and the sensitivity check) fuse both passes just
    # before, which once left the intention loss slicing the endpoints of a one-pass step in half
    model = small(combine="tde", n_strata=1, map_features=None, bev_channels=None)
    batch = synthetic_batch.replace(map_polylines=None, map_polylines_mask=None, map_mask=None, bev=None)
    model.tde_alpha = 0.5
    model.eval()
    with torch.no_grad():
        model(batch)  # two passes at α ≠ 0
    model.tde_alpha = 0.0
    pred = model.train()(batch)
    assert torch.isfinite(pred.auxiliary_losses["intention"])


def test_mode_embeddings_separate_modes_whose_tokens_are_equal():
    torch.manual_seed(0)
    context = torch.randn(2, 1, 16).expand(2, 4, 16)  # one token for all four modes
    plain, embedded = CausalDecoder(16, 12), CausalDecoder(16, 12, mode_embeddings=4)
    same = plain(context)[0]
    assert torch.allclose(same, same[:, :1].expand_as(same))
    apart = embedded(context)[0]
    assert (apart[:, :, -1].std(1) > 1e-3).all()  # the endpoints differ by mode
    default = CausalTrajHost(num_modes=6, map_features=None, bev_channels=None)
    assert default.decoder.mode_embedding is None
    assert CausalTrajHost(num_modes=6, mode_embeddings=True).decoder.mode_embedding.shape == (6, 64)


def test_dropout_acts_in_training_only_and_leaves_the_weights_as_they_are(synthetic_batch):
    plain, dropped = small(variant="D"), small(variant="D", dropout=0.3)
    # no parameter and no initialisation draw of its own: the same weights, and checkpoints load either way
    assert list(plain.state_dict()) == list(dropped.state_dict())
    assert all(torch.equal(a, b) for a, b in zip(plain.state_dict().values(), dropped.state_dict().values()))
    # every attention block (3 views, 2 stages × 2, 1 graph layer) and the composite tokens
    rates = [m.p for m in dropped.modules() if isinstance(m, torch.nn.Dropout)]
    assert rates == [0.3] * 9 and not [m for m in plain.modules() if isinstance(m, torch.nn.Dropout)]
    plain.eval(), dropped.eval()
    with torch.no_grad():
        assert torch.equal(plain(synthetic_batch).trajectories, dropped(synthetic_batch).trajectories)
    plain.train(), dropped.train()
    with torch.no_grad():
        torch.manual_seed(1)
        first = dropped(synthetic_batch).trajectories
        second = dropped(synthetic_batch).trajectories
        assert not torch.allclose(first, second)
        rng = torch.get_rng_state()
        again = plain(synthetic_batch).trajectories
        assert torch.equal(rng, torch.get_rng_state())  # p = 0 draws no mask
        assert torch.equal(again, plain(synthetic_batch).trajectories)
    with pytest.raises(ValueError, match=r"dropout must be in \[0, 1\), got 1.0"):
        small(dropout=1.0)


def test_a_residual_composition_adds_the_mode_tokens_and_nothing_else(synthetic_batch):
    plain, residual = small(variant="D"), small(variant="D", composite_residual=True)
    # no parameter of its own: the same weights (one checkpoint serves both) ...
    assert all(torch.equal(a, b) for a, b in zip(plain.state_dict().values(), residual.state_dict().values()))
    # ... and its composite tokens are the plain ones plus the progressive fusion's mode tokens Q
    plain.eval(), residual.eval()
    seen = []
    plain.host.progressive.register_forward_hook(lambda _m, _i, out: seen.append(out[0]))
    with torch.no_grad():
        tokens = plain.host.encode(synthetic_batch)
        composite = plain.host.fuse(tokens)
        assert torch.allclose(residual.host.fuse(tokens), composite + seen[0], atol=1e-6)
        assert not torch.allclose(residual(synthetic_batch).trajectories, plain(synthetic_batch).trajectories)
