"""Geometry-respecting batch transforms: rotation about the target and the mirror across its heading."""

from __future__ import annotations

import math

import pytest
import torch

from causaltraj.data.batch import LateralManeuver
from causaltraj.data.bev import rasterize_bev
from causaltraj.data.synthetic import MAP_FEATURES, SyntheticDataModule
from causaltraj.data.transforms import (
    RandomMirror,
    RandomRotation,
    mirror_batch,
    rotate_batch,
    vector_pairs,
)


@pytest.fixture(scope="module")
def batch():
    dm = SyntheticDataModule(num_train=24, num_val=8, num_test=8, batch_size=24, with_bev=True)
    dm.setup("fit")
    return next(iter(dm.train_dataloader()))


def test_vector_pairs_by_name():
    assert vector_pairs(("x", "y", "vx", "vy", "ax", "ay")) == [(0, 1), (2, 3), (4, 5)]
    assert vector_pairs(MAP_FEATURES) == [(0, 1), (2, 3)]  # positions and lane tangents
    assert vector_pairs(("x", "y", "vx", "vy", "ax", "ay", "heading_cos", "heading_sin"))[-1] == (6, 7)
    assert vector_pairs(None) == []


def test_rotation_against_an_explicit_rotation_matrix(batch):
    theta = torch.linspace(-1.0, 1.0, batch.batch_size)
    t = RandomRotation().bind(("x", "y", "vx", "vy", "ax", "ay"), MAP_FEATURES)
    out = rotate_batch(batch, theta, t.agent_pairs, t.map_pairs)
    rot = torch.stack([torch.stack([theta.cos(), -theta.sin()], -1), torch.stack([theta.sin(), theta.cos()], -1)], -2)
    expected = torch.einsum("bij,btj->bti", rot, batch.future)
    torch.testing.assert_close(out.future, expected)
    expected_v = torch.einsum("bij,bntj->bnti", rot, batch.neighbour_history[..., 2:4])
    torch.testing.assert_close(out.neighbour_history[..., 2:4], expected_v)
    # lane tangents rotate, scalar map attributes do not
    torch.testing.assert_close(
        out.map_polylines[..., 2:4], torch.einsum("bij,bmpj->bmpi", rot, batch.map_polylines[..., 2:4])
    )
    torch.testing.assert_close(out.map_polylines[..., 4:], batch.map_polylines[..., 4:])
    # the transform back to the global frame is unchanged: the same global future
    torch.testing.assert_close(out.to_global(out.future), batch.to_global(batch.future), atol=1e-3, rtol=0)
    # the input batch is not modified
    assert not torch.equal(out.target_history, batch.target_history)


def test_rotation_round_trip_and_zero_angle(batch):
    t = RandomRotation().bind(("x", "y", "vx", "vy", "ax", "ay"), MAP_FEATURES)
    zero = rotate_batch(batch, torch.zeros(batch.batch_size), t.agent_pairs, t.map_pairs)
    torch.testing.assert_close(zero.target_history, batch.target_history)
    torch.testing.assert_close(zero.bev, batch.bev, atol=1e-5, rtol=0)
    theta = torch.full((batch.batch_size,), 0.4)
    back = rotate_batch(rotate_batch(batch, theta, t.agent_pairs, t.map_pairs), -theta, t.agent_pairs, t.map_pairs)
    torch.testing.assert_close(back.map_polylines, batch.map_polylines, atol=1e-4, rtol=0)
    torch.testing.assert_close(back.heading, batch.heading)


def test_rotated_raster_matches_rasterising_rotated_points():
    # one agent point at a cell centre (10.5, 0.5) m; after +90° it lies at (-0.5, 10.5)
    agent = torch.tensor([[[[10.5, 0.5]]]])
    mask = torch.ones(1, 1, 1, dtype=torch.bool)
    empty = torch.zeros(1, 1, 2), torch.zeros(1, 1, dtype=torch.bool), torch.zeros(1, 1)
    bev = rasterize_bev(agent, mask, *empty, size=32, resolution=1.0)
    from causaltraj.data.transforms import _rotate_raster

    rotated = _rotate_raster(bev, torch.tensor([math.pi / 2]), (0.25, 0.5))
    expected = rasterize_bev(torch.tensor([[[[-0.5, 10.5]]]]), mask, *empty, size=32, resolution=1.0)
    assert torch.equal(rotated[0, 0].flatten().argmax(), expected[0, 0].flatten().argmax())


