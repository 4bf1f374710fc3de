"""The sensitivity probe and ``causaltraj eval sensitivity`` on hosts whose answer is known."""

import csv

import numpy as np
import pytest
import torch

from causaltraj.baselines import ConstantVelocity, GRUPredictor
from causaltraj.data.batch_interventions import (
    default_interventions,
    remove_map,
    remove_neighbours,
    remove_polylines_where,
    replace_map_value,
)
from causaltraj.data.synthetic import MAP_FEATURES
from causaltraj.plugins.sensitivity import input_sensitivity


def _sens(model, batch):
    return input_sensitivity(model, batch, default_interventions(batch, MAP_FEATURES))


def test_groups_cover_history_neighbour_types_map_attributes_and_bev(synthetic_batch):
    groups = default_interventions(synthetic_batch, MAP_FEATURES)
    assert {
        "history",
        "neighbours",
        "neighbours: vehicle",
        "map",
        "map: crosswalks",
        "map: stop lines",
        "map: zebra style",
        "map: speed limit",
        "bev",
    } <= set(groups)


def test_interventions_change_only_their_group(synthetic_batch):
    b = synthetic_batch
    no_map = remove_map(b)
    assert not no_map.map_mask.any() and torch.equal(no_map.neighbour_history, b.neighbour_history)
    veh = remove_neighbours(b, 1)
    assert not (veh.neighbour_mask & (b.neighbour_type == 1)).any()
    assert torch.equal(veh.neighbour_mask, b.neighbour_mask & (b.neighbour_type != 1))
    col = MAP_FEATURES.index("is_crosswalk")
    no_cw = remove_polylines_where(b, col, 1.0)
    cw = ((b.map_polylines[..., col] == 1) & b.map_polylines_mask).any(-1)
    assert torch.equal(no_cw.map_mask, b.map_mask & ~cw) and bool(cw.any())
    lt = MAP_FEATURES.index("lane_type")
    zebra = b.map_polylines.clone()
    zebra[..., lt] = torch.where(zebra[..., lt] == 3, torch.full_like(zebra[..., lt], 5.0), zebra[..., lt])
    plain = replace_map_value(b.replace(map_polylines=zebra), lt, 5.0, 3.0)
    assert torch.equal(plain.map_polylines, b.map_polylines)


def test_a_host_that_ignores_the_map_shows_zero_for_the_map(synthetic_batch):
    torch.manual_seed(0)
    s = _sens(GRUPredictor(num_modes=3, hidden_dim=16, use_map=False), synthetic_batch)
    for g in ("map", "map: crosswalks", "map: zebra style", "map: speed limit", "bev"):
        assert s[g]["best_mode"] == 0.0 and s[g]["all_modes"] == 0.0, g
    assert s["history"]["all_modes"] > 0.01 and s["neighbours"]["all_modes"] > 1e-4
    torch.manual_seed(0)
    with_map = _sens(GRUPredictor(num_modes=3, hidden_dim=16, use_map=True), synthetic_batch)
    assert with_map["map"]["all_modes"] > 1e-3


def test_a_host_that_reads_only_the_history_shows_zero_for_neighbours(synthetic_batch):
    s = _sens(ConstantVelocity(future_steps=12), synthetic_batch)
    for g, v in s.items():
        if g.startswith(("neighbours", "map", "bev")):
            assert v["best_mode"] == 0.0, g
    assert s["history"]["best_mode"] > 0.5  # zero history = standing still


def test_probe_restores_training_mode(synthetic_batch):
    model = GRUPredictor(num_modes=3, hidden_dim=16).train()
    input_sensitivity(model, synthetic_batch, {"map": remove_map})
    assert model.training


