"""Argoverse 2 samples from a cache folder: :class:`Argoverse2Dataset` → :class:`TrajectorySample`.

Per sample (see :mod:`~causaltraj.data.argoverse2.extract` for what the cache holds):

* ``target_history`` T_h = 50 × 8 (:data:`ARGOVERSE2_AGENT_FEATURES`): x, y (m, target frame), vx, vy
  (m/s), ax, ay (m/s², backward differences at dt = 0.1 s, :func:`agent_features_from_positions`),
  ``heading_cos``, ``heading_sin`` (box heading relative to the target frame); 0 at unobserved steps;
* neighbours N_a × 50 × 8 with ``neighbour_type`` the :class:`AgentType` of their av2 object type
  (vehicle, bus → vehicle; pedestrian; cyclist, motorcyclist → cyclist; static, background,
  construction, riderless bicycle, unknown → other); :meth:`Argoverse2Dataset.object_types` gives
  the av2 types themselves;
* ``map_polylines`` N_m × P × 15 (:data:`~causaltraj.data.argoverse2.options.MAP_FEATURES`); successor
  edges via :meth:`Argoverse2Dataset.lane_graph`;
* ``bev`` 3 × H × W in [0, 1] (``with_bev``), ``future`` 60 × 2 (absent for the test split and predict);
* ``domain``: the city's index in :data:`~causaltraj.data.argoverse2.options.CITIES`;
  ``sample_id``: ``"<scenario_id>/<track_id>"``.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from causaltraj.data.argoverse2.cache import Argoverse2Cache
from causaltraj.data.argoverse2.options import DT, MAP_FEATURES, OBJECT_TO_AGENT_TYPE, OBJECT_TYPES
from causaltraj.data.argoverse2.scenario import Argoverse2DataError
from causaltraj.data.batch import AGENT_FEATURES, TrajectorySample, agent_features_from_positions
from causaltraj.data.cached_sample import nearest_rows, sample_from_record

ARGOVERSE2_AGENT_FEATURES: tuple[str, ...] = AGENT_FEATURES + ("heading_cos", "heading_sin")
_AGENT_TYPE = torch.tensor(OBJECT_TO_AGENT_TYPE, dtype=torch.long)


class Argoverse2Dataset(Dataset):
    """Samples of one cache folder (module docstring).

    Args:
        cache: the split's :class:`Argoverse2Cache`.
        max_neighbours: nearest neighbours kept (by their closest observed history position);
            ``None`` keeps every neighbour in the cache's radius.
        max_polylines: nearest map polylines kept; ``None`` keeps all in the cache's radius.
        with_bev: give the raster (the cache must have been built with one).
        with_future: give the ground truth (``False`` for prediction). A cache without futures (the
            official test split) cannot give it: an error says so. Targets without any observed
            future step (possible for scored tracks) cannot be scored: they are left out and
            counted in ``dropped_no_future``.
    """

    agent_features = ARGOVERSE2_AGENT_FEATURES
    map_features = MAP_FEATURES

    def __init__(
        self,
        cache: Argoverse2Cache,
        max_neighbours: int | None = None,
        max_polylines: int | None = None,
        with_bev: bool = False,
        with_future: bool = True,
    ) -> None:
        self.cache, self.max_neighbours, self.max_polylines = cache, max_neighbours, max_polylines
        self.with_bev, self.with_future = with_bev, with_future
        if with_bev and "bev" not in cache.arrays:
            raise Argoverse2DataError(f"Argoverse 2 cache {cache.path} has no BEV raster: build it with with_bev: true")
        index = np.arange(len(cache))
        self.dropped_no_future = 0
        if with_future:
            if not bool(np.asarray(cache.arrays["has_future"]).all()):
                raise Argoverse2DataError(
                    f"Argoverse 2 cache {cache.path} ({cache.meta.get('source')}) has scenarios without the 6 s "
                    "future (the official test split has 50 timesteps): use it for predict only"
                )
            scorable = np.asarray(cache.arrays["future_mask"]).any(1)
            self.dropped_no_future = int((~scorable).sum())
            index = index[scorable]
        self.index = index

    def __len__(self) -> int:
        return len(self.index)

    def token(self, i: int) -> str:
        return self.cache.tokens[int(self.index[i])]

    def lane_graph(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Successor edges E × 2 and the av2 id per map polyline of sample ``i`` (all polylines of the
        cache's radius, before ``max_polylines``)."""
        return self.cache.lane_graph(int(self.index[i]))

    def object_types(self, i: int) -> list[str]:
        """The av2 object type of the target (first) and of every neighbour of sample ``i`` in the cache."""
        return [OBJECT_TYPES[t] for t in self.cache[int(self.index[i])]["agents_type"]]

    def __getitem__(self, i: int) -> TrajectorySample:
        rec = self.cache[int(self.index[i])]
        xy = torch.from_numpy(rec["agents_xy"]).double()
        mask = torch.from_numpy(rec["agents_mask"])
        heading = torch.from_numpy(rec["agents_heading"]).double()
        kin = agent_features_from_positions(xy, mask, DT)
        feats = torch.cat([kin, torch.stack([heading.cos(), heading.sin()], -1) * mask.unsqueeze(-1)], -1).float()
        types = _AGENT_TYPE[torch.from_numpy(rec["agents_type"]).long()]
        rows = torch.arange(1, len(types))
        if self.max_neighbours is not None and len(rows) > self.max_neighbours:
            rows = rows[nearest_rows(xy[1:], mask[1:], self.max_neighbours)]
        return sample_from_record(
            rec, feats, mask, types, rows, int(rec["city"][0]), self.max_polylines, self.with_future, self.with_bev
        )
