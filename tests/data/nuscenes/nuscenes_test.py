"""nuScenes through nuscenes-devkit, end to end on the generated fixture (tests/data/nuscenes_fixture.py):
the real NuScenes / PredictHelper / NuScenesMap read it; the datamodule, cache, preprocess command,
submission writer and devkit metric parity are checked against the devkit's own answers."""

from __future__ import annotations

import json
import math
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parents[1]))  # the fixture generators in tests/data/
import nuscenes_fixture as fx

from causaltraj.data.batch import AgentType, collate_samples
from causaltraj.data.nuscenes.cache import CacheReader, cache_path
from causaltraj.data.nuscenes.datamodule import NUSCENES_AGENT_FEATURES, NuScenesDataModule, NuScenesDataset
from causaltraj.data.nuscenes.extract import (
    REGIONS,
    ExtractionOptions,
    NuScenesDataError,
    NuScenesExtractor,
    split_tokens,
)
from causaltraj.data.nuscenes.map import MAP_FEATURES


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return fx.write_nuscenes_fixture(tmp_path_factory.mktemp("nuscenes"))


@pytest.fixture(scope="module")
def extractor(root) -> NuScenesExtractor:
    return NuScenesExtractor(str(root), fx.VERSION, ExtractionOptions(bev=(1.0, 24.0, 8.0, 16.0, 16.0)))


def _dm(root: Path, tmp: Path, **kw) -> NuScenesDataModule:
    return NuScenesDataModule(str(root), fx.VERSION, cache_dir=str(tmp / "cache"), batch_size=8, **kw)


def test_cache_key_ignores_number_types_and_options_are_checked():
    assert ExtractionOptions(history_seconds=2, map_extent=(-20, 80, -50, 50)).key() == ExtractionOptions().key()
    assert ExtractionOptions(neighbour_radius=30).key() != ExtractionOptions().key()
    with pytest.raises(ValueError, match="map_extent"):
        ExtractionOptions(map_extent=(80, -20, -50, 50))
    with pytest.raises(ValueError, match="polyline_points"):
        ExtractionOptions(polyline_points=1)


def test_fixture_is_read_by_the_real_devkit(root, extractor):
    from nuscenes.map_expansion.map_api import NuScenesMap

    assert len(extractor.nusc.scene) == len(fx.SCENES) == 6
    per_scene = 3 * len(fx.PREDICTED_SAMPLES) + 1  # 3 vehicles at 4 samples + the late vehicle once
    for split in ("train", "train_val", "val"):
        assert len(split_tokens(str(root), split)) == 2 * per_scene
    m = NuScenesMap(str(root), "boston-seaport")
    assert len(m.lane) == 4 and len(m.lane_connector) == 2
    e1 = fx.token("boston-seaport", "E1")
    assert set(m.get_outgoing_lane_ids(e1)) == {fx.token("boston-seaport", "CE"), fx.token("boston-seaport", "CL")}


def _devkit_local(xy: np.ndarray) -> np.ndarray:
    """Our target frame (heading +x) → the devkit's agent frame (heading +y): (x, y) → (−y, x)."""
    return np.stack([-xy[:, 1], xy[:, 0]], -1)


