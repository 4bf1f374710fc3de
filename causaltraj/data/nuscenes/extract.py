"""Per-agent records of the nuScenes prediction challenge, read with nuscenes-devkit.

:class:`NuScenesExtractor` opens a database once (``NuScenes``, ``PredictHelper``, one ``NuScenesMap`` +
:class:`~causaltraj.data.nuscenes.map.LaneIndex` per location, optionally the devkit's
``StaticLayerRasterizer`` and ``AgentBoxesWithFadedHistory``) and turns one challenge token
``"<instance_token>_<sample_token>"`` into a record of numpy arrays (:meth:`NuScenesExtractor.extract`):

* ``agents_xy`` A × T_h × 2 float32 (m, target frame, oldest step first; row 0 = the target, then the
  neighbours), ``agents_yaw`` A × T_h (rad, relative to the target frame), ``agents_mask`` A × T_h
  bool, ``agents_type`` A int64 (:class:`~causaltraj.data.batch.AgentType`). T_h = 2·history_seconds + 1
  steps at 2 Hz, the last one the current sample. Past annotations are placed on the 0.5 s grid by
  their sample timestamps, so a missing annotation is a masked step, never a shifted one.
* ``future`` T_f × 2, ``future_mask`` T_f (``PredictHelper.get_future_for_agent``, T_f = 2·future_seconds).
* ``origin`` 2 (global m), ``heading`` 1 (rad, ``quaternion_yaw`` of the annotation): the target frame.
* ``region`` 1 int64: index in :data:`REGIONS` of the sample's log location.
* map: ``map_points`` S × P × F_m, ``map_mask`` S × P, ``map_lane`` S, ``lane_edges`` E × 2 (segment
  successor edges), ``lane_tokens`` S (str: the lane token of each segment) — see :mod:`nuscenes_map`.
* ``bev`` C × H × W uint8 when rasters are on: the devkit's static-layer image (3 channels) and its
  faded agent boxes (3 channels), turned from the devkit's "heading up" image to the contract's layout
  (column index grows ahead, +x; row index grows to the left, +y; see :mod:`causaltraj.data.bev`).

Targets with less than ``history_seconds`` of past (the agent appeared recently) keep their masked
steps (the challenge scores them too); :class:`~causaltraj.data.nuscenes.datamodule.NuScenesDataModule` can drop
them with ``min_history_steps``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from causaltraj.data.batch import AgentType
from causaltraj.data.check import NUSCENES_TABLES, DataNotFoundError, data_not_found
from causaltraj.data.nuscenes.map import LaneIndex
from causaltraj.data.nuscenes.options import SPLITS, ExtractionOptions

#: nuScenes locations; a sample's ``domain`` is its location's index here
REGIONS: tuple[str, ...] = ("singapore-onenorth", "singapore-queenstown", "singapore-hollandvillage", "boston-seaport")
#: the 13 tables ``NuScenes`` loads (named once, in the torch-free layout check)
TABLES: tuple[str, ...] = NUSCENES_TABLES
DT = 0.5  # s between nuScenes samples (2 Hz)
BEV_LAYERS: tuple[str, ...] = ("map_r", "map_g", "map_b", "agents_r", "agents_g", "agents_b")


class NuScenesDataError(ValueError):
    """The database or a requested token breaks an expectation; the message names file or token."""


class NuScenesLayoutError(NuScenesDataError, DataNotFoundError):
    """The dataroot lacks a file of the nuScenes layout (short error: what, the layout, the page)."""


def check_layout(dataroot: str, version: str) -> None:
    """Raise :class:`NuScenesDataError` naming the first missing file of the nuScenes layout."""
    table_root = os.path.join(dataroot, version)
    if not os.path.isdir(table_root):
        raise data_not_found(
            "nuscenes",
            f"no table folder {table_root} (dataroot {dataroot!r}, version {version!r}); "
            f"point --data.dataroot at the folder that holds {version}/",
            NuScenesLayoutError,
        )
    for name in TABLES:
        path = os.path.join(table_root, f"{name}.json")
        if not os.path.isfile(path):
            raise data_not_found(
                "nuscenes",
                f"table {name!r} is missing: {path} does not exist (every one of {', '.join(TABLES)} is needed)",
                NuScenesLayoutError,
            )
    path = os.path.join(dataroot, "maps", "prediction", "prediction_scenes.json")
    if not os.path.isfile(path):
        raise data_not_found(
            "nuscenes",
            f"{path} does not exist (the prediction challenge split comes with the map expansion download)",
            NuScenesLayoutError,
        )


def split_tokens(dataroot: str, split: str) -> list[str]:
    """The challenge tokens of ``split`` (``get_prediction_challenge_split``)."""
    from nuscenes.eval.prediction.splits import get_prediction_challenge_split

    if split not in SPLITS:
        raise NuScenesDataError(f"nuScenes: unknown prediction split {split!r}; expected one of {SPLITS}")
    return get_prediction_challenge_split(split, dataroot=dataroot)


def _category_type(name: str) -> int:
    if name.startswith(("vehicle.bicycle", "vehicle.motorcycle")):
        return int(AgentType.CYCLIST)
    if name.startswith("vehicle."):
        return int(AgentType.VEHICLE)
    if name.startswith("human.pedestrian"):
        return int(AgentType.PEDESTRIAN)
    return -1  # barriers, cones, animals, debris: not agents


def _unreadable_table(dataroot: str, version: str) -> str:
    """The first table of ``<dataroot>/<version>/`` that does not parse (only called after a failure,
    so the good path never reads the tables twice)."""
    for path in sorted(Path(dataroot, version).glob("*.json")):
        try:
            json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
            return str(path)
    return f"a table under {Path(dataroot, version)}"


class NuScenesExtractor:
    """Opens the devkit objects of one database and extracts records (module docstring).

    Args:
        dataroot: folder holding ``<version>/`` and ``maps/``.
        version: table version, e.g. ``v1.0-trainval`` or ``v1.0-mini``.
        options: :class:`ExtractionOptions`.
    """

    def __init__(self, dataroot: str, version: str, options: ExtractionOptions) -> None:
        from nuscenes import NuScenes
        from nuscenes.map_expansion.map_api import NuScenesMap
        from nuscenes.prediction import PredictHelper

        check_layout(dataroot, version)
        self.dataroot, self.version, self.options = dataroot, version, options
        try:
            self.nusc = NuScenes(version=version, dataroot=dataroot, verbose=False)
        except json.JSONDecodeError as err:
            raise NuScenesDataError(
                f"nuScenes: {_unreadable_table(dataroot, version)} is not valid JSON (truncated or damaged?): {err}"
            ) from err
        self.helper = PredictHelper(self.nusc)
        locations = sorted({log["location"] for log in self.nusc.log})
        unknown = [loc for loc in locations if loc not in REGIONS]
        if unknown:
            raise NuScenesDataError(f"nuScenes: log locations {unknown} are not nuScenes regions {REGIONS}")
        self.maps, self.lanes = {}, {}
        for loc in locations:
            path = os.path.join(dataroot, "maps", "expansion", f"{loc}.json")
            if not os.path.isfile(path):
                raise NuScenesDataError(f"nuScenes: map expansion {path} is missing (needed by the logs in {loc})")
            self.maps[loc] = NuScenesMap(dataroot=dataroot, map_name=loc)
            self.lanes[loc] = LaneIndex(self.maps[loc], options.map_resolution)
        self.static = self.agents_raster = None
        if options.bev is not None:
            from nuscenes.prediction.input_representation.agents import AgentBoxesWithFadedHistory
            from nuscenes.prediction.input_representation.static_layers import StaticLayerRasterizer

            res, ahead, behind, left, right = options.bev
            kw = {
                "resolution": res,
                "meters_ahead": ahead,
                "meters_behind": behind,
                "meters_left": left,
                "meters_right": right,
            }
            # the devkit's rasterizer opens all four maps itself (it draws lanes and drivable area)
            self.static = StaticLayerRasterizer(self.helper, **kw)
            self.agents_raster = AgentBoxesWithFadedHistory(
                self.helper, seconds_of_history=options.history_seconds, **kw
            )

    @property
    def history_steps(self) -> int:
        return round(self.options.history_seconds / DT) + 1

    @property
    def future_steps(self) -> int:
        return round(self.options.future_seconds / DT)

    def parse_token(self, tok: str) -> tuple[str, str]:
        """``"<instance>_<sample>"`` → (instance, sample); :class:`NuScenesDataError` when malformed or
        the instance is not annotated in that sample of this database."""
        parts = tok.split("_")
        if len(parts) != 2 or not all(parts):
            raise NuScenesDataError(f"nuScenes: token {tok!r} is not '<instance_token>_<sample_token>'")
        inst, sample = parts
        if (sample, inst) not in self.helper.inst_sample_to_ann:
            raise NuScenesDataError(
                f"nuScenes: token {tok!r}: instance {inst} has no annotation in sample "
                f"{sample} of {self.version} at {self.dataroot}"
            )
        return inst, sample

    def _positions(self, records_by_agent: Sequence[Sequence[dict]], t_now: int) -> tuple[np.ndarray, ...]:
        """Scatter annotation records (any order) onto the history grid: xy A × T_h × 2 (global),
        yaw A × T_h, mask A × T_h."""
        from nuscenes.eval.common.utils import quaternion_yaw
        from pyquaternion import Quaternion

        t_h = self.history_steps
        rows = [(a, r) for a, recs in enumerate(records_by_agent) for r in recs]
        agent = np.array([a for a, _ in rows], dtype=np.int64)
        ts = np.array([self.nusc.get("sample", r["sample_token"])["timestamp"] for _, r in rows], dtype=np.int64)
        xy_flat = np.array([r["translation"][:2] for _, r in rows], dtype=np.float64).reshape(-1, 2)
        yaw_flat = np.array([quaternion_yaw(Quaternion(r["rotation"])) for _, r in rows], dtype=np.float64)
        back = np.rint((t_now - ts) / (DT * 1e6)).astype(np.int64)
        ok = (back >= 0) & (back < t_h)
        step = t_h - 1 - back[ok]
        n = len(records_by_agent)
        xy = np.zeros((n, t_h, 2))
        yaw = np.zeros((n, t_h))
        mask = np.zeros((n, t_h), dtype=bool)
        xy[agent[ok], step], yaw[agent[ok], step], mask[agent[ok], step] = xy_flat[ok], yaw_flat[ok], True
        return xy, yaw, mask

    def extract(self, tok: str) -> dict[str, np.ndarray]:
        """The record of one challenge token (module docstring)."""
        from nuscenes.eval.common.utils import quaternion_yaw
        from pyquaternion import Quaternion

        o = self.options
        inst, sample_token = self.parse_token(tok)
        sample = self.nusc.get("sample", sample_token)
        t_now = sample["timestamp"]
        ann = self.helper.get_sample_annotation(inst, sample_token)
        origin = np.array(ann["translation"][:2], dtype=np.float64)
        heading = float(quaternion_yaw(Quaternion(ann["rotation"])))
        location = self.helper.get_map_name_from_sample_token(sample_token)
        seconds = o.history_seconds
        # neighbours: vehicles / pedestrians / cyclists annotated now, within the radius
        current = [self.nusc.get("sample_annotation", a) for a in sample["anns"]]
        others = [a for a in current if a["instance_token"] != inst and _category_type(a["category_name"]) >= 0]
        if others:
            pos = np.array([a["translation"][:2] for a in others])
            near = np.hypot(*(pos - origin).T) <= o.neighbour_radius
            others = [a for a, k in zip(others, near) if k]
        agents = [ann] + others
        records = [
            [a]
            + self.helper.get_past_for_agent(
                a["instance_token"], sample_token, seconds, in_agent_frame=False, just_xy=False
            )
            for a in agents
        ]
        xy, yaw, mask = self._positions(records, t_now)
        c, s = np.cos(heading), np.sin(heading)
        d = xy - origin
        local = np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1) * mask[..., None]
        rel_yaw = np.angle(np.exp(1j * (yaw - heading))) * mask
        fut_global = self.helper.get_future_for_agent(inst, sample_token, o.future_seconds, in_agent_frame=False)
        t_f = self.future_steps
        future = np.zeros((t_f, 2))
        future_mask = np.zeros(t_f, dtype=bool)
        n_f = min(len(fut_global), t_f)
        if n_f:
            fd = np.asarray(fut_global[:n_f], dtype=np.float64) - origin
            future[:n_f] = np.stack([c * fd[:, 0] + s * fd[:, 1], -s * fd[:, 0] + c * fd[:, 1]], -1)
            future_mask[:n_f] = True
        lanes = self.lanes[location].around(origin, heading, o.map_extent, o.polyline_points)
        rec: dict[str, np.ndarray] = {
            "token": np.array(tok),
            "agents_xy": local.astype(np.float32),
            "agents_yaw": rel_yaw.astype(np.float32),
            "agents_mask": mask,
            "agents_type": np.array([_category_type(a["category_name"]) for a in agents], dtype=np.int64),
            "future": future.astype(np.float32),
            "future_mask": future_mask,
            "origin": origin,
            "heading": np.array([heading]),
            "region": np.array([REGIONS.index(location)], dtype=np.int64),
            "map_points": lanes.points,
            "map_mask": lanes.mask,
            "map_lane": lanes.lane,
            "lane_edges": lanes.edges,
            "lane_tokens": lanes.lane_tokens[lanes.lane].astype(str),
        }
        if self.static is not None:
            images = [
                self.static.make_representation(inst, sample_token),
                self.agents_raster.make_representation(inst, sample_token),
            ]
            # devkit image: row 0 ahead, column 0 to the left → contract: [c, row (+y), column (+x)]
            rec["bev"] = np.ascontiguousarray(np.flip(np.concatenate(images, -1), (0, 1)).transpose(2, 1, 0))
        return rec
