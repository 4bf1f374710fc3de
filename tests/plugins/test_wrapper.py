"""CausalWrapper: observable properties of each mechanism and combine option (each test fails when
the property it names is broken)."""

import copy

import pytest
import torch

from causaltraj import CausalWrapper
from causaltraj.baselines import CSLSTM, GRUPredictor
from causaltraj.data.batch_interventions import remove_map
from causaltraj.plugins import DiffusionBackdoor
from causaltraj.plugins.sensitivity import input_sensitivity


def gru(d=32):
    torch.manual_seed(0)
    return GRUPredictor(num_modes=3, hidden_dim=d)


def fixed_noise(wrapper, batch, n, seed=5):
    tokens = wrapper.host.encode(batch)
    return torch.randn(n, *tokens.map.shape, generator=torch.Generator().manual_seed(seed))


def moved_by(model, batch, intervention):
    return input_sensitivity(model, batch, {"g": intervention})["g"]["all_modes"]


@pytest.mark.parametrize("train", [False, True])
@pytest.mark.parametrize("kwargs", [dict(counterfactual=None), dict()])  # no interventions; the default (tde, α = 0)
def test_without_interventions_the_wrapper_is_its_host_bit_for_bit(synthetic_batch, train, kwargs):
    host = gru()
    wrapper = CausalWrapper(copy.deepcopy(host), backdoor=None, n_strata=1, **kwargs)
    host.train(train)
    wrapper.train(train)
    torch.manual_seed(1)
    a = host(synthetic_batch)
    torch.manual_seed(1)
    b = wrapper(synthetic_batch)
    for name in ("trajectories", "scales", "mode_logits", "lateral_logits", "longitudinal_logits"):
        assert torch.equal(getattr(a, name), getattr(b, name)), name


def test_both_passes_share_the_strata(synthetic_batch):
    # a counterfactual that changes nothing must give Ỹ_c = Ỹ exactly: any difference would be a
    # different draw of strata between the passes
    wrapper = CausalWrapper(
        gru(), backdoor=DiffusionBackdoor(32, sample_steps=3), counterfactual="zeros", n_strata=3, combine="context"
    ).eval()
    wrapper.counterfactual.token = lambda target: target
    with torch.no_grad():
        factual, counterfactual, _ = wrapper.contexts(synthetic_batch)
    assert torch.equal(factual, counterfactual)


def test_averaging_over_more_strata_reduces_the_dependence_on_the_draw(synthetic_batch):
    # P(s_i) = 1/n: the context is a Monte-Carlo mean, so its spread over independent draws shrinks
    # like 1/√n (1/√8 ≈ 0.35 here); a wrapper that used one stratum would not shrink at all
    backdoor = DiffusionBackdoor(32, sample_steps=2, strength=1.0)
    spreads = {}
    for n in (1, 8):
        wrapper = CausalWrapper(gru(), backdoor=copy.deepcopy(backdoor), counterfactual=None, n_strata=n).eval()
        with torch.no_grad():
            draws = torch.stack(
                [wrapper.contexts(synthetic_batch, fixed_noise(wrapper, synthetic_batch, n, s))[0] for s in range(6)]
            )
        spreads[n] = draws.std(0).mean()
    assert spreads[8] < 0.6 * spreads[1]


def test_strata_leave_padded_tokens_alone(synthetic_batch):
    wrapper = CausalWrapper(gru(), backdoor=DiffusionBackdoor(32), n_strata=2).eval()
    tokens = wrapper.host.encode(synthetic_batch)
    strata = wrapper.backdoor.sample(tokens.map, tokens.map_mask, 2)
    assert (strata[0] - strata[1])[tokens.map_mask].abs().max() > 1e-3
    assert torch.equal(strata[0][~tokens.map_mask], tokens.map[~tokens.map_mask])


@pytest.mark.parametrize("strategy", ["zero_history", "mean_history"])
def test_history_level_counterfactual_prediction_ignores_the_history(synthetic_batch, strategy):
    # the counterfactual branch re-encodes the replaced history: its *prediction* must not move when
    # the factual history does (the factual branch must)
    wrapper = CausalWrapper(
        gru(), backdoor=DiffusionBackdoor(32), counterfactual=strategy, n_strata=2, combine="output"
    ).train()
    wrapper(synthetic_batch)  # mean_history: a running mean to replace the history with
    wrapper.eval()
    noise = fixed_noise(wrapper, synthetic_batch, 2)
    other = synthetic_batch.replace(target_history=synthetic_batch.target_history * 3.0 + 1.0)
    with torch.no_grad():
        (f1, c1, _), (f2, c2, _) = (wrapper.contexts(b, noise) for b in (synthetic_batch, other))
        p1, p2 = (wrapper.host.decode(c, synthetic_batch).trajectories for c in (c1, c2))
    assert torch.allclose(p1, p2, atol=1e-5)
    assert not torch.allclose(f1, f2, atol=1e-3)