def test_history_future_and_kinematics_match_the_devkit(root, extractor):
    tokens = split_tokens(str(root), "val")
    ds_tokens = [t for t in tokens if t.startswith(fx.token(fx._SPLITS["val"][0], "turner"))]
    helper = extractor.helper
    for tok in ds_tokens:
        inst, sample = tok.split("_")
        rec = extractor.extract(tok)
        past = helper.get_past_for_agent(inst, sample, 2, in_agent_frame=True)  # newest first
        np.testing.assert_allclose(_devkit_local(rec["agents_xy"][0][:-1][::-1]), past, atol=1e-4)
        future = helper.get_future_for_agent(inst, sample, 6, in_agent_frame=True)
        np.testing.assert_allclose(_devkit_local(rec["future"]), future, atol=1e-4)
        assert rec["future_mask"].all() and rec["agents_mask"][0].all()
    # features of a whole split, against the devkit's velocity and heading-change-rate helpers
    reader = CacheReader(_built(root, extractor, "val"))
    ds = NuScenesDataset(reader)
    feats = NUSCENES_AGENT_FEATURES
    for i in range(len(ds)):
        s = ds[i]
        inst, sample = s.sample_id.split("_")
        v = helper.get_velocity_for_agent(inst, sample)
        if not math.isnan(v):
            speed = float(s.target_history[-1, feats.index("vx") : feats.index("vy") + 1].norm())
            assert speed == pytest.approx(v, rel=1e-4)
        w = helper.get_heading_change_rate_for_agent(inst, sample)
        if not math.isnan(w):
            assert float(s.target_history[-1, feats.index("yaw_rate")]) == pytest.approx(w, abs=1e-4)
        assert float(s.target_history[-1, feats.index("heading_cos")]) == pytest.approx(1.0)
        assert s.domain == REGIONS.index(extractor.helper.get_map_name_from_sample_token(sample))


def _built(root: Path, extractor: NuScenesExtractor, split: str) -> Path:
    from causaltraj.data.nuscenes.cache import build_cache

    out = root / "built" / split
    if not out.is_dir():
        build_cache(
            str(root),
            fx.VERSION,
            split,
            split_tokens(str(root), split),
            extractor.options,
            out,
            progress=False,
            extractor=extractor,
        )
    return out


def test_lane_segments_flags_and_successor_edges(root, extractor):
    # the straight vehicle at sample 7 of the val onenorth scene: stop line and crossing ahead
    scene = fx._SPLITS["val"][0]
    tok = f"{fx.token(scene, 'straight')}_{fx.token(scene, 'sample', 7)}"
    rec = extractor.extract(tok)
    pts, mask = rec["map_points"], rec["map_mask"]
    assert pts.shape[1] == 20 and pts.shape[2] == len(MAP_FEATURES)
    f = {n: pts[..., i][mask] for i, n in enumerate(MAP_FEATURES)}
    x0, x1, y0, y1 = extractor.options.map_extent
    assert (f["x"] >= x0).all() and (f["x"] <= x1).all() and (f["y"] >= y0).all() and (f["y"] <= y1).all()
    np.testing.assert_allclose(np.hypot(f["tx"], f["ty"]), 1.0, atol=1e-5)
    # independent check of the flags: global positions of the poses against the fixture's rectangles
    origin, heading = rec["origin"], float(rec["heading"][0])
    c, s = math.cos(heading), math.sin(heading)
    gx = origin[0] + c * f["x"] - s * f["y"] - fx.BASES["singapore-onenorth"][0]
    gy = origin[1] + s * f["x"] + c * f["y"] - fx.BASES["singapore-onenorth"][1]
    inside = lambda a, b, c_, d: (gx >= a - 1e-6) & (gx <= b + 1e-6) & (gy >= c_ - 1e-6) & (gy <= d + 1e-6)
    np.testing.assert_array_equal(f["is_stop_line"] == 1, inside(98, 100, -2, 2))
    np.testing.assert_array_equal(f["is_crosswalk"] == 1, inside(103, 107, -3, 7))
    assert f["is_stop_line"].sum() > 0 and f["is_crosswalk"].sum() > 0
    # consecutive poses of a segment are about 1 m apart (the devkit spreads a lane's length evenly:
    # the 15.7 m arc of CL gets 17 poses, 0.98 m of arc apart)
    steps = np.linalg.norm(np.diff(pts[..., :2], axis=1), axis=-1)[mask[:, 1:]]
    assert ((steps > 0.97) & (steps < 1.0 + 1e-3)).all() and (np.abs(steps - 1) < 1e-3).mean() > 0.9
    # successor edges: E1's last segment → the first segments of CE and CL
    lanes = rec["lane_tokens"]
    t = lambda n: fx.token("singapore-onenorth", n)
    e1 = np.flatnonzero(lanes == t("E1"))
    starts = {n: np.flatnonzero(lanes == t(n))[0] for n in ("CE", "CL")}
    edges = {tuple(e) for e in rec["lane_edges"].tolist()}
    assert {(e1[-1], starts["CE"]), (e1[-1], starts["CL"])} <= edges
    assert all((a, a + 1) in edges for a in e1[:-1])  # the lane's own chain
    assert not any(lanes[a] == t("W1") and lanes[b] != t("W1") for a, b in edges)  # W1 has no successor


