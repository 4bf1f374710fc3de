"""Synthetic confounded-traffic benchmark: procedurally generated scenes with a known causal truth.

Every scene is simulated, vectorised over all scenes of a chunk, from fixed causal mechanisms that are
the same in every domain:

* **desired speed** = min(speed limit × driver factor, √(a_lat / |κ|) over the next 30 m of route);
* **car following** by the Intelligent Driver Model (IDM) towards the nearest vehicle ahead
  (geometric test in each vehicle's own frame);
* **yielding**: a vehicle stops at the stop line before a crosswalk *if and only if* a pedestrian is
  on the crosswalk or walking towards it (and it can still stop at 6 m/s²); pedestrians strolling
  along the sidewalk never cause a stop;
* **route choice** at intersections among the successors the lane topology offers
  (T-junction: left / right; 4-way: left / straight / right).

Domains change only the *distributions* of the latent variables, never the mechanisms. They come
in pairs (:data:`DOMAIN_PAIRS`), a training domain and a test domain:

* ``covariate`` (``source`` → ``shifted``): a **covariate shift**. ``source`` has crosswalks mostly
  without pedestrians, ``shifted`` has pedestrians at most crosswalks, more intersections and lower
  speed limits. The cause of yielding is observed in both, so conditioning on the inputs already
  blocks every backdoor path: this pair tests robustness to a change of scene mix, not causal logic.
* ``map_confounded`` (``zone_train`` → ``zone_test``): a **planted map shortcut**. A non-causal
  crosswalk style (``zebra``, lane type 5 instead of 3) accompanies a crossing pedestrian 90 % of the
  time in training and 10 % at test. The style never changes anyone's motion.
* ``history_confounded`` (``brake_train`` → ``brake_test``): a **planted history shortcut**. Drivers
  who brake during the observed history (for reasons no input shows) meet a crossing pedestrian 90 %
  of the time in training and 10 % at test; after the history they drive on at their desired speed.

In both planted pairs the spurious attribute A is drawn first and the crossing pedestrian C given A,
with P(C | crosswalk) = 0.5 in every domain: the test domain reverses the association, not the
frequency of the cause. ``SyntheticConfig.pedestrian_occlusion`` hides the crossing pedestrian from
the inputs with probability q (an observation model: the scene and its future are unchanged), which
makes the shortcut worth learning in training.

:class:`Intervention` re-simulates the same scenes, from the same random state, with one variable set:
do(C), do(A), or the pedestrian's visibility — the interventional ground truth of the testbed.

Map point features are :data:`MAP_FEATURES`; agents use :data:`causaltraj.data.batch.AGENT_FEATURES`.
Scenes are in the scene frame first (the road the target approaches runs along +x, right-hand
traffic, lane centre y = -1.75 m) and are then expressed in the target frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from causaltraj.data.batch import (
    AgentType,
    LateralManeuver,
    LongitudinalManeuver,
    agent_features_from_positions,
)
from causaltraj.data.bev import rasterize_bev

#: Map point features: position (m), unit tangent, speed limit (m/s), crosswalk / stop-line flags,
#: lane type (:data:`LANE_TYPES` index).
MAP_FEATURES: tuple[str, ...] = ("x", "y", "tx", "ty", "speed_limit", "is_crosswalk", "is_stop_line", "lane_type")
LANE_TYPES: tuple[str, ...] = ("through", "left_turn", "right_turn", "crosswalk", "stop_line", "zebra_crosswalk")
MAP_TYPES: tuple[str, ...] = ("straight", "curve", "t_junction", "four_way")

_LANE_W = 3.5  # lane width (m)
_JUNCTION_HALF = 8.0  # half-size of an intersection box (m)
_APPROACH = 200.0  # length of road before the reference point (m)
_ROUTE_LEN = 340  # route samples at 1 m
_VEH_LEN = 4.5
_A_LAT = 2.0  # comfortable lateral acceleration (m/s²)


@dataclass(frozen=True)
class DomainConfig:
    """Distributions of map and agents for one domain (the mechanisms never change)."""

    name: str
    map_type_probs: tuple[float, float, float, float]  # straight, curve, T-junction, 4-way
    crosswalk_prob: float
    pedestrian_at_crosswalk_prob: float
    speed_limits: tuple[float, ...]  # m/s
    speed_limit_probs: tuple[float, ...]
    leader_prob: float = 0.5
    max_other_vehicles: int = 3
    max_sidewalk_pedestrians: int = 2
    #: the planted non-causal attribute A: ``None``, ``zebra`` (crosswalk style) or ``brake`` (the
    #: target brakes during its history); it exists only in scenes with a crosswalk
    spurious: str | None = None
    spurious_prob: float = 0.5  # P(A | crosswalk)
    #: P(C | crosswalk, A = 0), P(C | crosswalk, A = 1); replaces ``pedestrian_at_crosswalk_prob``
    pedestrian_given_spurious: tuple[float, float] = (0.5, 0.5)
    history_brake: tuple[float, float] = (1.5, 3.0)  # m/s², range of the braking in the history


SPURIOUS_ATTRIBUTES: tuple[str, ...] = ("zebra", "brake")

_URBAN = ((0.35, 0.35, 0.15, 0.15), 0.7)  # map-type probabilities, crosswalk probability
DOMAINS: dict[str, DomainConfig] = {
    "source": DomainConfig("source", (0.35, 0.35, 0.15, 0.15), 0.7, 0.1, (11.0, 16.0), (0.3, 0.7)),
    "shifted": DomainConfig("shifted", (0.15, 0.15, 0.35, 0.35), 0.7, 0.8, (11.0, 16.0), (0.7, 0.3)),
    "zone_train": DomainConfig("zone_train", *_URBAN, 0.5, (11.0, 16.0), (0.5, 0.5), spurious="zebra",
                               pedestrian_given_spurious=(0.1, 0.9)),
    "zone_test": DomainConfig("zone_test", *_URBAN, 0.5, (11.0, 16.0), (0.5, 0.5), spurious="zebra",
                              pedestrian_given_spurious=(0.9, 0.1)),
    "brake_train": DomainConfig("brake_train", *_URBAN, 0.5, (11.0, 16.0), (0.5, 0.5), spurious="brake",
                                pedestrian_given_spurious=(0.1, 0.9)),
    "brake_test": DomainConfig("brake_test", *_URBAN, 0.5, (11.0, 16.0), (0.5, 0.5), spurious="brake",
                               pedestrian_given_spurious=(0.9, 0.1)),
}

#: pair name → (training domain, test domain)
DOMAIN_PAIRS: dict[str, tuple[str, str]] = {
    "covariate": ("source", "shifted"),
    "map_confounded": ("zone_train", "zone_test"),
    "history_confounded": ("brake_train", "brake_test"),
}


def partner_domain(domain: str) -> str:
    """The other domain of ``domain``'s pair (train ↔ test)."""
    for a, b in DOMAIN_PAIRS.values():
        if domain in (a, b):
            return b if domain == a else a
    raise ValueError(f"unknown synthetic domain {domain!r}; expected one of {sorted(DOMAINS)}")


