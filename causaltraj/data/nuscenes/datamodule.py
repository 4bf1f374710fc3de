"""nuScenes prediction challenge: dataset over the preprocessing cache and its datamodule.

Data flow: ``nuscenes-devkit`` (tables, ``PredictHelper``, ``NuScenesMap``, rasterizers) →
:class:`~causaltraj.data.nuscenes.extract.NuScenesExtractor` → one cache file per split
(:mod:`causaltraj.data.nuscenes.cache`, built by ``causaltraj preprocess --dataset nuscenes`` or, when
missing, by the datamodule itself) → :class:`NuScenesDataset` → :class:`TrajectorySample`.

Splits: the official prediction-challenge split (``get_prediction_challenge_split``): ``train``
(training scenes after the first 200), ``train_val`` (the first 200 training scenes, for model
selection) and ``val`` (the challenge's test split, as in PGP). Defaults: fit on ``train``, validate on
``train_val``, test and predict on ``val``.

Samples (one per challenge token ``<instance>_<sample>``):

* history: 2 s past + the current sample at 2 Hz (T_h = 5), future 6 s (T_f = 12), target frame at
  the current annotation (its position; its box yaw as heading, +x);
* agent features :data:`NUSCENES_AGENT_FEATURES` (F_a = 9): x, y, vx, vy, ax, ay (backward
  differences, :func:`agent_features_from_positions`, dt = 0.5 s), ``heading_cos``, ``heading_sin``
  (box yaw relative to the target frame) and ``yaw_rate`` (rad/s, wrapped backward difference of the
  box yaw; 0 where a step or its predecessor is missing) — note that :class:`RandomMirror` does not
  negate ``yaw_rate`` (mirroring left-hand into right-hand traffic is not a nuScenes augmentation);
* neighbours: vehicles, cyclists and pedestrians annotated at the current sample within
  ``neighbour_radius`` m, nearest ``max_neighbours`` kept;
* map: lane / lane-connector segments (≤ 20 poses at 1 m) inside ``map_extent``, point features
  :data:`~causaltraj.data.nuscenes.map.MAP_FEATURES`; successor edges stay in the cache
  (:meth:`NuScenesDataset.lane_graph`);
* ``bev`` (``with_bev``): the devkit's rasters, :data:`~causaltraj.data.nuscenes.extract.BEV_LAYERS`,
  scaled to [0, 1];
* ``domain``: index of the log's location in :data:`REGIONS`; ``regions`` keeps only those regions
  (``test_regions`` overrides it for val/test/predict: train on Boston, test on Singapore);
* a target with less than 2 s of past keeps masked steps (the challenge scores it too); with
  ``min_history_steps`` > 1 such samples are dropped (the number is logged);
* ``sample_id`` is the challenge token itself, which the submission writer needs.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from lightning.pytorch.utilities import rank_zero_info
from torch.utils.data import Dataset

from causaltraj.data.batch import AGENT_FEATURES, TrajectorySample, agent_features_from_positions
from causaltraj.data.cached_sample import sample_from_record
from causaltraj.data.datamodule import Split, TrajectoryDataModule
from causaltraj.data.nuscenes.cache import CacheReader, build_cache, cache_path
from causaltraj.data.nuscenes.extract import (
    BEV_LAYERS,
    DT,
    REGIONS,
    SPLITS,
    ExtractionOptions,
    NuScenesDataError,
    NuScenesExtractor,
    check_layout,
    split_tokens,
)
from causaltraj.data.nuscenes.map import MAP_FEATURES

NUSCENES_AGENT_FEATURES: tuple[str, ...] = AGENT_FEATURES + ("heading_cos", "heading_sin", "yaw_rate")


def _yaw_rate(yaw: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Wrapped backward difference of ``yaw`` (… × T, rad) / DT where both steps are valid, else 0."""
    d = torch.zeros_like(yaw)
    diff = yaw[..., 1:] - yaw[..., :-1]
    d[..., 1:] = torch.atan2(torch.sin(diff), torch.cos(diff)) / DT
    both = torch.zeros_like(mask)
    both[..., 1:] = mask[..., 1:] & mask[..., :-1]
    return d * both