def test_mirror_flips_lateral_quantities_and_is_an_involution(batch):
    t = RandomMirror().bind(("x", "y", "vx", "vy", "ax", "ay"), MAP_FEATURES)
    flip = torch.arange(batch.batch_size) % 2 == 0
    lat = torch.tensor(
        [int(LateralManeuver.LEFT), int(LateralManeuver.RIGHT), int(LateralManeuver.STRAIGHT), -1]
    ).repeat(6)
    grid = torch.full(batch.neighbour_mask.shape, -1, dtype=torch.long)
    grid[:, 0] = 5  # lane 0 (left), row 5
    b = batch.replace(lateral_maneuver=lat, neighbour_grid=grid)
    out = mirror_batch(b, flip, t.agent_pairs, t.map_pairs)
    torch.testing.assert_close(out.future[flip, :, 1], -b.future[flip, :, 1])
    torch.testing.assert_close(out.future[~flip], b.future[~flip])
    torch.testing.assert_close(out.target_history[flip][..., [0, 2, 4]], b.target_history[flip][..., [0, 2, 4]])
    torch.testing.assert_close(out.target_history[flip][..., [1, 3, 5]], -b.target_history[flip][..., [1, 3, 5]])
    assert out.lateral_maneuver.tolist()[:4] == [
        int(LateralManeuver.RIGHT),
        int(LateralManeuver.RIGHT),
        int(LateralManeuver.STRAIGHT),
        -1,
    ]
    assert out.neighbour_grid[flip, 0].eq(2 * 13 + 5).all() and out.neighbour_grid[~flip, 0].eq(5).all()
    assert out.neighbour_grid[:, 1:].eq(-1).all()
    torch.testing.assert_close(out.bev[flip], b.bev[flip].flip(-2))
    again = mirror_batch(out, flip, t.agent_pairs, t.map_pairs)
    for name in (
        "target_history",
        "neighbour_history",
        "map_polylines",
        "future",
        "bev",
        "lateral_maneuver",
        "neighbour_grid",
    ):
        torch.testing.assert_close(getattr(again, name), getattr(b, name))


def test_datamodule_applies_train_transforms_only_while_training(batch):
    dm = SyntheticDataModule(
        num_train=24, num_val=8, num_test=8, batch_size=24, train_transforms=[RandomRotation(30.0)], transform_seed=3
    )
    dm.setup("fit")
    clean = next(iter(dm.train_dataloader()))

    class _Trainer:  # the two attributes on_after_batch_transfer reads
        training = True

    dm.trainer = _Trainer()  # type: ignore[assignment]
    first = dm.on_after_batch_transfer(clean, 0)
    assert not torch.allclose(first.future, clean.future)
    # rotation keeps distances from the target
    torch.testing.assert_close(first.future.norm(dim=-1), clean.future.norm(dim=-1), atol=1e-4, rtol=0)
    dm.trainer.training = False
    assert dm.on_after_batch_transfer(clean, 0) is clean  # no eval transforms configured


def test_invalid_parameters_are_rejected():
    with pytest.raises(ValueError, match="max_degrees"):
        RandomRotation(200.0)
    with pytest.raises(ValueError, match="p must be"):
        RandomMirror(1.5)
    with pytest.raises(ValueError, match="start with x, y"):
        RandomMirror().bind(("vx", "vy"), None)


def test_back_to_back_test_runs_see_the_same_eval_perturbations():
    import lightning.pytorch as pl

    from causaltraj.baselines import ConstantVelocity
    from causaltraj.data.transforms import DropFrames
    from causaltraj.tasks.trajectory import TrajectoryTask

    dm = SyntheticDataModule(
        num_train=8, num_val=8, num_test=40, batch_size=8, eval_transforms=[DropFrames(0.4)], transform_seed=5
    )
    task = TrajectoryTask(model=ConstantVelocity(future_steps=12), eval_modes=[1])
    trainer = pl.Trainer(logger=False, enable_progress_bar=False, enable_model_summary=False)
    first = trainer.test(task, datamodule=dm, verbose=False)[0]
    second = trainer.test(task, datamodule=dm, verbose=False)[0]
    assert first == second
    clean = pl.Trainer(logger=False, enable_progress_bar=False, enable_model_summary=False).test(
        task, datamodule=SyntheticDataModule(num_train=8, num_val=8, num_test=40, batch_size=8), verbose=False
    )[0]
    assert clean["test/minADE_1"] != first["test/minADE_1"]  # the perturbation is applied