@dataclass(frozen=True)
class Intervention:
    """do(·) on the latent variables of a scene. ``None`` leaves a variable as drawn.

    Every random number is still drawn, in the same order, so an intervened run re-simulates the
    same scenes from the same random state; only the set variable and what it causes change.

    * ``crossing_pedestrian``: do(C) — put a crossing pedestrian at every crosswalk, or remove it.
    * ``spurious``: do(A) — set the planted attribute (zebra style / history braking) where a
      crosswalk exists.
    * ``resample_spurious``: draw A independently of C (the interventional data augmentation baseline).
    * ``pedestrian_visible``: override the occlusion draw (an observation, not a cause).
    """

    crossing_pedestrian: bool | None = None
    spurious: bool | None = None
    resample_spurious: bool = False
    pedestrian_visible: bool | None = None


@dataclass(frozen=True)
class SyntheticConfig:
    """Sampling of the observations (steps at ``dt`` seconds) and of the map and BEV inputs."""

    history_steps: int = 6
    future_steps: int = 12
    dt: float = 0.5
    sim_dt: float = 0.1
    warmup: float = 2.0
    map_radius: float = 60.0  # pieces with a point this close to the map centre are kept (m)
    map_ahead: float = 30.0  # the map centre lies this far ahead of the target, where its future goes (m)
    neighbour_radius: float = 80.0
    polyline_points: int = 10
    point_spacing: float = 2.0  # m between map points
    with_bev: bool = False
    bev_size: int = 32
    bev_resolution: float = 2.0
    pedestrian_occlusion: float = 0.0  # q: probability that the crossing pedestrian is not observed


@dataclass
class SyntheticScenes:
    """Generated scenes, all in the target frame (arrays; the dataset turns rows into samples).

    Map polylines are ragged: ``map_polylines[map_offsets[i]:map_offsets[i+1]]`` belong to scene i.
    ``truth`` holds the latent causal variables (for analysis only, never a model input):
    ``map_type``, ``crosswalk``, ``crossing_pedestrian``, ``target_yielded``, ``spurious`` (A),
    ``pedestrian_occluded``.
    """

    target_history: np.ndarray  # S × T_h × 6
    future: np.ndarray  # S × T_f × 2
    neighbour_history: np.ndarray  # S × N × T_h × 6
    neighbour_valid: np.ndarray  # S × N bool
    neighbour_type: np.ndarray  # S × N int
    map_polylines: np.ndarray  # M_total × P × F_m
    map_points_mask: np.ndarray  # M_total × P bool
    map_offsets: np.ndarray  # S + 1
    origin: np.ndarray  # S × 2 (scene frame)
    heading: np.ndarray  # S
    lateral_maneuver: np.ndarray  # S
    longitudinal_maneuver: np.ndarray  # S
    domain: np.ndarray  # S
    bev: np.ndarray | None = None  # S × 3 × H × W uint8 (0..255)
    truth: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.target_history.shape[0])

    @staticmethod
    def concatenate(parts: list[SyntheticScenes]) -> SyntheticScenes:
        offsets = [parts[0].map_offsets]
        for p in parts[1:]:
            offsets.append(p.map_offsets[1:] + offsets[-1][-1])
        n_max = max(p.neighbour_history.shape[1] for p in parts)

        def pad_nb(a: np.ndarray, fill: float | bool) -> np.ndarray:
            widths = [(0, 0), (0, n_max - a.shape[1])] + [(0, 0)] * (a.ndim - 2)
            return np.pad(a, widths, constant_values=fill)

        cat = np.concatenate
        return SyntheticScenes(
            target_history=cat([p.target_history for p in parts]),
            future=cat([p.future for p in parts]),
            neighbour_history=cat([pad_nb(p.neighbour_history, 0.0) for p in parts]),
            neighbour_valid=cat([pad_nb(p.neighbour_valid, False) for p in parts]),
            neighbour_type=cat([pad_nb(p.neighbour_type, -1) for p in parts]),
            map_polylines=cat([p.map_polylines for p in parts]),
            map_points_mask=cat([p.map_points_mask for p in parts]),
            map_offsets=cat(offsets),
            origin=cat([p.origin for p in parts]),
            heading=cat([p.heading for p in parts]),
            lateral_maneuver=cat([p.lateral_maneuver for p in parts]),
            longitudinal_maneuver=cat([p.longitudinal_maneuver for p in parts]),
            domain=cat([p.domain for p in parts]),
            bev=None if parts[0].bev is None else cat([p.bev for p in parts]),
            truth={k: cat([p.truth[k] for p in parts]) for k in parts[0].truth},
        )