def test_short_past_is_masked_and_can_be_dropped(root, tmp_path):
    dm = _dm(root, tmp_path)
    dm.setup("test")
    ds = dm.datasets["test"]
    late = [i for i in range(len(ds)) if ds.token(i).startswith(fx.token(fx._SPLITS["val"][0], "late"))]
    assert len(late) == 1
    s = ds[late[0]]
    assert s.target_history_mask.tolist() == [False, False, True, True, True]
    assert (s.target_history[:2] == 0).all()
    dm5 = _dm(root, tmp_path, min_history_steps=5)
    dm5.setup("test")
    assert len(dm5.datasets["test"]) == len(ds) - 2 and dm5.datasets["test"].dropped_short_history == 2


def test_regions_filter_train_and_test(root, tmp_path):
    dm = _dm(root, tmp_path, regions=["boston-seaport"], test_regions=["singapore-onenorth"])
    dm.setup("fit")
    dm.setup("test")
    train = collate_samples([dm.datasets["train"][i] for i in range(len(dm.datasets["train"]))])
    test = collate_samples([dm.datasets["test"][i] for i in range(len(dm.datasets["test"]))])
    assert set(train.domain.tolist()) == {REGIONS.index("boston-seaport")}
    assert set(test.domain.tolist()) == {REGIONS.index("singapore-onenorth")}
    assert len(dm.datasets["train"]) == len(dm.datasets["test"]) == 13
    with pytest.raises(ValueError, match="not nuScenes regions"):
        _dm(root, tmp_path, regions=["singapore"])


def test_neighbours_bev_and_batch(root, tmp_path):
    dm = _dm(root, tmp_path, with_bev=True, max_neighbours=1, max_polylines=5)
    dm.setup("test")
    batch = next(iter(dm.test_dataloader()))
    assert batch.target_history.shape[1:] == (5, 9) and batch.future.shape[1:] == (12, 2)
    assert batch.neighbour_history.shape[1] == 1 and batch.map_polylines.shape[1] == 5
    assert batch.bev.shape[1:] == (6, 32, 32) and 0 <= float(batch.bev.min()) and float(batch.bev.max()) <= 1
    types = set(batch.neighbour_type[batch.neighbour_mask].tolist())
    assert types <= {int(AgentType.VEHICLE), int(AgentType.PEDESTRIAN)}  # the barrier is never an agent
    # contract layout: the devkit draws the target red (other vehicles yellow, people orange, objects
    # violet) with its faded past: its pixels sit on the centre rows, end at most ~4 m (its half length
    # plus the devkit's whole-pixel quantisation) ahead of column W/4 = the target's cell, and reach
    # behind it (smaller columns), never ahead of it
    r, g, b = batch.bev[:, 3], batch.bev[:, 4], batch.bev[:, 5]
    for i in range(batch.batch_size):
        red = ((r[i] > 0) & (g[i] == 0) & (b[i] == 0)).nonzero().float()
        assert len(red) > 0
        assert abs(float(red[:, 0].mean()) - 15.5) <= 1.5
        assert float(red[:, 1].max()) <= 12 and float(red[:, 1].min()) <= 8