def test_the_training_transform_stream_survives_a_checkpoint(batch):
    def module() -> SyntheticDataModule:
        dm = SyntheticDataModule(
            num_train=24,
            num_val=8,
            num_test=8,
            batch_size=24,
            train_transforms=[RandomRotation(30.0)],
            transform_seed=1,
        )
        dm.setup("fit")

        class _Trainer:
            training = True

        dm.trainer = _Trainer()  # type: ignore[assignment]
        return dm

    first = module()
    first.on_after_batch_transfer(batch, 0)
    state = first.state_dict()
    expected = first.on_after_batch_transfer(batch, 0).future
    resumed = module()
    resumed.load_state_dict(state)
    torch.testing.assert_close(resumed.on_after_batch_transfer(batch, 0).future, expected)
    # without the state the stream restarts: a different rotation
    assert not torch.allclose(module().on_after_batch_transfer(batch, 0).future, expected)


def test_each_ddp_process_draws_its_own_augmentation_stream(batch):
    def module(rank: int) -> SyntheticDataModule:
        dm = SyntheticDataModule(
            num_train=24,
            num_val=8,
            num_test=8,
            batch_size=24,
            train_transforms=[RandomRotation(30.0)],
            transform_seed=1,
        )
        dm.setup("fit")

        class _Trainer:
            training = True
            global_rank = rank

        dm.trainer = _Trainer()  # type: ignore[assignment]
        return dm

    rank0, rank1 = module(0), module(1)
    first0 = rank0.on_after_batch_transfer(batch, 0).heading
    assert not torch.allclose(rank1.on_after_batch_transfer(batch, 0).heading, first0)
    # rank 0 is the single-process stream: seeded with transform_seed itself
    alone = SyntheticDataModule(
        num_train=24, num_val=8, num_test=8, batch_size=24, train_transforms=[RandomRotation(30.0)], transform_seed=1
    )
    alone.setup("fit")
    expected = RandomRotation(30.0).bind(alone.agent_features, alone.map_features)(
        batch, torch.Generator().manual_seed(1)
    )
    torch.testing.assert_close(first0, expected.heading, rtol=0, atol=0)
    # a checkpointed state (rank 0's) is restored on rank 0 only; rank 1 keeps its own stream
    state = rank0.state_dict()
    resumed1 = module(1)
    resumed1.load_state_dict(state)
    assert resumed1.state_dict() == {}  # not copied: the stream starts from rank 1's seed on first use


def test_neighbour_dropout_removes_about_p_of_the_neighbours_and_nothing_else(batch):
    from causaltraj.data.random_source import SampleKeyedRandom
    from causaltraj.data.transforms import RandomNeighbourDropout

    real = int(batch.neighbour_mask.sum())
    assert real > 50  # enough neighbours for the share to mean something
    out = RandomNeighbourDropout(0.5)(batch, torch.Generator().manual_seed(0))
    kept = out.neighbour_mask
    assert not (kept & ~batch.neighbour_mask).any()  # never adds a neighbour
    share = 1 - int(kept.sum()) / real
    assert abs(share - 0.5) < 4 * math.sqrt(0.25 / real)  # binomial, 4 standard deviations
    assert torch.equal(out.neighbour_history[kept], batch.neighbour_history[kept])
    assert not out.neighbour_history[~kept].any() and not out.neighbour_history_mask[~kept].any()
    assert (out.neighbour_type[~kept] == -1).all()
    for name in ("target_history", "future", "map_polylines", "bev"):
        assert torch.equal(getattr(out, name), getattr(batch, name)), name
    assert RandomNeighbourDropout(0.0)(batch) is batch
    assert not RandomNeighbourDropout(1.0)(batch, torch.Generator().manual_seed(0)).neighbour_mask.any()

    # in evaluation keyed by sample id and seed: reproducible, and another seed drops others
    def keyed(seed: int) -> torch.Tensor:
        source = SampleKeyedRandom.from_ids(batch.sample_ids, seed)
        return RandomNeighbourDropout(0.5)(batch, source).neighbour_mask

    assert torch.equal(keyed(3), keyed(3)) and not torch.equal(keyed(3), keyed(4))
    with pytest.raises(ValueError, match="p must be in"):
        RandomNeighbourDropout(1.5)
