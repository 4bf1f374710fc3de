import pytest
import torch

from causaltraj.baselines import CSLSTM


def test_occupancy_grid_cells_match_a_hand_computation(synthetic_batch):
    model = CSLSTM(future_steps=12)
    batch = synthetic_batch
    hist = batch.neighbour_history.clone()
    hist[0, :, -1, :2] = 0.0
    hist[0, 0, -1, :2] = torch.tensor([9.2, 3.7])  # 2 cells ahead, one lane to the left
    hist[0, 1, -1, :2] = torch.tensor([-27.4, -3.6])  # the last cell behind, one lane right
    hist[0, 2, -1, :2] = torch.tensor([40.0, 0.0])  # beyond ±90 ft
    mask = batch.neighbour_mask.clone()
    mask[0, :3] = True
    nb_mask = batch.neighbour_history_mask.clone()
    nb_mask[0, :3] = True
    b = batch.replace(neighbour_history=hist, neighbour_mask=mask, neighbour_history_mask=nb_mask)
    cells = model.grid_cells(b)
    assert cells[0, 0] == 0 * 13 + 8 and cells[0, 1] == 2 * 13 + 0 and cells[0, 2] == -1
    # a dataset-provided grid (highway readers) takes precedence
    given = torch.full_like(cells, 5)
    assert torch.equal(model.grid_cells(b.replace(neighbour_grid=given))[mask], given[mask])


def test_social_pooling_scatter_equals_an_explicit_grid(synthetic_batch):
    model = CSLSTM(future_steps=12)
    tokens = model.encode(synthetic_batch)
    context = model.fuse(tokens)
    grid = torch.zeros(tokens.neighbours.shape[0], 64, 13, 3)
    cells = tokens.extras["grid"]
    for b in range(grid.shape[0]):
        for n in range(cells.shape[1]):
            if cells[b, n] >= 0:
                lane, row = divmod(int(cells[b, n]), 13)
                grid[b, :, row, lane] += tokens.neighbours[b, n]
    soc = model.soc_maxpool(
        torch.nn.functional.leaky_relu(model.conv_3x1(torch.nn.functional.leaky_relu(model.soc_conv(grid), 0.1)), 0.1)
    ).flatten(1)
    assert torch.allclose(context[:, :80], soc, atol=1e-5)


def test_modes_are_maneuver_pairs_with_product_probabilities(synthetic_batch):
    model = CSLSTM(future_steps=12, num_lateral=3, num_longitudinal=2)
    pred = model(synthetic_batch)
    assert pred.trajectories.shape == (16, 6, 12, 2) and context_size(model) == 112
    p_lat, p_lon = pred.lateral_logits.softmax(-1), pred.longitudinal_logits.softmax(-1)
    expected = (p_lat[:, :, None] * p_lon[:, None, :]).reshape(16, 6)
    assert torch.allclose(pred.probs, expected, atol=1e-6)
    best = pred.probs.argmax(-1)  # CS-LSTM's predicted-maneuver trajectory
    assert torch.equal(best // 2, p_lat.argmax(-1)) and torch.equal(best % 2, p_lon.argmax(-1))


def context_size(model):
    return model.context_dim


def decode_hidden_before(self: CSLSTM, context: torch.Tensor, batch: object = None, copies: int = 1) -> torch.Tensor:
    """The decoder as CS-LSTM formulates it, and as this class computed it before: ``nn.LSTM`` on the
    context and maneuver code repeated over the future steps (``B × K × T_f × decoder_size``)."""
    b, k, t = context.shape[0], self.num_modes, self.future_steps
    cond = torch.cat([context.unsqueeze(1).expand(-1, k, -1), self.mode_code.expand(b, -1, -1)], -1)
    out, _ = self.dec_lstm(cond.reshape(b * k, 1, -1).expand(-1, t, -1))
    return out.reshape(b, k, t, -1)


#: the previous computation of each optimised method, for scripts/ab_training_step.py --before
BEFORE = {CSLSTM: {"decode_hidden": decode_hidden_before}}


def test_decoder_recurrence_equals_nn_lstm_on_the_repeated_input():
    # the decoder computes its constant input projection once; nn.LSTM on the input repeated over
    # the steps is the independent reference, values and gradients
    torch.manual_seed(0)
    model = CSLSTM(future_steps=7, num_lateral=3, num_longitudinal=2)
    context = torch.randn(5, model.context_dim, requires_grad=True)
    reference = decode_hidden_before(model, context)
    got = model.decode_hidden(context, None)
    assert got.shape == reference.shape == (5, 6, 7, 128) and torch.allclose(got, reference, atol=1e-6)
    weights = [context, *model.dec_lstm.parameters()]
    want = torch.autograd.grad((reference * reference.detach().cos()).sum(), weights)
    have = torch.autograd.grad((got * got.detach().cos()).sum(), weights)
    for w, h in zip(want, have):  # float32 rounding of two summation orders, relative to the gradient's scale
        assert float((h - w).abs().max()) <= 1e-5 * float(w.abs().max())
    # the GPU's path (nn.LSTM, as before) is the same function, run here on CPU
    assert torch.allclose(model._decode_hidden_repeated(context), reference, atol=1e-6)
    with pytest.raises(ValueError, match="context has 111 features, expected 112"):
        model.decode_hidden(context[:, :-1], None)