def test_errors_missing_table_token_outside_split_malformed_token(root, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(root, broken, ignore=shutil.ignore_patterns("built", "cache"))
    (broken / fx.VERSION / "sample_annotation.json").unlink()
    dm = _dm(broken, tmp_path / "b")
    with pytest.raises(NuScenesDataError, match="table 'sample_annotation' is missing"):
        dm.setup("test")
    train_token = split_tokens(str(root), "train")[0]
    dm = _dm(root, tmp_path, tokens=[train_token])
    with pytest.raises(NuScenesDataError, match=r"not in the 'val' split.*" + train_token[:8]):
        dm.setup("test")
    ex = NuScenesExtractor(str(root), fx.VERSION, ExtractionOptions())
    with pytest.raises(NuScenesDataError, match="not '<instance_token>_<sample_token>'"):
        ex.extract("abc")
    inst = train_token.split("_")[0]
    other_sample = split_tokens(str(root), "val")[0].split("_")[1]
    with pytest.raises(NuScenesDataError, match="has no annotation in sample"):
        ex.extract(f"{inst}_{other_sample}")


def test_preprocess_command_writes_the_cache_training_reads(root, tmp_path, monkeypatch, capsys):
    from causaltraj.data.preprocess import main as preprocess

    reference = _reference_cache(root)  # single-process, in-process extraction of the val split
    out = tmp_path / "pre"
    source = ["--dataset", "nuscenes", "--dataroot", str(root), "--version", fx.VERSION, "--output", str(out)]
    assert preprocess([*source, "--workers", "2", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "samples/s" in text and "estimated" in text
    folders = sorted(p.name for p in (out / fx.VERSION).iterdir())
    assert len(folders) == 3 and not any(f.startswith(".") for f in folders)  # no temporary folder left
    assert all((out / fx.VERSION / f / "meta.json").is_file() for f in folders)
    assert preprocess([*source, "--splits", "val", "--overwrite", "--no-progress"]) == 0
    assert sorted(p.name for p in (out / fx.VERSION).iterdir()) == folders  # replaced in place, nothing left over
    # training reads only the cache: the devkit must not be opened again
    import causaltraj.data.nuscenes.extract as extract_mod

    monkeypatch.setattr(
        extract_mod.NuScenesExtractor,
        "__init__",
        lambda *a, **k: (_ for _ in ()).throw(AssertionError("devkit opened")),
    )
    dm = NuScenesDataModule(str(root), fx.VERSION, cache_dir=str(out), build_cache=False, batch_size=4)
    dm.setup("fit")
    assert len(dm.datasets["train"]) == 26
    # same records as an in-process single-worker extraction
    ref = CacheReader(reference)
    got = CacheReader(cache_path(out, fx.VERSION, "val", ExtractionOptions(), dataroot=root))
    assert got.tokens == ref.tokens
    for key in ("agents_xy", "future", "map_points", "lane_edges"):
        np.testing.assert_array_equal(got.arrays[key], ref.arrays[key])
    missing = NuScenesDataModule(str(root), fx.VERSION, cache_dir=str(tmp_path / "none"), build_cache=False)
    with pytest.raises(FileNotFoundError, match="causaltraj preprocess --dataset nuscenes"):
        missing.setup("test")
    # a --limit trial run writes beside, never in place of, the cache that training reads
    monkeypatch.undo()
    trial = tmp_path / "trial"
    assert (
        preprocess(
            [
                "--dataset",
                "nuscenes",
                "--dataroot",
                str(root),
                "--version",
                fx.VERSION,
                "--output",
                str(trial),
                "--splits",
                "val",
                "--limit",
                "3",
                "--no-progress",
            ]
        )
        == 0
    )
    assert not (cache_path(trial, fx.VERSION, "val", ExtractionOptions(), dataroot=root) / "meta.json").exists()
    limited = cache_path(trial, fx.VERSION, "val", ExtractionOptions(), dataroot=root)
    assert len(CacheReader(limited.with_name(limited.name + "-first3"))) == 3


def _reference_cache(root: Path) -> Path:
    from causaltraj.data.nuscenes.cache import build_cache

    out = root / "built" / "reference_val"
    if not out.is_dir():
        opts = ExtractionOptions()
        build_cache(str(root), fx.VERSION, "val", split_tokens(str(root), "val"), opts, out, progress=False)
    return out


# ---------------------------------------------------------------------------------------------- parity
def _devkit_metrics(root: Path, submission: Path) -> dict[str, list[float]]:
    from nuscenes import NuScenes
    from nuscenes.eval.prediction.compute_metrics import compute_metrics
    from nuscenes.eval.prediction.config import PredictionConfig
    from nuscenes.eval.prediction.metrics import MinADEK, MinFDEK, MissRateTopK, RowMean
    from nuscenes.prediction import PredictHelper

    helper = PredictHelper(NuScenes(fx.VERSION, str(root), verbose=False))
    ks = [1, 5, 10]
    config = PredictionConfig(
        [MinADEK(ks, [RowMean()]), MinFDEK(ks, [RowMean()]), MissRateTopK(ks, [RowMean()], tolerance=2)], seconds=6
    )
    res = compute_metrics(json.loads(submission.read_text()), helper, config)
    return {
        name: res[key]["RowMean"]
        for name, key in (("MinADEK", "MinADEK"), ("MinFDEK", "MinFDEK"), ("MissRateTopK", "MissRateTopK_2"))
    }


@pytest.mark.parametrize("num_modes", [12, 30])
def test_metrics_equal_devkit_compute_metrics(root, tmp_path, num_modes):
    from causaltraj.eval.nuscenes_submission import to_devkit_predictions, write_submission
    from causaltraj.metrics import MinADE, MinFDE, MissRate

    dm = _dm(root, tmp_path)
    dm.setup("test")
    ds = dm.datasets["test"]
    batch = collate_samples([ds[i] for i in range(len(ds))], require_future=True)
    g = torch.Generator().manual_seed(num_modes)
    b = batch.batch_size
    # modes around the truth at different distances, so that top-k and misses both matter
    traj = (
        batch.future[:, None]
        + torch.randn(b, num_modes, 12, 2, generator=g).cumsum(2)
        * torch.linspace(0.1, 1.5, num_modes)[None, :, None, None]
    )
    logits = torch.randn(b, num_modes, generator=g)
    probs = logits.softmax(-1)
    preds = to_devkit_predictions(batch.sample_ids, batch.to_global(traj), probs)
    assert all(p.number_of_modes == min(num_modes, 25) for p in preds)
    path = write_submission(preds, tmp_path / "submission.json")
    devkit = _devkit_metrics(root, path)
    # a test that can fail: ranking matters (k = 1 vs 10) and the miss rate is neither 0 nor 1
    assert devkit["MinADEK"][0] > devkit["MinADEK"][2] and 0 < devkit["MissRateTopK"][0] < 1
    if num_modes > 25:  # the writer kept the 25 most probable modes: score the same ones
        top = probs.topk(25, -1).indices
        traj = traj.gather(1, top[:, :, None, None].expand(-1, -1, 12, 2))
        probs = probs.gather(1, top)
    for j, k in enumerate([1, 5, 10]):
        ours = {"MinADEK": MinADE(k=k), "MinFDEK": MinFDE(k=k), "MissRateTopK": MissRate(k=k, threshold=2.0)}
        for name, metric in ours.items():
            metric.update(traj, batch.future, batch.future_mask, probs)
            assert float(metric.compute()) == pytest.approx(devkit[name][j], abs=1e-5), (name, k)


def test_causaltraj_predict_writes_a_devkit_submission(root, tmp_path, monkeypatch):
    from causaltraj.cli import main

    monkeypatch.chdir(tmp_path)
    config = Path(__file__).resolve().parents[3] / "configs" / "nuscenes" / "cv.yaml"
    assert main(["predict", "--config", str(config), *fx.cli_overrides(tmp_path / "fx")]) == 0
    path = tmp_path / "runs" / "nuscenes" / "cv" / "version_0" / "submission.json"
    sub = json.loads(path.read_text())
    assert len(sub) == 26 and set(sub[0]) == {"instance", "sample", "prediction", "probabilities"}
    assert np.array(sub[0]["prediction"]).shape == (1, 12, 2) and sub[0]["probabilities"] == [1.0]
    devkit = _devkit_metrics(tmp_path / "fx", path)
    assert 0 < devkit["MinADEK"][0] < 5  # constant velocity on smooth fixture tracks
    assert main(["test", "--config", str(config), *fx.cli_overrides(tmp_path / "fx")]) == 0