class NuScenesDataset(Dataset):
    """Samples of one cache file (module docstring).

    Args:
        reader: the split's :class:`CacheReader`.
        regions: keep only samples of these region names (``None``: all).
        tokens: keep only these challenge tokens, in this order (each must be in the split).
        max_neighbours: nearest neighbours kept (by current distance); ``None`` keeps all in the radius.
        max_polylines: nearest map segments kept (by their closest pose); ``None`` keeps all in the extent.
        min_history_steps: drop targets observed at fewer history steps (1 keeps every target).
        with_bev: give the raster (the cache must have been built with one).
        with_future: give the ground truth (``False`` for prediction).
    """

    agent_features = NUSCENES_AGENT_FEATURES
    map_features = MAP_FEATURES

    def __init__(
        self,
        reader: CacheReader,
        regions: Sequence[str] | None = None,
        tokens: Sequence[str] | None = None,
        max_neighbours: int | None = None,
        max_polylines: int | None = None,
        min_history_steps: int = 1,
        with_bev: bool = False,
        with_future: bool = True,
    ) -> None:
        self.reader, self.max_neighbours, self.max_polylines = reader, max_neighbours, max_polylines
        self.with_bev, self.with_future = with_bev, with_future
        if with_bev and "bev" not in reader.arrays:
            raise NuScenesDataError(f"nuScenes cache {reader.path} has no BEV raster: build it with with_bev: true")
        split = reader.meta.get("split")
        if tokens is not None:
            where = {t: i for i, t in enumerate(reader.tokens)}
            missing = [t for t in tokens if t not in where]
            if missing:
                raise NuScenesDataError(
                    f"nuScenes: {len(missing)} token(s) are not in the {split!r} split, e.g. "
                    f"{missing[0]!r} (cache {reader.path})"
                )
            index = np.array([where[t] for t in tokens], dtype=np.int64)
        else:
            index = np.arange(len(reader))
        keep = np.ones(len(index), dtype=bool)
        if regions is not None:
            bad = [r for r in regions if r not in REGIONS]
            if bad:
                raise NuScenesDataError(f"nuScenes: unknown regions {bad}; expected names from {REGIONS}")
            keep &= np.isin(reader.arrays["region"][index, 0], [REGIONS.index(r) for r in regions])
        offsets = reader.arrays["agents_mask__offsets"]
        observed = reader.arrays["agents_mask"][offsets[:-1]].sum(-1)  # the target's observed steps
        short = observed[index] < min_history_steps
        self.dropped_short_history = int((short & keep).sum())
        self.index = index[keep & ~short]

    def __len__(self) -> int:
        return len(self.index)

    def token(self, i: int) -> str:
        return self.reader.tokens[int(self.index[i])]

    def lane_graph(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Successor edges (E × 2 segment indices) and lane token per segment of sample ``i``."""
        return self.reader.lane_graph(int(self.index[i]))

    def __getitem__(self, i: int) -> TrajectorySample:
        rec = self.reader[int(self.index[i])]
        xy = torch.from_numpy(rec["agents_xy"]).double()
        mask = torch.from_numpy(rec["agents_mask"])
        yaw = torch.from_numpy(rec["agents_yaw"]).double()
        kin = agent_features_from_positions(xy, mask, DT)
        extra = torch.stack([torch.cos(yaw), torch.sin(yaw), _yaw_rate(yaw, mask)], -1) * mask.unsqueeze(-1)
        feats = torch.cat([kin, extra], -1).float()
        types = torch.from_numpy(rec["agents_type"])
        rows = torch.arange(1, len(types))
        if self.max_neighbours is not None and len(rows) > self.max_neighbours:
            dist = xy[1:, -1].norm(dim=-1).masked_fill(~mask[1:, -1], float("inf"))
            rows = rows[dist.topk(self.max_neighbours, largest=False).indices.sort().values]
        return sample_from_record(
            rec, feats, mask, types, rows, int(rec["region"][0]), self.max_polylines, self.with_future, self.with_bev
        )


class NuScenesDataModule(TrajectoryDataModule):
    """nuScenes prediction challenge through nuscenes-devkit (module docstring).

    Args:
        dataroot: the nuScenes folder (holds ``<version>/`` and ``maps/``).
        version: table version (``v1.0-trainval``; ``v1.0-mini`` has only the ``mini_*`` splits).
        cache_dir: where the preprocessing caches live (``<cache_dir>/<version>/<split>-<key>/``).
        build_cache: extract a missing cache in-process (else: error naming the preprocess command).
        preprocess_workers: worker processes when the datamodule builds a cache.
        train_split, val_split, test_split, predict_split: challenge splits of each stage.
        regions: keep only these regions (``singapore-onenorth``, ``singapore-queenstown``,
            ``singapore-hollandvillage``, ``boston-seaport``); ``None`` keeps all.
        test_regions: regions of val/test/predict when they differ from ``regions``.
        tokens: for test/predict only, a subset of the split's tokens (each must be in the split).
        history_seconds, future_seconds: 2 and 6 in the challenge.
        neighbour_radius: m around the target at the current sample.
        max_neighbours: nearest neighbours kept per sample (``None``: all within the radius).
        map_extent: (x_min, x_max, y_min, y_max) m of the target frame (x ahead, y left); PGP's
            [-50, 50, -20, 80] in its heading-up frame is the default (-20, 80, -50, 50) here.
        map_resolution: m between lane poses; polyline_points: poses per segment (≤ 20, PGP);
        max_polylines: nearest segments kept per sample when loading (``None``: all in the extent;
            the cache always holds all, with their successor edges).
        with_bev: add the devkit rasters; bev_resolution (m/px) and bev_extent (ahead, behind, left,
            right m) size them: the default 1 m × (24, 8, 16, 16) is 32 × 32 with the target at a
            quarter of the width, as :class:`RandomRotation` expects.
        min_history_steps: drop targets seen at fewer of the T_h history steps (1: keep all).
    """

    agent_features = NUSCENES_AGENT_FEATURES
    map_features = MAP_FEATURES
    bev_channels = BEV_LAYERS
    domain_names = REGIONS
    dt = DT

    def __init__(
        self,
        dataroot: str = "data/nuscenes",
        version: str = "v1.0-trainval",
        cache_dir: str = "runs/nuscenes/cache",
        build_cache: bool = True,
        preprocess_workers: int = 1,
        train_split: str = "train",
        val_split: str = "train_val",
        test_split: str = "val",
        predict_split: str = "val",
        regions: list[str] | None = None,
        test_regions: list[str] | None = None,
        tokens: list[str] | None = None,
        history_seconds: float = 2.0,
        future_seconds: float = 6.0,
        neighbour_radius: float = 50.0,
        max_neighbours: int | None = None,
        map_extent: tuple[float, float, float, float] = (-20.0, 80.0, -50.0, 50.0),
        map_resolution: float = 1.0,
        polyline_points: int = 20,
        max_polylines: int | None = None,
        with_bev: bool = False,
        bev_resolution: float = 1.0,
        bev_extent: tuple[float, float, float, float] = (24.0, 8.0, 16.0, 16.0),
        min_history_steps: int = 1,
        batch_size: int = 64,
        **kwargs: Any,
    ) -> None:
        super().__init__(batch_size=batch_size, **kwargs)
        for name, split in (
            ("train_split", train_split),
            ("val_split", val_split),
            ("test_split", test_split),
            ("predict_split", predict_split),
        ):
            if split not in SPLITS:
                raise ValueError(f"NuScenesDataModule: {name} {split!r} is not one of {SPLITS}")
        for name, value in (("regions", regions), ("test_regions", test_regions)):
            bad = [r for r in value or [] if r not in REGIONS]
            if bad:
                raise ValueError(f"NuScenesDataModule: {name} {bad} are not nuScenes regions {REGIONS}")
        self.dataroot, self.version, self.cache_dir = str(dataroot), version, Path(cache_dir)
        self.build_missing, self.preprocess_workers = build_cache, preprocess_workers
        self.splits = {"train": train_split, "val": val_split, "test": test_split, "predict": predict_split}
        self.regions, self.test_regions, self.tokens = regions, test_regions, tokens
        self.max_neighbours, self.min_history_steps, self.with_bev = max_neighbours, min_history_steps, with_bev
        self.max_polylines = max_polylines
        self.options = ExtractionOptions(
            history_seconds=history_seconds,
            future_seconds=future_seconds,
            neighbour_radius=neighbour_radius,
            map_extent=tuple(float(v) for v in map_extent),
            map_resolution=map_resolution,
            polyline_points=polyline_points,
            bev=(bev_resolution, *(float(v) for v in bev_extent)) if with_bev else None,
        )
        self._extractor: NuScenesExtractor | None = None  # opened once when caches are built here

    def cache_file(self, split: Split) -> Path:
        return cache_path(self.cache_dir, self.version, self.splits[split], self.options, dataroot=self.dataroot)

    def _reader(self, split: Split) -> CacheReader:
        path = self.cache_file(split)
        if not (path / "meta.json").is_file():
            name = self.splits[split]
            if not self.build_missing:
                raise FileNotFoundError(
                    f"NuScenesDataModule: no cache {path} for split {name!r}; run `causaltraj preprocess --dataset "
                    f"nuscenes --dataroot {self.dataroot} --version {self.version} --output {self.cache_dir} "
                    f"--splits {name}` with the same options, or set data.build_cache: true"
                )
            check_layout(self.dataroot, self.version)
            tokens = split_tokens(self.dataroot, name)
            if not tokens:
                raise NuScenesDataError(
                    f"nuScenes: split {name!r} has no token in {self.dataroot} (maps/prediction/prediction_scenes.json)"
                )
            if self._extractor is None:
                self._extractor = NuScenesExtractor(self.dataroot, self.version, self.options)
            stats = build_cache(
                self.dataroot,
                self.version,
                name,
                tokens,
                self.options,
                path,
                workers=self.preprocess_workers,
                progress=False,
                extractor=self._extractor,
            )
            rank_zero_info(
                f"nuscenes {name}: cached {stats['samples']} samples at {stats['samples_per_s']:.1f} "
                f"samples/s -> {path}"
            )
        return CacheReader(path)

    def build_dataset(self, split: Split) -> NuScenesDataset:
        start = time.perf_counter()
        regions = self.regions if split == "train" or self.test_regions is None else self.test_regions
        tokens = self.tokens if split in ("test", "predict") else None
        ds = NuScenesDataset(
            self._reader(split),
            regions=regions,
            tokens=tokens,
            max_neighbours=self.max_neighbours,
            max_polylines=self.max_polylines,
            min_history_steps=self.min_history_steps,
            with_bev=self.with_bev,
            with_future=split != "predict",
        )
        rank_zero_info(
            f"nuscenes {split} ({self.splits[split]}, regions {regions or 'all'}): {len(ds)} samples"
            f"{f', {ds.dropped_short_history} dropped for short history' if ds.dropped_short_history else ''}"
            f" in {time.perf_counter() - start:.1f} s"
        )
        return ds
