"""CausalWrapper: the identities and invariances of issue 4, checked against explicit computations."""

import copy

import pytest
import torch

from causaltraj import CausalWrapper
from causaltraj.baselines import CSLSTM, GRUPredictor
from causaltraj.plugins import DiffusionBackdoor


def gru(d=32):
    torch.manual_seed(0)
    return GRUPredictor(num_modes=3, hidden_dim=d)


def fixed_noise(wrapper, batch, n):
    tokens = wrapper.host.encode(batch)
    return torch.randn(n, *tokens.map.shape, generator=torch.Generator().manual_seed(5))


@pytest.mark.parametrize("train", [False, True])
def test_without_interventions_the_wrapper_is_its_host_bit_for_bit(synthetic_batch, train):
    host = gru()
    wrapper = CausalWrapper(copy.deepcopy(host), backdoor=None, counterfactual=None, n_strata=1)
    host.train(train)
    wrapper.train(train)
    torch.manual_seed(1)
    a = host(synthetic_batch)
    torch.manual_seed(1)
    b = wrapper(synthetic_batch)
    for name in ("trajectories", "scales", "mode_logits", "lateral_logits", "longitudinal_logits"):
        assert torch.equal(getattr(a, name), getattr(b, name)), name


def test_strata_average_and_shared_strata_equal_the_explicit_computation(synthetic_batch):
    n = 3
    wrapper = CausalWrapper(gru(), backdoor=DiffusionBackdoor(32, sample_steps=3), counterfactual="zeros",
                            n_strata=n).eval()
    noise = fixed_noise(wrapper, synthetic_batch, n)
    with torch.no_grad():
        factual, counterfactual, tokens = wrapper.contexts(synthetic_batch, noise)
        strata = wrapper.backdoor.sample(tokens.map, tokens.map_mask, n, noise)
        explicit_f = torch.stack([wrapper.host.fuse(tokens.replace(map=strata[i])) for i in range(n)]).mean(0)
        zero = torch.zeros_like(tokens.target)
        explicit_c = torch.stack([wrapper.host.fuse(tokens.replace(map=strata[i], target=zero))
                                  for i in range(n)]).mean(0)
    assert torch.allclose(factual, explicit_f, atol=1e-5)
    assert torch.allclose(counterfactual, explicit_c, atol=1e-5)
    # strata really differ from each other and from the observed map, but only where tokens are valid
    assert (strata[0] - strata[1])[tokens.map_mask].abs().max() > 1e-3
    assert torch.equal(strata[0][~tokens.map_mask], tokens.map[~tokens.map_mask])


@pytest.mark.parametrize("strategy", ["zeros", "zero_history", "mean_history"])
def test_counterfactual_is_independent_of_the_target_history(synthetic_batch, strategy):
    wrapper = CausalWrapper(gru(), backdoor=DiffusionBackdoor(32), counterfactual=strategy, n_strata=2).eval()
    noise = fixed_noise(wrapper, synthetic_batch, 2)
    other = synthetic_batch.replace(target_history=synthetic_batch.target_history * 3.0 + 1.0)
    with torch.no_grad():
        f1, c1, _ = wrapper.contexts(synthetic_batch, noise)
        f2, c2, _ = wrapper.contexts(other, noise)
    assert torch.allclose(c1, c2, atol=1e-6)
    assert not torch.allclose(f1, f2, atol=1e-3)  # the factual pass does depend on it


def test_state_dict_round_trip(synthetic_batch):
    make = lambda: CausalWrapper(gru(), backdoor=DiffusionBackdoor(32), n_strata=2,  # noqa: E731
                                 counterfactual="mean_history", combine="learned")
    a = make().train()
    a(synthetic_batch)  # updates running statistics (tokens, mean history)
    a.eval()
    b = make()
    b.load_state_dict(a.state_dict())
    b.eval()
    noise = fixed_noise(a, synthetic_batch, 2)
    with torch.no_grad():
        assert torch.equal(a(synthetic_batch, noise).trajectories, b(synthetic_batch, noise).trajectories)


def test_gradients_reach_host_combiner_and_denoiser_only_through_its_loss(synthetic_batch):
    from causaltraj.tasks import TrajectoryLoss

    wrapper = CausalWrapper(gru(), backdoor=DiffusionBackdoor(32), n_strata=2, combine="learned").train()
    pred = wrapper(synthetic_batch)
    assert "backdoor" in pred.auxiliary_losses
    trajectory_only = TrajectoryLoss(learnable_weights=False)(pred.__class__(**{**pred.__dict__, "auxiliary_losses": {}}),
                                                              synthetic_batch)["loss"]
    trajectory_only.backward(retain_graph=True)
    assert wrapper.host.map_point[0].weight.grad.abs().sum() > 0  # straight-through strata
    assert wrapper.host.target_gru.weight_hh_l0.grad.abs().sum() > 0
    assert wrapper.combiner[-1].weight.grad.abs().sum() > 0
    assert all(p.grad is None for p in wrapper.backdoor.parameters())  # the trajectory loss never trains it
    pred.auxiliary_losses["backdoor"].backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in wrapper.backdoor.parameters())


def test_backdoor_learns_the_token_distribution(synthetic_batch):
    torch.manual_seed(0)
    backdoor = DiffusionBackdoor(8, num_steps=50)
    tokens = torch.randn(64, 5, 8) * 3 + 2
    mask = torch.ones(64, 5, dtype=torch.bool)
    opt = torch.optim.Adam(backdoor.parameters(), lr=3e-3)
    losses = []
    for _ in range(150):
        loss = backdoor.loss(tokens, mask)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert sum(losses[-20:]) / 20 < 0.7 * sum(losses[:20]) / 20
    assert torch.allclose(backdoor.running_mean, torch.full((8,), 2.0), atol=0.5)


def test_clear_errors():
    with pytest.raises(TypeError, match="not a causal host"):
        CausalWrapper(torch.nn.Linear(2, 2))
    with pytest.raises(ValueError, match="needs a backdoor"):
        CausalWrapper(gru(), n_strata=3)


def test_backdoor_on_a_host_without_map_tokens_is_a_clear_error(synthetic_batch):
    wrapper = CausalWrapper(CSLSTM(future_steps=12), backdoor=DiffusionBackdoor(64), n_strata=2)
    with pytest.raises(ValueError, match="needs map tokens"):
        wrapper(synthetic_batch)
    assert CausalWrapper(CSLSTM(future_steps=12))(synthetic_batch).trajectories.shape == (16, 6, 12, 2)


def test_subtraction_cancels_a_target_independent_context_and_learned_combination_keeps_it(synthetic_batch):
    # CS-LSTM's context is [social pooling, target dynamics]: with the zero counterfactual, subtraction
    # removes every trace of the neighbours, the learned combination does not
    moved = synthetic_batch.replace(neighbour_history=synthetic_batch.neighbour_history + 5.0)
    for combine, depends_on_neighbours in (("subtract", False), ("learned", True)):
        torch.manual_seed(0)
        model = CausalWrapper(CSLSTM(future_steps=12), combine=combine).eval()
        if combine == "learned":  # the learned part starts at zero; give it weights to show the path
            torch.nn.init.normal_(model.combiner[-1].weight, std=0.1)
        with torch.no_grad():
            a, b = model(synthetic_batch).trajectories, model(moved).trajectories
        assert (not torch.allclose(a, b, atol=1e-4)) == depends_on_neighbours