@pytest.mark.parametrize("use_map", [False])
def test_eval_sensitivity_command_writes_tables(tmp_path, use_map):
    from causaltraj.eval.sensitivity import main
    from causaltraj.experiment import build

    config = "configs/synthetic/gru.yaml"
    overrides = [
        "--data.num_train=32",
        "--data.num_val=16",
        "--data.num_test=32",
        "--data.batch_size=16",
        f"--model.init_args.model.init_args.use_map={str(use_map).lower()}",
        "--model.init_args.model.init_args.hidden_dim=16",
    ]
    cli = build(config, overrides, seed=0)
    ckpt = tmp_path / "w.ckpt"
    torch.save({"state_dict": cli.model.state_dict()}, ckpt)
    out = tmp_path / "out"
    assert (
        main(
            [
                "--config",
                config,
                "--ckpt",
                str(ckpt),
                "--name",
                "no_map",
                "--num-batches",
                "2",
                "--nearest",
                "0",
                "1000",
                "--out",
                str(out),
                *overrides,
            ]
        )
        == 0
    )
    rows = list(csv.DictReader(open(out / "sensitivity.csv")))
    by = {r["group"]: r for r in rows}
    # keeping none of the neighbours is removing them all; keeping the nearest 1000 changes nothing
    for c in ("best_mode", "all_modes", "ade_change"):
        assert by["neighbours beyond the nearest 0"][c] == by["neighbours"][c]
        assert float(by["neighbours beyond the nearest 1000"][c]) == 0.0
    assert float(by["map"]["best_mode"]) == 0.0 and float(by["history"]["all_modes"]) > 0
    assert float(by["map"]["ade_change"]) == 0.0 and float(by["history"]["ade_factual"]) > 0
    assert "| input group |" in (out / "sensitivity.md").read_text()
    with pytest.raises(SystemExit):
        main(["--config", config, "--ckpt", str(tmp_path / "missing.ckpt")])


def test_error_response_matches_an_independent_computation(synthetic_batch):
    """Constant velocity: removing the history makes it stand still at the origin (the target's
    frame), so its intervened ADE is the mean distance of the true future from the origin."""
    b = synthetic_batch
    model = ConstantVelocity(future_steps=b.future.shape[1])
    s = _sens(model, b)
    pred = model(b).trajectories[:, 0].detach().numpy()  # B × T × 2
    future, mask = b.future.numpy(), b.future_mask.numpy()
    scored = mask.any(-1)
    factual = (np.linalg.norm(pred - future, axis=-1) * mask).sum(-1)[scored] / mask.sum(-1)[scored]
    still = (np.linalg.norm(future, axis=-1) * mask).sum(-1)[scored] / mask.sum(-1)[scored]
    assert s["history"]["ade_factual"] == pytest.approx(factual.mean(), rel=1e-5)
    assert s["history"]["ade_change"] == pytest.approx((still - factual).mean(), rel=1e-4, abs=1e-5)
    assert s["map"]["ade_change"] == 0.0 and s["neighbours"]["ade_change"] == 0.0


def test_no_future_means_no_error_response(synthetic_batch):
    s = _sens(ConstantVelocity(future_steps=12), synthetic_batch.replace(future=None, future_mask=None))
    assert "ade_change" not in s["history"] and s["history"]["best_mode"] > 0.5


def test_keep_nearest_neighbours_keeps_what_the_readers_keep(synthetic_batch):
    """Against the readers' own rule (nearest_rows), window by window, with neighbours of unequal
    history length (the last observed step decides)."""
    from causaltraj.data.batch_interventions import keep_nearest_neighbours
    from causaltraj.data.neighbours import nearest_rows

    b = synthetic_batch
    hist_mask = b.neighbour_history_mask.clone()
    hist_mask[:, ::2, -3:] = False  # every other neighbour last seen three steps earlier
    b = b.replace(neighbour_history_mask=hist_mask & b.neighbour_mask.unsqueeze(-1))
    for k in (0, 1, 3):
        kept = keep_nearest_neighbours(b, k)
        for i in range(b.batch_size):
            real = b.neighbour_mask[i].nonzero().squeeze(-1)
            xy = torch.cat([torch.zeros(1, b.neighbour_history.shape[2], 2), b.neighbour_history[i, real, :, :2]])
            mask = torch.cat([torch.ones(1, hist_mask.shape[-1], dtype=torch.bool), b.neighbour_history_mask[i, real]])
            expected = set(real[nearest_rows(xy, mask, k) - 1].tolist()) if k < len(real) else set(real.tolist())
            assert set(kept.neighbour_mask[i].nonzero().squeeze(-1).tolist()) == expected, (i, k)
        assert not kept.neighbour_history[~kept.neighbour_mask].any()
        assert (kept.neighbour_type[~kept.neighbour_mask] == -1).all()
    assert torch.equal(keep_nearest_neighbours(b, 10**6).neighbour_mask, b.neighbour_mask)
    with pytest.raises(ValueError, match="k must be ≥ 0"):
        keep_nearest_neighbours(b, -1)