# --------------------------------------------------------------------------------------------
# Geometry: every lane and route is "straight for l1 metres, then an arc of given radius and signed
# angle, then straight again", traced by integrating the heading (vectorised over all paths).
# --------------------------------------------------------------------------------------------


def _trace(start: np.ndarray, heading: np.ndarray, l1: np.ndarray, radius: np.ndarray,
           angle: np.ndarray, n_points: int, ds: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points ``... × n × 2``, headings ``... × n`` and curvature ``... × n`` of paths sampled every
    ``ds`` metres. ``start ... × 2``; other parameters ``...`` (radius > 0; angle in rad, + = left)."""
    s = (np.arange(n_points) * ds).astype(np.float32)
    l1, radius, angle, heading = (np.asarray(v, dtype=np.float32)[..., None] for v in (l1, radius, angle, heading))
    sign = np.sign(angle)
    turned = np.clip((s - l1) / radius, 0.0, np.abs(angle)) * sign
    theta = heading + turned
    in_arc = (s >= l1) & (s < l1 + radius * np.abs(angle)) & (angle != 0)
    kappa = in_arc * (sign / radius)
    # integrate with the mid-step heading so arcs keep their radius
    mid = 0.5 * (theta[..., 1:] + theta[..., :-1])
    pts = np.zeros((*theta.shape, 2), dtype=np.float32)
    np.cumsum(ds * np.cos(mid), axis=-1, out=pts[..., 1:, 0])
    np.cumsum(ds * np.sin(mid), axis=-1, out=pts[..., 1:, 1])
    return pts + start[..., None, :], theta, kappa


class _PathTable:
    """Accumulates path definitions (one column per path) for the scenes of one map type."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.cols: list[dict[str, np.ndarray]] = []

    def add(self, x, y, heading, l1=1e9, radius=1.0, angle=0.0, length=1e9, lane_type=0,
            turn=LateralManeuver.STRAIGHT, crosses_crosswalk=False) -> None:
        full = lambda v: np.broadcast_to(np.asarray(v, dtype=np.float64), (self.n,)).copy()
        self.cols.append(dict(x=full(x), y=full(y), heading=full(heading), l1=full(l1), radius=full(radius),
                              angle=full(angle), length=full(length), lane_type=full(lane_type),
                              turn=full(int(turn)), crosses=full(crosses_crosswalk)))

    def stack(self, width: int) -> dict[str, np.ndarray]:
        """Arrays ``n × width``; unused columns have ``valid = False``."""
        out = {k: np.zeros((self.n, width)) for k in self.cols[0]}
        out["radius"][:] = 1.0
        out["valid"] = np.zeros((self.n, width), dtype=bool)
        for j, col in enumerate(self.cols):
            for k, v in col.items():
                out[k][:, j] = v
            out["valid"][:, j] = True
        return out


def _layout(map_type: int, n: int, rng: np.random.Generator) -> tuple[_PathTable, _PathTable, dict[str, np.ndarray]]:
    """Lanes (map elements), vehicle routes and crosswalk geometry for ``n`` scenes of one map type.

    Route 0 is the target's, route 1 its possible leader's (same approach), others are for traffic.
    """
    lanes, routes = _PathTable(n), _PathTable(n)
    w, h = _JUNCTION_HALF, _LANE_W / 2
    start = -_APPROACH
    if map_type in (0, 1):  # straight or curved road: 2 lanes in the target's direction, 1 opposite
        cw_x = rng.uniform(-10.0, 30.0, n)
        if map_type == 1:  # the bend starts shortly after the (possible) crosswalk, within the horizon
            radius = rng.uniform(40.0, 150.0, n)
            angle = rng.choice([-1.0, 1.0], n) * rng.uniform(np.pi / 3, np.pi / 2, n)
            l1 = _APPROACH + cw_x + rng.uniform(8.0, 30.0, n)
        else:
            radius, angle, l1 = np.full(n, 1.0), np.zeros(n), np.full(n, 1e9)
        sign = np.sign(angle)
        for offset in (0.0, -_LANE_W):  # lateral offset to the left of the target lane
            lanes.add(start, -h + offset, 0.0, l1, radius - sign * offset, angle, crosses_crosswalk=True)
        # the opposite lane runs the same geometry backwards: trace it forwards, reversed later
        lanes.add(start, -h + _LANE_W, 0.0, l1, radius - sign * _LANE_W, angle, crosses_crosswalk=True)
        for j in range(3):
            routes.cols.append(dict(lanes.cols[j]))
        routes.cols.insert(1, dict(lanes.cols[0]))  # the leader shares the target's lane
        lane_reverse = np.array([False, False, True])
        route_reverse = np.array([False, False, False, True])
        cw_y = (np.full(n, -2 * _LANE_W), np.full(n, _LANE_W))  # kerb to kerb across the three lanes
    else:
        exits = [LateralManeuver.LEFT, LateralManeuver.RIGHT] if map_type == 2 else \
            [LateralManeuver.LEFT, LateralManeuver.STRAIGHT, LateralManeuver.RIGHT]
        turn_geom = {LateralManeuver.LEFT: (w + h, np.pi / 2, 1), LateralManeuver.RIGHT: (w - h, -np.pi / 2, 2),
                     LateralManeuver.STRAIGHT: (1.0, 0.0, 0)}
        # approach lane, then one connector per exit, then exit lanes and the cross road
        lanes.add(start, -h, 0.0, length=_APPROACH - w, crosses_crosswalk=True)
        for e in exits:
            r, a, lt = turn_geom[e]
            lanes.add(-w, -h, 0.0, 0.0, r, a, length=r * abs(a) if a else 2 * w, lane_type=lt, turn=e)
        lanes.add(-w, h, np.pi, length=_APPROACH - w, crosses_crosswalk=True)  # westbound exit
        lanes.add(h, -_APPROACH, np.pi / 2, length=2 * _APPROACH)  # northbound through the junction
        lanes.add(-h, _APPROACH, -np.pi / 2, length=2 * _APPROACH)  # southbound
        if map_type == 3:
            lanes.add(w, -h, 0.0, length=_APPROACH - w)  # eastbound exit
            lanes.add(_APPROACH, h, np.pi, length=_APPROACH - w)  # westbound approach
            lanes.add(w, h, np.pi, length=2 * w)  # westbound straight connector
        # routes: the target and its leader each pick an exit uniformly among those available
        for _ in range(2):
            choice = rng.integers(0, len(exits), n)
            params = np.array([turn_geom[e][:2] for e in exits])[choice]
            turn = np.array([int(e) for e in exits])[choice]
            routes.add(start, -h, 0.0, _APPROACH - w, params[:, 0], params[:, 1], crosses_crosswalk=True)
            routes.cols[-1]["turn"] = turn.astype(np.float64)
        routes.add(h, -_APPROACH, np.pi / 2)
        routes.add(-h, _APPROACH, -np.pi / 2)
        if map_type == 3:
            routes.add(_APPROACH, h, np.pi, crosses_crosswalk=True)
        lane_reverse = np.zeros(len(lanes.cols), dtype=bool)
        route_reverse = np.zeros(len(routes.cols), dtype=bool)
        cw_x = np.full(n, -w - 2.0)
        cw_y = (np.full(n, -_LANE_W), np.full(n, _LANE_W))
    geom = dict(cw_x=cw_x, cw_y0=cw_y[0], cw_y1=cw_y[1])
    return lanes, routes, geom | {"lane_reverse": lane_reverse, "route_reverse": route_reverse}


def _interp(values: np.ndarray, scene: np.ndarray, route: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Linear interpolation of route samples ``S × R × L (× C)`` at arc length ``s`` (``S × A``, m)."""
    n = values.shape[2]
    i0 = np.clip(np.floor(s).astype(np.int64), 0, n - 2)
    f = np.clip(s - i0, 0.0, 1.0)
    a, b = values[scene, route, i0], values[scene, route, i0 + 1]
    if values.ndim == 4:
        f = f[..., None]
    return a + (b - a) * f


def _set(value: bool | None, drawn: np.ndarray) -> np.ndarray:
    return drawn if value is None else np.full_like(drawn, value)


def _generate_chunk(n: int, domain: DomainConfig, domain_id: int, cfg: SyntheticConfig,
                    rng: np.random.Generator, aux: np.random.Generator,
                    intervention: Intervention | None = None) -> SyntheticScenes:
    """``rng`` draws everything the original benchmark draws, in its original order; ``aux`` draws the
    testbed's variables (A, braking, occlusion), so the covariate pair's scenes are unchanged by them."""
    do = intervention or Intervention()
    map_type = rng.choice(4, n, p=np.asarray(domain.map_type_probs) / sum(domain.map_type_probs))
    speed_limit = rng.choice(domain.speed_limits, n, p=np.asarray(domain.speed_limit_probs) / sum(domain.speed_limit_probs))
    has_cw = rng.random(n) < domain.crosswalk_prob
    n_lanes, n_routes = 10, 5
    lanes_all: dict[str, np.ndarray] = {}
    routes_all: dict[str, np.ndarray] = {}
    lane_rev = np.zeros((n, n_lanes), dtype=bool)
    route_rev = np.zeros((n, n_routes), dtype=bool)
    cw_x, cw_y0, cw_y1 = np.zeros(n), np.zeros(n), np.zeros(n)
    for mt in range(4):  # one vectorised layout per map type, not per scene
        idx = np.nonzero(map_type == mt)[0]
        if len(idx) == 0:
            continue
        lanes, routes, geom = _layout(mt, len(idx), rng)
        for store, table, width in ((lanes_all, lanes, n_lanes), (routes_all, routes, n_routes)):
            stacked = table.stack(width)
            for k, v in stacked.items():
                store.setdefault(k, np.zeros((n, width), dtype=v.dtype))[idx] = v
        lane_rev[idx, : len(geom["lane_reverse"])] = geom["lane_reverse"]
        route_rev[idx, : len(geom["route_reverse"])] = geom["route_reverse"]
        cw_x[idx], cw_y0[idx], cw_y1[idx] = geom["cw_x"], geom["cw_y0"], geom["cw_y1"]

    # ---- routes at 1 m, with the desired-speed profile from curvature 30 m ahead
    r_pts, r_theta, r_kappa = _trace(np.stack([routes_all["x"], routes_all["y"]], -1), routes_all["heading"],
                                     routes_all["l1"], routes_all["radius"], routes_all["angle"], _ROUTE_LEN, 1.0)
    r_pts[route_rev] = r_pts[route_rev][:, ::-1]
    r_theta[route_rev] = r_theta[route_rev][:, ::-1] + np.pi
    r_kappa[route_rev] = r_kappa[route_rev][:, ::-1]
    v_curve = np.sqrt(_A_LAT / np.maximum(np.abs(r_kappa), 1e-6))
    # minimum over the next 31 samples (30 m) by doubling windows: 5 array ops instead of 31
    v_ahead = v_curve
    for shift in (1, 2, 4, 8, 15):
        ahead = np.concatenate([v_ahead[..., shift:], np.repeat(v_ahead[..., -1:], shift, -1)], -1)
        v_ahead = np.minimum(v_ahead, ahead)
    # arc length at which each route crosses the crosswalk line (inf where it does not)
    near = (np.abs(r_pts[..., 0] - cw_x[:, None, None]) < 0.5) & \
           (r_pts[..., 1] > cw_y0[:, None, None]) & (r_pts[..., 1] < cw_y1[:, None, None])
    crosses = near.any(-1) & has_cw[:, None] & routes_all["valid"] & (routes_all["crosses"] > 0)
    s_cw = np.where(crosses, near.argmax(-1).astype(np.float64), np.inf)
    s_stop = s_cw - 3.0

    # ---- vehicles: 0 target, 1 leader (optional), 2.. traffic on the other routes
    n_veh = 2 + domain.max_other_vehicles
    veh_route = np.zeros((n, n_veh), dtype=np.int64)
    veh_route[:, 1] = 1
    n_valid_routes = routes_all["valid"].sum(1)
    other = rng.integers(0, 1 << 30, (n, n_veh - 2)) % np.maximum(n_valid_routes - 2, 1)[:, None] + 2
    veh_route[:, 2:] = np.minimum(other, n_valid_routes[:, None] - 1)
    present = np.ones((n, n_veh), dtype=bool)
    present[:, 1] = rng.random(n) < domain.leader_prob
    present[:, 2:] = rng.integers(0, domain.max_other_vehicles + 1, n)[:, None] > np.arange(n_veh - 2)
    factor = rng.uniform(0.85, 1.1, (n, n_veh))
    factor[:, 1] *= rng.uniform(0.6, 1.0, n)  # leaders are often slower: following matters
    n_obs = cfg.history_steps + cfg.future_steps
    # the simulation step divides dt exactly, so observations are exactly dt apart
    sub = max(1, int(round(cfg.dt / cfg.sim_dt)))
    sim_dt = cfg.dt / sub
    obs_first = int(round(cfg.warmup / sim_dt))
    n_sim = obs_first + (n_obs - 1) * sub + 1
    obs_end = obs_first * sim_dt + (cfg.history_steps - 1) * cfg.dt
    ref = np.where(has_cw, cw_x, np.where(map_type >= 2, -_JUNCTION_HALF, 0.0)) + _APPROACH
    v_des0 = speed_limit[:, None] * factor
    dist_at_obs = rng.uniform(5.0, 70.0, n)
    s = np.zeros((n, n_veh))
    v = v_des0 * rng.uniform(0.8, 1.0, (n, n_veh))
    v[:, 0] *= np.where(rng.random(n) < 0.25, rng.uniform(0.2, 0.6, n), 1.0)
    s[:, 0] = np.maximum(ref - dist_at_obs - v[:, 0] * obs_end, 0.0)
    s[:, 1] = s[:, 0] + rng.uniform(15.0, 45.0, n)
    s[:, 2:] = rng.uniform(20.0, 260.0, (n, n_veh - 2))
    scene = np.arange(n)[:, None]
    v = np.minimum(v, _interp(v_ahead, scene, veh_route, s))

    # ---- pedestrians: crossing ones (the cause of yielding) and sidewalk strollers (distractors)
    n_cross = 1
    n_side = domain.max_sidewalk_pedestrians
    u_spurious, u_resample, u_occlusion = aux.random(n), aux.random(n), aux.random(n)
    brake_decel = aux.uniform(*domain.history_brake, n)
    spurious = has_cw & (u_spurious < domain.spurious_prob) if domain.spurious else np.zeros(n, dtype=bool)
    u_cross = rng.random(n)
    if domain.spurious:  # A first, then C given A: do(C) leaves A as drawn
        p_cross = np.where(spurious, domain.pedestrian_given_spurious[1], domain.pedestrian_given_spurious[0])
        cross = has_cw & (u_cross < p_cross)
    else:
        cross = has_cw & (u_cross < domain.pedestrian_at_crosswalk_prob)
    cross = has_cw & _set(do.crossing_pedestrian, cross)
    if domain.spurious:
        if do.resample_spurious:
            spurious = has_cw & (u_resample < domain.spurious_prob)
        spurious = has_cw & _set(do.spurious, spurious)
    occluded = ~_set(do.pedestrian_visible, u_occlusion >= cfg.pedestrian_occlusion)
    zebra = spurious if domain.spurious == "zebra" else np.zeros(n, dtype=bool)
    braking = spurious if domain.spurious == "brake" else np.zeros(n, dtype=bool)
    side_sign = rng.choice([-1.0, 1.0], n)
    ped_speed = rng.uniform(1.0, 1.6, n)
    t_edge = obs_end + rng.uniform(-3.0, 4.0, n)  # time the pedestrian reaches the kerb
    edge_y = np.where(side_sign > 0, cw_y1, cw_y0)
    ped0 = np.stack([cw_x + rng.uniform(-1.2, 1.2, n), edge_y], -1)
    ped_vel = np.stack([np.zeros(n), -side_sign * ped_speed], -1)
    side_present = rng.integers(0, n_side + 1, n)[:, None] > np.arange(n_side)
    side_y = np.where(rng.random((n, n_side)) < 0.5, cw_y0[:, None] - 2.5, cw_y1[:, None] + 2.5)
    # strollers keep to the approach's sidewalk: they start before the junction or bend and walk away
    # from it, so they never step into a lane (and never trigger yielding: they do not cross)
    side_x0 = rng.uniform(-70.0, 0.0, (n, n_side)) + np.minimum(cw_x, -_JUNCTION_HALF - 4.0)[:, None]
    side_vx = -rng.uniform(0.8, 1.5, (n, n_side))

    def crossing_ped(t: float) -> np.ndarray:
        return ped0 + ped_vel * (t - t_edge)[:, None]

    # ---- simulate
    veh_xy = np.zeros((n, n_veh, n_obs, 2))
    veh_v = np.zeros((n, n_veh, n_obs))
    veh_head = np.zeros((n, n_veh, n_obs))
    ped_xy = np.zeros((n, n_cross + n_side, n_obs, 2))
    yielded = np.zeros(n, dtype=bool)
    a_max, b_comf, t_gap, s0 = 1.5, 2.0, 1.2, 2.0
    for step in range(n_sim):  # time steps only; every scene and agent advances in one array op
        t = step * sim_dt
        pos = _interp(r_pts, scene, veh_route, s)
        head = _interp(r_theta, scene, veh_route, s)
        cos, sin = np.cos(head), np.sin(head)
        rel = pos[:, None, :, :] - pos[:, :, None, :]  # S × i × j × 2: j seen from i
        dx = rel[..., 0] * cos[:, :, None] + rel[..., 1] * sin[:, :, None]
        dy = -rel[..., 0] * sin[:, :, None] + rel[..., 1] * cos[:, :, None]
        same_dir = np.cos(head[:, None, :] - head[:, :, None]) > 0.5
        ahead = (dx > 0.1) & (np.abs(dy) < 2.0) & same_dir & present[:, None, :] & present[:, :, None]
        gap = np.where(ahead, dx - _VEH_LEN, np.inf)
        lead = gap.argmin(-1)
        gap_min = np.take_along_axis(gap, lead[..., None], -1)[..., 0]
        dv = v - np.take_along_axis(v, lead, -1)
        # yielding: a pedestrian on the crosswalk or walking towards it blocks the stop line
        p = crossing_ped(t)
        on_cw = (p[:, 1] > cw_y0) & (p[:, 1] < cw_y1)
        approaching = (t < t_edge) & (t > t_edge - 4.0 / ped_speed)
        blocked = cross & (on_cw | approaching)
        gap_stop = np.take_along_axis(s_stop, veh_route, 1) - s - _VEH_LEN / 2
        can_stop = gap_stop > v ** 2 / (2 * 6.0)
        stop_obstacle = blocked[:, None] & can_stop & present
        yielded |= stop_obstacle[:, 0]
        use_stop = stop_obstacle & (gap_stop < gap_min)
        gap_eff = np.where(use_stop, np.maximum(gap_stop, 0.1), gap_min)
        dv_eff = np.where(use_stop, v, dv)
        v0 = np.minimum(v_des0, _interp(v_ahead, scene, veh_route, s))
        s_star = s0 + np.maximum(v * t_gap + v * dv_eff / (2 * np.sqrt(a_max * b_comf)), 0.0)
        interaction = np.where(np.isfinite(gap_eff), (s_star / np.maximum(gap_eff, 0.1)) ** 2, 0.0)
        acc = np.clip(a_max * (1 - (v / np.maximum(v0, 0.1)) ** 4 - interaction), -8.0, a_max)
        if t >= obs_first * sim_dt and t < obs_end:  # the planted braking, during the history only
            acc[:, 0] = np.where(braking, np.minimum(acc[:, 0], -brake_decel), acc[:, 0])
        if step >= obs_first and (step - obs_first) % sub == 0:
            k = (step - obs_first) // sub
            veh_xy[:, :, k] = pos
            veh_v[:, :, k] = v
            veh_head[:, :, k] = head
            ped_xy[:, 0, k] = p
            ped_xy[:, 1:, k, 0] = side_x0 + side_vx * t
            ped_xy[:, 1:, k, 1] = side_y
        v_new = np.maximum(v + acc * sim_dt, 0.0)
        s = np.minimum(s + 0.5 * (v + v_new) * sim_dt, _ROUTE_LEN - 1.0)
        v = v_new
    ped_present = np.concatenate([(cross & ~occluded)[:, None], side_present], 1)

    # ---- target frame at the last observed step
    h_idx = cfg.history_steps - 1
    origin = veh_xy[:, 0, h_idx]
    # the lane direction, not a finite difference, so that a stopped target has a defined heading
    heading = veh_head[:, 0, h_idx]
    cos, sin = np.cos(heading), np.sin(heading)
    rot = np.stack([np.stack([cos, sin], -1), np.stack([-sin, cos], -1)], -2)  # S × 2 × 2 (global → local)

    def to_local(xy: np.ndarray) -> np.ndarray:
        flat = (xy - origin.reshape(n, *([1] * (xy.ndim - 2)), 2)).reshape(n, -1, 2)
        return np.einsum("sij,snj->sni", rot, flat).reshape(xy.shape)

    veh_local = to_local(veh_xy)
    ped_local = to_local(ped_xy)
    hist = slice(0, cfg.history_steps)
    dist = np.linalg.norm(veh_local[:, 1:, h_idx], axis=-1)
    nb_valid = np.concatenate([present[:, 1:] & (dist < cfg.neighbour_radius),
                               ped_present & (np.linalg.norm(ped_local[:, :, h_idx], axis=-1) < cfg.neighbour_radius)], 1)
    nb_xy = np.concatenate([veh_local[:, 1:, hist], ped_local[:, :, hist]], 1)
    nb_type = np.where(np.arange(nb_valid.shape[1]) < n_veh - 1, int(AgentType.VEHICLE), int(AgentType.PEDESTRIAN))
    nb_type = np.broadcast_to(nb_type, nb_valid.shape).copy()
    nb_type[~nb_valid] = -1

    # ---- maneuver labels: lateral from the route's turn once it is entered; longitudinal from speeds
    # s at the end of the simulation = end of the future; a turn counts once a quarter of its arc is driven
    arc_len = routes_all["radius"][:, 0] * np.abs(routes_all["angle"][:, 0])
    entered = s[:, 0] > routes_all["l1"][:, 0] + 0.25 * arc_len
    turn = routes_all["turn"][:, 0].astype(np.int64)
    lateral = np.where(entered, turn, int(LateralManeuver.STRAIGHT))
    ratio = veh_v[:, 0, cfg.history_steps:].mean(1) / np.maximum(veh_v[:, 0, hist].mean(1), 0.5)
    longitudinal = np.full(n, int(LongitudinalManeuver.KEEP))
    longitudinal[ratio < 0.8] = int(LongitudinalManeuver.BRAKE)
    longitudinal[ratio > 1.25] = int(LongitudinalManeuver.ACCELERATE)

    # ---- map polylines: lanes sampled every point_spacing m, cut into pieces of P points; pieces
    # are culled by distance to the target *before* features are built, so cost scales with what is kept
    P, ds, n_f = cfg.polyline_points, cfg.point_spacing, len(MAP_FEATURES)
    # consecutive pieces share their end point, so a lane is continuous across pieces
    n_chunks = int(np.ceil(2 * _APPROACH / ds / (P - 1)))
    n_pts = n_chunks * (P - 1) + 1
    chunk_idx = np.arange(n_chunks)[:, None] * (P - 1) + np.arange(P)  # n_chunks × P
    l_pts, l_theta, _ = _trace(np.stack([lanes_all["x"], lanes_all["y"]], -1), lanes_all["heading"],
                               lanes_all["l1"], lanes_all["radius"], lanes_all["angle"], n_pts, ds)
    arc = np.arange(n_pts) * ds
    l_ok = lanes_all["valid"][..., None] & (arc <= lanes_all["length"][..., None] + 1e-6)
    l_pts[lane_rev] = l_pts[lane_rev][:, ::-1]  # only the reversed rows are touched
    l_theta[lane_rev] = l_theta[lane_rev][:, ::-1] + np.pi
    l_ok[lane_rev] = l_ok[lane_rev][:, ::-1]
    # crosswalk (across the road) and stop line (across the target's approach), P points each
    frac = np.linspace(0.0, 1.0, P)
    e_pts = np.stack([np.stack([np.repeat(cw_x[:, None], P, 1), cw_y0[:, None] + (cw_y1 - cw_y0)[:, None] * frac], -1),
                      np.stack([np.repeat(cw_x[:, None] - 3.0, P, 1), cw_y0[:, None] * (1.0 - frac)], -1)], 1)
    e_ok = np.repeat(has_cw[:, None, None], 2, 1).repeat(P, 2)
    pts = np.concatenate([l_pts[:, :, chunk_idx].reshape(n, -1, P, 2), e_pts], 1)  # n × pieces × P × 2
    ok = np.concatenate([l_ok[:, :, chunk_idx].reshape(n, -1, P), e_ok], 1)
    theta = np.concatenate([l_theta[:, :, chunk_idx].reshape(n, -1, P), np.full((n, 2, P), np.pi / 2)], 1)
    n_lane_pieces = l_pts.shape[1] * n_chunks
    # coarse test on piece centres (a piece spans < P·ds m), exact test on the candidates only
    map_centre = origin + cfg.map_ahead * np.stack([np.cos(heading), np.sin(heading)], -1)
    centre = pts[:, :, P // 2] - map_centre[:, None, :]
    cand_s, cand_p = np.nonzero((centre ** 2).sum(-1) < (cfg.map_radius + P * ds) ** 2)
    rel = pts[cand_s, cand_p] - map_centre[cand_s, None, :]
    exact = (ok[cand_s, cand_p] & ((rel ** 2).sum(-1) < cfg.map_radius ** 2)).any(-1)
    sc_idx, pc_idx = cand_s[exact], cand_p[exact]  # row-major order: grouped by scene
    is_lane = pc_idx < n_lane_pieces
    lane_of_piece = np.minimum(pc_idx // n_chunks, n_lanes - 1)
    pieces = np.zeros((len(sc_idx), P, n_f), dtype=np.float32)
    k_rot = rot[sc_idx]
    pieces[..., 0:2] = np.einsum("mij,mpj->mpi", k_rot, pts[sc_idx, pc_idx] - origin[sc_idx, None])
    tangent = np.stack([np.cos(theta[sc_idx, pc_idx]), np.sin(theta[sc_idx, pc_idx])], -1)
    pieces[..., 2:4] = np.einsum("mij,mpj->mpi", k_rot, tangent)
    pieces[..., 4] = np.where(is_lane, speed_limit[sc_idx], 0.0)[:, None]
    pieces[..., 5] = (pc_idx == n_lane_pieces)[:, None]
    pieces[..., 6] = (pc_idx == n_lane_pieces + 1)[:, None]
    lane_type = np.where(is_lane, lanes_all["lane_type"][sc_idx, lane_of_piece], 3 + (pc_idx - n_lane_pieces))
    lane_type = np.where(zebra[sc_idx] & (pc_idx == n_lane_pieces), 5, lane_type)  # the zebra style
    pieces[..., 7] = lane_type[:, None]
    pieces_ok = ok[sc_idx, pc_idx]
    counts = np.bincount(sc_idx, minlength=n)
    offsets = np.concatenate([[0], np.cumsum(counts)])

    # the dataset's "global" frame: each scene is placed with a random rigid transform, so that the
    # target-frame transform is exercised with arbitrary headings and offsets, as in real logs
    phi = rng.uniform(-np.pi, np.pi, n)
    shift = rng.uniform(-1000.0, 1000.0, (n, 2))
    c, s_ = np.cos(phi), np.sin(phi)
    global_origin = np.stack([c * origin[:, 0] - s_ * origin[:, 1], s_ * origin[:, 0] + c * origin[:, 1]], -1) + shift
    global_heading = np.angle(np.exp(1j * (heading + phi)))
    future = veh_local[:, 0, cfg.history_steps:]
    tgt_hist = torch.from_numpy(veh_local[:, 0, hist]).float()
    th_mask = torch.ones(tgt_hist.shape[:2], dtype=torch.bool)
    tgt_feat = agent_features_from_positions(tgt_hist, th_mask, cfg.dt).numpy()
    nb_t = torch.from_numpy(nb_xy).float()
    nb_mask = torch.from_numpy(nb_valid)[..., None].expand(*nb_valid.shape, cfg.history_steps)
    nb_feat = agent_features_from_positions(nb_t, nb_mask, cfg.dt).numpy()

    bev = None
    if cfg.with_bev:
        agents = torch.from_numpy(np.concatenate([veh_local[:, :1, hist], nb_xy], 1)).float()
        agents_mask = torch.from_numpy(np.concatenate([np.ones((n, 1), bool), nb_valid], 1))[..., None]
        agents_mask = agents_mask.expand(*agents.shape[:3])
        # ragged pieces → padded per-scene point sets for the rasteriser
        slot = np.arange(len(sc_idx)) - offsets[sc_idx]
        width = max(int(counts.max()), 1)
        flat_pts = np.zeros((n, width, P, 2), dtype=np.float32)
        flat_ok = np.zeros((n, width, P), dtype=bool)
        flat_sem = np.zeros((n, width, P), dtype=np.float32)
        flat_pts[sc_idx, slot] = pieces[..., 0:2]
        flat_ok[sc_idx, slot] = pieces_ok
        flat_sem[sc_idx, slot] = pieces[..., 5] * 1.0 + pieces[..., 6] * 0.5
        raster = rasterize_bev(agents, agents_mask, torch.from_numpy(flat_pts.reshape(n, -1, 2)),
                               torch.from_numpy(flat_ok.reshape(n, -1)), torch.from_numpy(flat_sem.reshape(n, -1)),
                               cfg.bev_size, cfg.bev_resolution)
        bev = (raster * 255).round().to(torch.uint8).numpy()

    return SyntheticScenes(
        target_history=tgt_feat.astype(np.float32),
        future=future.astype(np.float32),
        neighbour_history=nb_feat.astype(np.float32),
        neighbour_valid=nb_valid,
        neighbour_type=nb_type.astype(np.int64),
        map_polylines=pieces,
        map_points_mask=pieces_ok,
        map_offsets=offsets.astype(np.int64),
        origin=global_origin.astype(np.float64),
        heading=global_heading.astype(np.float32),
        lateral_maneuver=lateral.astype(np.int64),
        longitudinal_maneuver=longitudinal.astype(np.int64),
        domain=np.full(n, domain_id, dtype=np.int64),
        bev=bev,
        truth=dict(map_type=map_type.astype(np.int64), crosswalk=has_cw, crossing_pedestrian=cross,
                   target_yielded=yielded, spurious=spurious, pedestrian_occluded=cross & occluded),
    )


def generate_scenes(num_scenes: int, domain: str | DomainConfig = "source", seed: int = 0,
                    config: SyntheticConfig | None = None, chunk_size: int = 2048,
                    intervention: Intervention | None = None) -> SyntheticScenes:
    """Generate ``num_scenes`` scenes of one domain, deterministically from ``seed``.

    With ``intervention``, the same scenes (same ``seed``, ``config`` and ``chunk_size``) are
    re-simulated with the intervened variables set (:class:`Intervention`).

    Work is vectorised over the scenes of a chunk (``chunk_size`` bounds memory); the result does
    not depend on how many chunks a run is split into only if ``chunk_size`` is kept fixed.
    """
    if num_scenes <= 0:
        raise ValueError(f"num_scenes must be positive, got {num_scenes}")
    cfg = config or SyntheticConfig()
    if cfg.history_steps < 2 or cfg.future_steps < 1:
        raise ValueError(f"need history_steps >= 2 and future_steps >= 1, got {cfg.history_steps}, {cfg.future_steps}")
    if isinstance(domain, str):
        if domain not in DOMAINS:
            raise ValueError(f"unknown synthetic domain {domain!r}; expected one of {sorted(DOMAINS)}")
        dom = DOMAINS[domain]
    else:
        dom = domain
    domain_id = list(DOMAINS).index(dom.name) if dom.name in DOMAINS else len(DOMAINS)
    if not 0.0 <= cfg.pedestrian_occlusion <= 1.0:
        raise ValueError(f"pedestrian_occlusion must be in [0, 1], got {cfg.pedestrian_occlusion}")
    rng = np.random.default_rng(seed)
    aux = np.random.default_rng(np.random.SeedSequence([seed, 0x7E57]))  # the testbed's own stream
    parts = []
    for start in range(0, num_scenes, chunk_size):
        parts.append(_generate_chunk(min(chunk_size, num_scenes - start), dom, domain_id, cfg, rng, aux,
                                     intervention))
    return parts[0] if len(parts) == 1 else SyntheticScenes.concatenate(parts)