def test_state_dict_round_trip_and_checkpoints_from_before_the_reference(synthetic_batch):
    make = lambda: CausalWrapper(
        gru(), backdoor=DiffusionBackdoor(32), n_strata=2, counterfactual="mean_history", combine="output"
    )
    a = make().train()
    a(synthetic_batch)  # updates running statistics (tokens, mean history, reference context)
    a.eval()
    assert a.reference_context.shape == (32,)
    b = make()
    b.load_state_dict(a.state_dict())
    b.eval()
    noise = fixed_noise(a, synthetic_batch, 2)
    with torch.no_grad():
        assert torch.equal(a(synthetic_batch, noise).trajectories, b(synthetic_batch, noise).trajectories)
    old = {k: v for k, v in a.state_dict().items() if k not in ("reference_context", "tde_alpha_value")}
    c = make()
    c.load_state_dict(old)  # strict: a checkpoint written before the buffers existed still loads
    assert c.reference_context.numel() == 0
    calibrated = CausalWrapper(gru(), tde_alpha=0.75)
    fresh = CausalWrapper(gru())
    fresh.load_state_dict(calibrated.state_dict())
    assert fresh.tde_alpha == 0.75  # α travels with the weights


def test_gradients_reach_host_combiner_and_denoiser_only_through_its_loss(synthetic_batch):
    from causaltraj.tasks import TrajectoryLoss

    wrapper = CausalWrapper(gru(), backdoor=DiffusionBackdoor(32), n_strata=2, combine="learned").train()
    pred = wrapper(synthetic_batch)
    assert "backdoor" in pred.auxiliary_losses
    trajectory_only = TrajectoryLoss(learnable_weights=False)(
        pred.__class__(**{**pred.__dict__, "auxiliary_losses": {}}), synthetic_batch
    )["loss"]
    trajectory_only.backward(retain_graph=True)
    assert wrapper.host.map_point[0].weight.grad.abs().sum() > 0  # straight-through strata
    assert wrapper.host.target_gru.weight_hh_l0.grad.abs().sum() > 0
    assert wrapper.combiner[-1].weight.grad.abs().sum() > 0
    assert all(p.grad is None for p in wrapper.backdoor.parameters())  # the trajectory loss never trains it
    pred.auxiliary_losses["backdoor"].backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in wrapper.backdoor.parameters())


def test_clear_errors(synthetic_batch):
    from test_own_predictor import TinyPredictor

    with pytest.raises(TypeError, match="not a causal host"):
        CausalWrapper(torch.nn.Linear(2, 2))
    with pytest.raises(ValueError, match="needs a backdoor"):
        CausalWrapper(gru(), n_strata=3)
    with pytest.raises(ValueError, match="combine must be one of"):
        CausalWrapper(gru(), combine="average")
    with pytest.raises(ValueError, match="decode_hidden"):
        CausalWrapper(TinyPredictor(), combine="hidden")
    with pytest.raises(ValueError, match="calibrate_tde needs combine='tde'"):
        CausalWrapper(gru(), combine="output").calibrate_tde([synthetic_batch])
    assert CausalWrapper(gru(), combine="subtract").combine == "context"  # the old name still loads


def test_backdoor_on_a_host_without_map_tokens_is_a_clear_error(synthetic_batch):
    wrapper = CausalWrapper(CSLSTM(future_steps=12), backdoor=DiffusionBackdoor(64), n_strata=2)
    with pytest.raises(ValueError, match="needs map tokens"):
        wrapper(synthetic_batch)
    assert CausalWrapper(CSLSTM(future_steps=12))(synthetic_batch).trajectories.shape == (16, 6, 12, 2)


@pytest.mark.parametrize("combine", ["context", "learned", "output", "hidden"])
def test_what_each_combination_cancels_on_cs_lstm(synthetic_batch, combine):
    # CS-LSTM's context is [social pooling, target dynamics]: with the zero counterfactual, context
    # subtraction removes every trace of the neighbours exactly; at the output or on the decoder's
    # states the neighbours survive as far as the decoder LSTM mixes them with the target (at
    # initialisation it is nearly linear, so only a little survives: the guard would say so)
    torch.manual_seed(0)
    model = CausalWrapper(CSLSTM(future_steps=12), combine=combine).eval()
    if combine == "learned":  # the learned part starts at zero; give it weights to show the path
        torch.nn.init.normal_(model.combiner[-1].weight, std=0.1)
    moved = lambda b: b.replace(neighbour_history=b.neighbour_history + 5.0)
    host_moves, wrapped_moves = moved_by(model.host, synthetic_batch, moved), moved_by(model, synthetic_batch, moved)
    assert host_moves > 1e-4
    if combine == "context":
        assert wrapped_moves == 0.0
    else:
        assert wrapped_moves > 1e-3 * host_moves, wrapped_moves


