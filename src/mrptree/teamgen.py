"""Search-and-rescue scenarios for any team size (benchmarks, scaling studies).

:func:`team_scenario` builds, through :func:`mrptree.scenario.parse_scenario` (so every
check of a scenario file applies), the paper's search-and-rescue mission for ``n``
robots: half UAVs and half UGVs (an odd ``n`` gets one more UAV). Each type flies or
drives in a formation of concentric rings, one formation group per ring (the formation
code places the groups of one type as concentric circles about the same centre):

* ring ``k`` has radius ``R_k = R_0 + k s`` with ``s = rho + pair_margin + slack``, so
  two robots on different rings are at least ``s`` apart radially;
* a ring of ``m`` robots needs ``2 R sin(pi / m) >= s`` (the chord between neighbours),
  which bounds how many robots each ring holds; the robots are then spread over the
  rings in proportion to their capacity;
* a type with a single robot is one group of one (it sits at the formation centre).

The UAVs start hovering 1 m above the ground on their rings around the base; the UGVs
wait on their rings around the site to be searched. The mission is the paper's: the
UAVs fly to the UGVs (``search``), then the whole team returns to the base in air-ground
formation (``rescue``). ``mission="rescue"`` keeps only the second stage, with the UAVs
starting above the UGVs, so the whole team is in the tree from the first cycle.

Worlds:

* ``"open"``: a square workspace of side ``max(40 m, 3 x ring diameter)`` with four
  obstacles scaled with it, all off the base-site diagonal (two towers the UAVs must
  avoid, two low blocks they fly over);
* ``"sar"``: the layout of the bundled ``sar_1uav_4ugv`` scenario (30 x 40 m, its
  obstacles, base and site at the centres of its goals, read from the file) when the
  team fits; a larger team gets the same layout
  scaled up in x and y by the smallest factor with which it fits (``scale`` in the
  description).

Examples
--------
>>> sc = team_scenario(10)
>>> sum(r.type == "uav" for r in sc.robots), sum(r.type == "ugv" for r in sc.robots)
(5, 5)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Literal

import numpy as np

from mrptree.errors import ConfigurationError
from mrptree.models.car import CarParams
from mrptree.models.quadrotor import QuadrotorParams
from mrptree.scenario import Constraints, Scenario, load_scenario, parse_scenario
from mrptree.world import World

WorldKind = Literal["open", "sar"]
MissionKind = Literal["search-rescue", "rescue"]

UAV_START_ALTITUDE_M = 1.0
UAV_FORMATION_ALTITUDE_M = 3.0
WORKSPACE_HEIGHT_M = 5.0
SAMPLE_ALTITUDE_M = (1.5, 4.0)
UAV_BASE_RADIUS_M = 1.5
"""Innermost UAV ring (the bundled scenarios' value)."""
UGV_BASE_RADIUS_M = 2.0
GOAL_EXTRA_M = 3.0
"""A goal disc is the outermost ring plus this."""
FIT_CLEARANCE_M = 0.5
"""Extra clearance, beyond body radius and obstacle margin, every formation slot needs."""
MIN_SIDE_M = 40.0

SAR_SCENARIO = "sar_1uav_4ugv"
"""Bundled scenario whose layout ``world="sar"`` reuses (size, obstacles, base, site)."""
# the open layout in fractions of the side (x0, y0, x1, y1) and heights (m)
OPEN_OBSTACLES = (
    ((0.55, 0.05, 0.70, 0.25), WORKSPACE_HEIGHT_M),
    ((0.05, 0.55, 0.25, 0.70), WORKSPACE_HEIGHT_M),
    ((0.75, 0.35, 0.95, 0.45), 2.0),
    ((0.35, 0.75, 0.45, 0.95), 2.0),
)
OPEN_BASE_FRACTION = 0.2


@dataclass(frozen=True)
class Ring:
    """One formation ring: ``count`` robots on a circle of ``radius_m`` (m)."""

    count: int
    radius_m: float
    phase_rad: float = 0.0


def split_team(n_robots: int) -> tuple[int, int]:
    """(UAVs, UGVs): half and half, the extra robot of an odd team is a UAV."""
    if n_robots < 2:
        raise ConfigurationError(
            f"a team needs at least 2 robots (one UAV, one UGV), got {n_robots}"
        )
    n_uav = (n_robots + 1) // 2
    return n_uav, n_robots - n_uav


def ring_capacity(radius_m: float, spacing_m: float) -> int:
    """Most robots a ring of ``radius_m`` holds with neighbours ``spacing_m`` apart."""
    if radius_m <= 0.0:
        return 1
    ratio = spacing_m / (2.0 * radius_m)
    if ratio >= 1.0:
        return 1 if ratio > 1.0 else 2
    # the small safety factor keeps the chord >= spacing despite rounding
    return max(1, math.floor(math.pi / math.asin(ratio) * (1.0 - 1e-9)))


def ring_layout(count: int, spacing_m: float, base_radius_m: float) -> list[Ring]:
    """Concentric rings for ``count`` robots, neighbours at least ``spacing_m`` apart.

    Rings ``R_k = R_0 + k spacing`` (``R_0 = max(base_radius, spacing / 2)``) are filled
    from the inside out, each to its capacity (:func:`ring_capacity`); a last ring left
    with a single robot (which the formation code would place at the centre) takes one
    robot from the ring inside it, or absorbs that ring when it holds only two. Each
    ring's phase is offset by half a slot from the previous one.
    """
    if count <= 0:
        return []
    if count == 1:
        return [Ring(1, base_radius_m)]
    r0 = max(base_radius_m, 0.5 * spacing_m)
    counts: list[int] = []
    radii: list[float] = []
    left = count
    while left > 0:
        radii.append(r0 + len(radii) * spacing_m)
        take = min(left, ring_capacity(radii[-1], spacing_m))
        counts.append(take)
        left -= take
    if len(counts) > 1 and counts[-1] == 1:
        if counts[-2] >= 3:
            counts[-2] -= 1
            counts[-1] += 1
        else:  # the inner ring holds 2: move both out (an outer ring holds >= 9)
            counts[-1] += counts[-2]
            counts[-2] = 0
    rings = []
    phase = 0.0
    for m, r in zip(counts, radii, strict=True):
        if m == 0:
            continue
        if m > ring_capacity(r, spacing_m):  # pragma: no cover - guarded by construction
            raise AssertionError(f"ring of radius {r} m cannot hold {m} robots")
        rings.append(Ring(m, r, phase))
        phase += math.pi / m
    return rings


def ring_offsets(rings: list[Ring]) -> np.ndarray:
    """Slot offsets (sum of counts, 2) of the rings, in group order (as the formation)."""
    parts = []
    for g in rings:
        if g.count == 1:
            parts.append(np.zeros((1, 2)))
            continue
        ang = g.phase_rad + 2.0 * math.pi * np.arange(g.count) / g.count
        parts.append(g.radius_m * np.stack([np.cos(ang), np.sin(ang)], axis=1))
    return np.concatenate(parts) if parts else np.zeros((0, 2))


def outer_radius(rings: list[Ring]) -> float:
    """Largest ring radius that places robots off-centre (0 for a lone robot)."""
    return max([g.radius_m for g in rings if g.count > 1] or [0.0])


def _slots_free(world: World, pts: np.ndarray, radius: float) -> bool:
    return bool(np.all(world.is_free(pts, radius))) if pts.size else True


def _fits(
    world: World,
    base: np.ndarray,
    site: np.ndarray,
    uav_rings: list[Ring],
    ugv_rings: list[Ring],
    need_uav: float,
    need_ugv: float,
) -> bool:
    """Every formation slot the mission starts or ends in is clear (with ``need_*``)."""
    offA = ring_offsets(uav_rings)
    offG = ring_offsets(ugv_rings)

    def uav(centre: np.ndarray, z: float) -> np.ndarray:
        return np.column_stack([centre + offA, np.full(offA.shape[0], z)])

    # the starts hover 1 m up: vertically they need only the planning radius
    low = min(need_uav, UAV_START_ALTITUDE_M - 0.1)
    checks = [
        _slots_free(world, uav(base, UAV_START_ALTITUDE_M), low),  # UAV starts
        _slots_free(world, uav(site, UAV_START_ALTITUDE_M), low),  # UAV starts ("rescue")
        _slots_free(world, uav(base, UAV_FORMATION_ALTITUDE_M), need_uav),  # rescue goal
        _slots_free(world, uav(site, UAV_FORMATION_ALTITUDE_M), need_uav),  # search goal
        _slots_free(world, site + offG, need_ugv),  # UGV starts
        _slots_free(world, base + offG, need_ugv),  # rescue goal
    ]
    return all(checks)


def _open_world(side: float) -> tuple[World, list[dict[str, Any]]]:
    obs = []
    for (x0, y0, x1, y1), h in OPEN_OBSTACLES:
        obs.append({"min_m": [x0 * side, y0 * side, 0.0], "max_m": [x1 * side, y1 * side, h]})
    arr = np.array([[*o["min_m"], *o["max_m"]] for o in obs])
    return World(size_m=(side, side, WORKSPACE_HEIGHT_M), obstacles=arr), obs


Box = tuple[tuple[float, ...], tuple[float, ...]]
Point2 = tuple[float, float]


@lru_cache(maxsize=1)
def sar_layout() -> tuple[Point2, tuple[Box, ...], Point2, Point2]:
    """(size xy, obstacles, base, site) of the bundled search-and-rescue scenario.

    The base is the centre of its last (rescue) goal, the site that of its first
    (search) goal; read from the bundled file, so the generator follows its edits.
    """
    sc = load_scenario(SAR_SCENARIO)
    size = (float(sc.workspace.size_m[0]), float(sc.workspace.size_m[1]))
    obs = tuple((tuple(o.min_m), tuple(o.max_m)) for o in sc.workspace.obstacles)
    site = tuple(sc.mission.stages[0].goal.center_m)
    base = tuple(sc.mission.stages[-1].goal.center_m)
    return size, obs, (float(base[0]), float(base[1])), (float(site[0]), float(site[1]))


def _sar_world(scale: float) -> tuple[World, list[dict[str, Any]]]:
    size_xy, layout, _, _ = sar_layout()
    obs = []
    for lo, hi in layout:
        obs.append(
            {
                "min_m": [lo[0] * scale, lo[1] * scale, lo[2]],
                "max_m": [hi[0] * scale, hi[1] * scale, hi[2]],
            }
        )
    arr = np.array([[*o["min_m"], *o["max_m"]] for o in obs]).reshape(-1, 6)
    size = (size_xy[0] * scale, size_xy[1] * scale, WORKSPACE_HEIGHT_M)
    return World(size_m=size, obstacles=arr), obs


def _round(v: float) -> float:
    return float(round(v, 6))


def team_scenario(
    n_robots: int,
    *,
    seed: int = 0,
    world: WorldKind = "open",
    samples_per_cycle: int = 20,
    initial_samples: int = 200,
    max_duration_s: float = 300.0,
    noise: Literal["none", "default", "paper"] = "default",
    heuristic: Literal["euclidean", "geodesic"] = "euclidean",
    max_nodes: int = 50000,
    slack_m: float = 0.5,
    mission: MissionKind = "search-rescue",
    name: str | None = None,
) -> Scenario:
    """A validated search-and-rescue scenario for ``n_robots`` robots (see module doc).

    Parameters
    ----------
    n_robots : int
        Team size, >= 2: ``ceil(n/2)`` UAVs and ``floor(n/2)`` UGVs.
    seed : int
        Scenario seed (S(k), sensor noise).
    world : "open" or "sar"
        Obstacle-light square world scaled with the team, or the bundled layout
        (scaled up only when the team does not fit).
    samples_per_cycle, initial_samples, max_nodes, heuristic
        Planner settings (``heuristic`` defaults to the paper's Euclidean cost-to-go,
        whose set-up cost does not grow with the world).
    max_duration_s : float
        Mission time limit (s).
    noise : str
        Noise profile.
    slack_m : float
        Extra spacing between formation slots beyond ``rho + pair_margin`` (m).
    mission : "search-rescue" or "rescue"
        The paper's two stages, or only the rescue stage: every robot starts at the
        site (UAVs on their rings 1 m above the UGVs) and the whole team is in the tree
        from the first cycle (what the scaling benchmarks of :mod:`mrptree.bench` use).
    name : str, optional
        Scenario name (default ``team{n}_{world}``).

    Returns
    -------
    Scenario
        Passed :func:`~mrptree.scenario.parse_scenario` (schema and semantic checks).

    Raises
    ------
    ConfigurationError (a ValueError)
        ``n_robots < 2``, an unknown world, or a negative slack.
    """
    if world not in ("open", "sar"):
        raise ConfigurationError(f"world must be 'open' or 'sar', got {world!r}")
    if mission not in ("search-rescue", "rescue"):
        raise ConfigurationError(f"mission must be 'search-rescue' or 'rescue', got {mission!r}")
    if slack_m < 0 or not math.isfinite(slack_m):
        raise ConfigurationError(f"slack_m must be a finite number >= 0, got {slack_m}")
    n_uav, n_ugv = split_team(int(n_robots))
    cons = Constraints()
    uav_p, ugv_p = QuadrotorParams(), CarParams()
    spacing_uav = cons.uav_rho_m + cons.pair_margin_m + slack_m
    spacing_ugv = cons.ugv_rho_m + cons.pair_margin_m + slack_m
    uav_rings = ring_layout(n_uav, spacing_uav, UAV_BASE_RADIUS_M)
    ugv_rings = ring_layout(n_ugv, spacing_ugv, UGV_BASE_RADIUS_M)
    r_out = max(outer_radius(uav_rings), outer_radius(ugv_rings))
    need_uav = uav_p.radius_m + cons.obstacle_margin_m + FIT_CLEARANCE_M
    need_ugv = ugv_p.radius_m + cons.obstacle_margin_m + FIT_CLEARANCE_M
    # the sample box of a stage is [R + 0.5, size - R - 0.5] (formation.build_formation):
    # keep the base and site centres well inside it
    edge = r_out + need_ugv + 1.0

    if world == "open":
        side = max(MIN_SIDE_M, 3.0 * 2.0 * r_out)
        for _ in range(200):
            w, obstacles = _open_world(side)
            m = max(OPEN_BASE_FRACTION * side, edge)
            base = np.array([m, m])
            site = np.array([side - m, side - m])
            if _fits(w, base, site, uav_rings, ugv_rings, need_uav, need_ugv):
                break
            side *= 1.05
        else:  # pragma: no cover - the open world always fits eventually
            raise AssertionError("could not fit the team in the open world")
        size = (side, side, WORKSPACE_HEIGHT_M)
        scale = side / MIN_SIDE_M
    else:
        scale = 1.0
        size_xy, _, base_xy, site_xy = sar_layout()
        for _ in range(200):
            w, obstacles = _sar_world(scale)
            base = np.array(base_xy) * scale
            site = np.array(site_xy) * scale
            sz = np.array(size_xy) * scale
            if min(base.min(), site.min(), (sz - base).min(), (sz - site).min()) >= edge and _fits(
                w, base, site, uav_rings, ugv_rings, need_uav, need_ugv
            ):
                break
            scale *= 1.05
        else:  # pragma: no cover
            raise AssertionError("could not fit the team in the sar world")
        size = (size_xy[0] * scale, size_xy[1] * scale, WORKSPACE_HEIGHT_M)

    yaw_ugv = math.atan2(base[1] - site[1], base[0] - site[0])
    groups: list[dict[str, Any]] = []
    robots: list[dict[str, Any]] = []
    uav_groups = [f"air{k}" for k in range(len(uav_rings))]
    ugv_groups = [f"ground{k}" for k in range(len(ugv_rings))]
    for gname, ring in zip(uav_groups, uav_rings, strict=True):
        groups.append(
            {
                "name": gname,
                "type": "uav",
                "radius_m": _round(ring.radius_m),
                "phase_rad": _round(ring.phase_rad),
                "speed_m_s": 1.5,
                "gain_1_s": 1.0,
                "altitude_m": UAV_FORMATION_ALTITUDE_M,
            }
        )
    for gname, ring in zip(ugv_groups, ugv_rings, strict=True):
        groups.append(
            {
                "name": gname,
                "type": "ugv",
                "radius_m": _round(ring.radius_m),
                "phase_rad": _round(ring.phase_rad),
                "speed_m_s": 0.8,
                "gain_1_s": 1.0,
            }
        )
    # starts from the rounded ring parameters, so they equal the formation slots
    rounded_uav = [Ring(g.count, _round(g.radius_m), _round(g.phase_rad)) for g in uav_rings]
    rounded_ugv = [Ring(g.count, _round(g.radius_m), _round(g.phase_rad)) for g in ugv_rings]
    posA = (base if mission == "search-rescue" else site) + ring_offsets(rounded_uav)
    posG = site + ring_offsets(rounded_ugv)
    i = 0
    for gname, ring in zip(uav_groups, uav_rings, strict=True):
        for _ in range(ring.count):
            robots.append(
                {
                    "name": f"uav{i}",
                    "type": "uav",
                    "group": gname,
                    "start": [float(posA[i, 0]), float(posA[i, 1]), UAV_START_ALTITUDE_M],
                }
            )
            i += 1
    j = 0
    for gname, ring in zip(ugv_groups, ugv_rings, strict=True):
        for _ in range(ring.count):
            robots.append(
                {
                    "name": f"ugv{j}",
                    "type": "ugv",
                    "group": gname,
                    "start": [float(posG[j, 0]), float(posG[j, 1])],
                    "yaw_rad": _round(yaw_ugv),
                }
            )
            j += 1
    goal_uav = max(5.0, outer_radius(uav_rings) + GOAL_EXTRA_M)
    goal_all = max(5.0, r_out + GOAL_EXTRA_M)
    name = name or f"team{n_robots}_{world}" + ("" if mission == "search-rescue" else "_rescue")
    search = {
        "name": "search",
        "groups": uav_groups,
        "formation": "separate",
        "sample_altitude_m": list(SAMPLE_ALTITUDE_M),
        "goal": {"center_m": [float(site[0]), float(site[1])], "radius_m": goal_uav},
    }
    rescue = {
        "name": "rescue",
        "groups": uav_groups + ugv_groups,
        "formation": "air-ground",
        "goal": {"center_m": [float(base[0]), float(base[1])], "radius_m": goal_all},
    }
    stages = [search, rescue] if mission == "search-rescue" else [rescue]
    data: dict[str, Any] = {
        "name": name,
        "description": (
            f"{'Search and rescue' if mission == 'search-rescue' else 'Rescue'}, "
            f"{n_uav} UAV(s) + {n_ugv} UGV(s) in "
            f"{len(uav_rings)} + {len(ugv_rings)} concentric ring(s), {world} world "
            f"{size[0]:.1f} x {size[1]:.1f} x {size[2]:.1f} m (scale {scale:.3f})"
        ),
        "seed": int(seed),
        "workspace": {"size_m": [float(s) for s in size], "obstacles": obstacles},
        "timing": {"cycle_s": 0.1, "control_dt_s": 0.02, "max_duration_s": float(max_duration_s)},
        "noise": {"profile": noise},
        "planner": {
            "samples_per_cycle": int(samples_per_cycle),
            "initial_samples": int(initial_samples),
            "horizon_s": 3.0,
            "alpha": 0.1,
            "sampler": "philox",
            "goal_bias": 0.1,
            "max_nodes": int(max_nodes),
            "heuristic": heuristic,
            "lazy_check_s": 1.0,
        },
        "constraints": {
            "uav_rho_m": cons.uav_rho_m,
            "ugv_rho_m": cons.ugv_rho_m,
            "pairs": "same-type",
        },
        "groups": groups,
        "robots": robots,
        "mission": {"stages": stages},
    }
    return parse_scenario(data, f"<team_scenario n={n_robots} world={world} mission={mission}>")


def min_start_separation(sc: Scenario) -> dict[str, float]:
    """Smallest start distance between same-type robots, per type (inf for one robot)."""
    out = {}
    for kind in ("uav", "ugv"):
        p = np.array([r.start for r in sc.robots if r.type == kind], dtype=float)
        if p.shape[0] < 2:
            out[kind] = math.inf
            continue
        from scipy.spatial import cKDTree

        d, _ = cKDTree(p).query(p, k=2)
        out[kind] = float(d[:, 1].min())
    return out


__all__ = [
    "Ring",
    "min_start_separation",
    "ring_capacity",
    "ring_layout",
    "ring_offsets",
    "split_team",
    "team_scenario",
]