def test_output_level_subtraction_cancels_the_scene_for_an_affine_decoder(synthetic_batch):
    # the documented limit of `output`: with fuse = target + pooled(map) and a decoder affine in its
    # context, decode(Ỹ) − decode(Ỹ_c) + decode(Ȳ_c) does not depend on the map at all
    from test_own_predictor import TinyPredictor

    class Affine(TinyPredictor):
        def decode(self, context, batch):
            return super().decode(context + 100.0, batch)  # ReLU stays in its linear part

    torch.manual_seed(0)
    host = Affine()
    assert moved_by(CausalWrapper(host, combine="output"), synthetic_batch, remove_map) < 1e-3
    assert moved_by(host, synthetic_batch, remove_map) > 1.0


def test_hidden_subtracts_decoder_states_so_an_unchanged_counterfactual_leaves_only_the_readout_bias(synthetic_batch):
    model = CausalWrapper(gru(), combine="hidden").eval()
    model.counterfactual.token = lambda target: target  # do(X = X): h − h_c = 0 at every step
    with torch.no_grad():
        pred = model(synthetic_batch)
    steps = pred.trajectories.diff(dim=2, prepend=torch.zeros_like(pred.trajectories[:, :, :1]))
    bias = model.host.step_out.bias[:2]
    assert torch.allclose(steps, bias.expand_as(steps), atol=1e-6)
    model.counterfactual.token = torch.zeros_like
    assert moved_by(model, synthetic_batch, remove_map) > 1e-3  # with the real counterfactual the map survives


def test_output_mode_trains_through_and_keeps_a_running_reference(synthetic_batch):
    model = CausalWrapper(gru(), combine="output").train()
    assert model.reference_context.numel() == 0
    pred = model(synthetic_batch)
    first = model.reference_context.clone()
    assert first.shape == (32,) and first.abs().sum() > 0
    pred.trajectories.sum().backward()
    assert model.host.target_gru.weight_hh_l0.grad.abs().sum() > 0
    model(synthetic_batch.replace(target_history=synthetic_batch.target_history * 2))  # zeros: Ỹ_c is unchanged
    assert torch.allclose(model.reference_context, first, atol=1e-6)


def test_tde_trains_the_factual_model_and_calibration_picks_the_best_alpha(synthetic_batch, synthetic_dataset):
    from causaltraj.data.batch import collate_samples
    from causaltraj.metrics.functional import min_ade

    host = gru()
    model = CausalWrapper(copy.deepcopy(host), combine="tde", tde_alpha=0.5).train()
    torch.manual_seed(1)
    a = host.train()(synthetic_batch)
    torch.manual_seed(1)
    b = model(synthetic_batch)  # training: the factual model alone, whatever α is
    assert torch.equal(a.trajectories, b.trajectories)
    val = [collate_samples([synthetic_dataset[i] for i in range(s, s + 16)], require_future=True) for s in (32, 48)]
    scores = model.calibrate_tde(val, alphas=(0.0, 0.5, 1.0, 2.0))
    assert model.tde_alpha == min(scores, key=scores.get) and model.training
    assert model.reference_context.shape == (32,)
    model.eval()
    for alpha, score in scores.items():  # the vectorised scores are those of the model run with each α
        model.tde_alpha = alpha
        with torch.no_grad():
            preds = [model(b) for b in val]
        direct = torch.cat([min_ade(p.trajectories, b.future, b.future_mask, p.probs) for p, b in zip(preds, val)])
        assert abs(direct.mean().item() - score) < 1e-4, alpha
    # every α at once: row block j is the model run with α_j (α = 0 through the subtraction: Y_f)
    together = model.tde_predictions(val[0], torch.tensor(list(scores)))
    for j, alpha in enumerate(scores):
        model.tde_alpha = alpha
        with torch.no_grad():
            alone = model(val[0])
        rows = slice(j * 16, (j + 1) * 16)
        assert torch.allclose(together.trajectories[rows], alone.trajectories, atol=1e-5), alpha
        assert torch.allclose(together.probs[rows], alone.probs, atol=1e-6), alpha
    model.tde_alpha = 0.0
    with torch.no_grad():
        assert torch.equal(model(synthetic_batch).trajectories, host.eval()(synthetic_batch).trajectories)
