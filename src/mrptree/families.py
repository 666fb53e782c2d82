"""Scenario families: seeded scenarios that nobody tuned the planner for.

:func:`generate` builds scenario ``index`` of a family from ``(family, index, seed)``
alone, through :func:`mrptree.scenario.parse_scenario` (so every check of a scenario file
applies); :func:`mrptree.scenario.scenario_toml` writes it as a file a user can open, and
``mrptree generate FAMILY --out DIR`` does both (see ``docs/families.md``).

Each family is a kind of situation (:data:`FAMILY_INFO` says which):

* ``clutter``: random boxes at several densities, some low enough to fly over;
* ``corridor``: corridors (straight with a narrow section, one jog, an S of two jogs)
  that the whole formation must follow;
* ``pillars``: pillar forests of several pitches;
* ``deck``: decks and overhangs: the UAVs pass under them or around, the cars under;
* ``headings``: cars at random headings, one facing a wall 2 m ahead, one nosed into a
  corner, open space behind them;
* ``scattered``: starts off the formation slots (in a region, or on two rings for a
  one-circle group);
* ``uav_only`` / ``ugv_only``: one robot type, waypoint stages;
* ``multistage``: 3 or 4 stages mixing ``separate`` and ``air-ground`` formations;
* ``sizes``: teams from 1 + 1 to 8 + 16 robots in worlds up to 60 x 60 x 8 m;
* ``infeasible``: a goal walled off on every side, or every passage narrower than the
  formation (``intended_feasible`` False).

How a scenario is made feasible *by construction* (the label ``intended_feasible``,
independent of :func:`feasibility`, which tests it): every stage gets a *lane*, a
polyline from where its formation starts to its goal, and no obstacle that blocks the
stage's robots comes closer to the lane than the formation's extent (outermost slot +
planning radius) plus :data:`LANE_SLACK_M`. An obstacle blocks cars when its base is
below :data:`~mrptree.world.GROUND_CLEARANCE_M` and blocks UAVs unless they clear it, by
their planning radius plus 0.2 m, at one altitude the stage flies at (the formation's
altitude in ``air-ground``, one of the sampled altitudes in ``separate``). Infeasible
scenarios close every way with full-height walls.

Every scenario takes timing, noise, planner and constraints from the bundled
``sar_1uav_4ugv`` (``max_duration_s``: 3 x the straight-line stage distances over the
formation speeds + 60 s, at most 400 s); its starts keep each robot's planning radius
(body + obstacle margin) clear of obstacles and same-type pairs ``rho + pair_margin``
apart, and its formation groups keep their slots that far apart (``Team.formation_fit``).
A draw that breaks one of these is drawn again from the next sub-seed.

Examples
--------
>>> g = generate("clutter", 3)
>>> g.scenario.name, g.intended_feasible, g.feasible
('clutter-003', True, True)
"""

from __future__ import annotations

import itertools
import math
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from mrptree.errors import ConfigurationError, MrptreeError, ScenarioError
from mrptree.formation import circle_offsets
from mrptree.mission import reachability
from mrptree.models.car import CarParams
from mrptree.models.quadrotor import QuadrotorParams
from mrptree.scenario import Scenario, load_scenario, parse_scenario
from mrptree.team import Team
from mrptree.teamgen import UAV_BASE_RADIUS_M, UGV_BASE_RADIUS_M, Ring, ring_layout
from mrptree.world import GROUND_CLEARANCE_M

FAMILY_INFO: dict[str, str] = {
    "clutter": "random boxes at 4 densities, some low enough for the UAVs to fly over",
    "corridor": "corridors (straight with a narrow part, one jog, an S) the formation follows",
    "pillars": "pillar forests of 4 pitches, one lane left wide enough for the formation",
    "deck": "decks and overhangs: UAVs under or around them, cars drive under",
    "headings": "cars at random headings, facing a wall 2 m ahead, nosed into a corner",
    "scattered": "starts off the formation slots: in a region, or on two rings",
    "uav_only": "UAVs only, waypoint stages over boxes of mixed heights",
    "ugv_only": "cars only, waypoint stages among boxes and decks",
    "multistage": "3 or 4 stages mixing separate and air-ground formations",
    "sizes": "teams of 1+1 .. 8+16 robots in worlds up to 60 x 60 x 8 m",
    "infeasible": "goal walled off, or every passage narrower than the formation",
}
"""Every family and the situation it builds."""

FAMILIES: tuple[str, ...] = tuple(FAMILY_INFO)
"""Names of the scenario families, in documentation order."""

DEFAULTS_SCENARIO = "sar_1uav_4ugv"
"""Bundled scenario whose timing, noise, planner and constraints every family uses."""
SLOT_SLACK_M = 0.3
"""Formation slots are this much further apart than rho + pair margin."""
LANE_SLACK_M = 0.6
"""Clearance, beyond every slot's planning radius, kept along each stage's lane."""
ALTITUDE_SLACK_M = 0.2
"""Vertical clearance, beyond the UAV's planning radius, for an obstacle not to block it."""
KEEP_SLACK_M = 0.5
"""Obstacles keep this much more than the planning radius from every start."""
UAV_START_Z_M = 1.0
AIR_ALTITUDE_M = 3.0
UAV_SPEED_M_S = 1.5
UGV_SPEED_M_S = 0.8
MAX_DURATION_S = 400.0
MAX_TRIES = 64
SIZES: tuple[tuple[int, int], ...] = ((1, 1), (1, 2), (2, 4), (3, 6), (4, 8), (6, 12), (8, 16))
"""(UAVs, UGVs) of the ``sizes`` family, by ``index % 7``."""


@dataclass(frozen=True)
class Generated:
    """One generated scenario and what is known about it.

    ``feasible``/``reason`` come from :func:`feasibility` (independent of the planner);
    ``intended_feasible`` is what the generator built it to be.
    """

    family: str
    index: int
    scenario: Scenario
    feasible: bool
    reason: str | None
    intended_feasible: bool


def generate(family: str, index: int, seed: int = 0) -> Generated:
    """Scenario ``index`` of ``family``; the same ``(family, index, seed)`` gives the same
    scenario (and the same TOML text) in every process.

    Raises
    ------
    ConfigurationError
        An unknown family (the message names the allowed ones), or a negative index or
        seed.
    """
    if family not in FAMILY_INFO:
        raise ConfigurationError(
            f"unknown scenario family {family!r}; allowed: {', '.join(FAMILIES)}"
        )
    for what, v in (("index", index), ("seed", seed)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ConfigurationError(f"{what} must be an integer >= 0, got {v!r}")
    index, seed = int(index), int(seed)
    key = zlib.crc32(family.encode())
    name = f"{family}-{index:03d}" + (f"-s{seed}" if seed else "")
    sc_seed = int(np.random.SeedSequence([seed, key, index]).generate_state(1)[0])
    last = ""
    for sub in range(MAX_TRIES):
        rng = np.random.default_rng(np.random.SeedSequence([seed, key, index, sub]))
        try:
            b = _Builder(rng)
            text, intended = _BUILDERS[family](b, index)
            head = (
                f"{text} Family {family!r}, index {index}, seed {seed}"
                + (f" (sub-seed {sub})" if sub else "")
                + f"; built to be {'feasible' if intended else 'infeasible'}."
            )
            sc = parse_scenario(b.data(name, head, sc_seed), f"<family {family} {index}>")
        except _Retry as e:
            last = str(e)
            continue
        except ScenarioError as e:  # pragma: no cover - the builders' checks are stricter
            last = str(e)
            continue
        problem = start_problem(sc)
        if problem is not None:  # pragma: no cover - the builders keep starts apart
            last = problem
            continue
        ok, reason = feasibility(sc)
        return Generated(family, index, sc, ok, reason, intended)
    raise ConfigurationError(  # pragma: no cover - every family fits well within its tries
        f"family {family!r} index {index} seed {seed}: no valid draw in {MAX_TRIES} "
        f"sub-seeds (last: {last})"
    )


def family_scenarios(family: str, n: int, seed: int = 0) -> list[Generated]:
    """Scenarios ``0 .. n-1`` of ``family`` (see :func:`generate`)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ConfigurationError(f"n must be an integer >= 0, got {n!r}")
    return [generate(family, i, seed) for i in range(int(n))]


def feasibility(sc: Scenario) -> tuple[bool, str | None]:
    """Whether the scenario's mission can be done at all, without running the planner.

    Infeasible: a formation group whose slots are closer than its pairs' planning distance
    (:meth:`~mrptree.team.Team.formation_fit`), a stage the formation code cannot build,
    a stage whose formation does not fit at its start centre, or a goal the formation
    cannot reach through the free space its planning margins leave
    (:func:`~mrptree.mission.reachability`, which says where the way ends). The reason
    joins every problem with ``"; "``; None when feasible.
    """
    try:
        team = Team(sc)
        fits = team.formation_fit()
        reach = reachability(team)
    except MrptreeError as e:
        return False, str(e)
    reasons = [
        f"group {f['group']!r}: formation slots {f['spacing_m']:.2f} m apart, its pairs "
        f"need {f['needed_m']:.2f} m"
        for f in fits
        if not f["fits"]
    ]
    reasons += [r["reason"] for r in reach if r["reason"] is not None]
    return (not reasons), ("; ".join(reasons) or None)


def start_problem(sc: Scenario) -> str | None:
    """Why the starts are not clear (None when they are): a robot whose planning radius
    (body + obstacle margin) touches an obstacle or a wall, or two robots of a type closer
    than ``rho + pair_margin``."""
    team = Team(sc)
    world = team.world
    margin = float(sc.constraints.obstacle_margin_m)
    pm = float(sc.constraints.pair_margin_m)
    for i, r in enumerate(sc.robots):
        rad = sc.robot_params(i).radius_m + margin
        if not bool(world.is_free(np.asarray(r.start, dtype=float), rad)):
            return f"{r.name} at {list(r.start)}: not clear by its planning radius {rad} m"
    for kind in ("uav", "ugv"):
        idx = [i for i, r in enumerate(sc.robots) if r.type == kind]
        p = np.array([sc.robots[i].start for i in idx], dtype=float)
        need = sc.rho(kind) + pm
        for a in range(len(idx) - 1):
            d = np.linalg.norm(p[a + 1 :] - p[a], axis=1)
            if d.size and float(d.min()) < need - 1e-9:
                b = idx[a + 1 + int(np.argmin(d))]
                return (
                    f"{sc.robots[idx[a]].name} and {sc.robots[b].name} start "
                    f"{float(d.min()):.2f} m apart (< {need} m)"
                )
    return None


# -- building blocks ----------------------------------------------------------------------


class _Retry(Exception):
    """This draw does not fit; the generator draws again from the next sub-seed."""


@lru_cache(maxsize=1)
def _defaults() -> Scenario:
    return load_scenario(DEFAULTS_SCENARIO)


@dataclass
class _Part:
    """A team part: the robots of one type that move as one formation (its groups are
    concentric rings about the same centre)."""

    kind: str
    groups: list[str]
    group_of: list[str]
    offsets: np.ndarray
    radius: float
    extent: float
    altitude: float | None = None

    @property
    def n(self) -> int:
        return len(self.group_of)


@dataclass
class _Lane:
    pts: np.ndarray
    half: float
    has_ugv: bool
    uav_level: float | None

    def blocked_by(self, z0: float, z1: float) -> bool:
        """Whether a box from height ``z0`` to ``z1`` is in the way of the lane's robots."""
        if self.has_ugv and z0 < GROUND_CLEARANCE_M:
            return True
        if self.uav_level is not None:
            clear = planning_radius("uav") + ALTITUDE_SLACK_M
            if not (self.uav_level + clear <= z0 or self.uav_level - clear >= z1):
                return True
        return False


def planning_radius(kind: str) -> float:
    """Body radius + the bundled obstacle margin of a default UAV or car (m)."""
    body = QuadrotorParams().radius_m if kind == "uav" else CarParams().radius_m
    return float(body + _defaults().constraints.obstacle_margin_m)


Vec = Sequence[float] | np.ndarray


@dataclass
class _Builder:
    rng: np.random.Generator
    size: tuple[float, float, float] = (40.0, 40.0, 5.0)
    boxes: list[tuple[tuple[float, ...], tuple[float, ...]]] = field(default_factory=list)
    lanes: list[_Lane] = field(default_factory=list)
    keep: list[tuple[float, float, float]] = field(default_factory=list)
    groups: list[dict[str, Any]] = field(default_factory=list)
    robots: list[dict[str, Any]] = field(default_factory=list)
    stages: list[dict[str, Any]] = field(default_factory=list)
    travel_s: float = 0.0
    counts: dict[str, int] = field(default_factory=lambda: {"uav": 0, "ugv": 0})

    # -- numbers ---------------------------------------------------------------------------
    def u(self, lo: float, hi: float) -> float:
        if hi < lo:
            raise _Retry(f"empty range {lo:.2f} .. {hi:.2f}")
        return float(self.rng.uniform(lo, hi))

    def i(self, lo: int, hi: int) -> int:
        """An integer in lo .. hi (both included)."""
        return int(self.rng.integers(lo, hi + 1))

    def world(self, sx: float, sy: float, sz: float = 5.0) -> None:
        self.size = (float(round(sx)), float(round(sy)), float(sz))

    @staticmethod
    def rad(kind: str) -> float:
        return planning_radius(kind)

    @staticmethod
    def spacing(kind: str) -> float:
        c = _defaults().constraints
        rho = c.uav_rho_m if kind == "uav" else c.ugv_rho_m
        return float(rho + c.pair_margin_m)

    # -- team ------------------------------------------------------------------------------
    def part(
        self,
        kind: str,
        n: int,
        label: str,
        altitude: float = AIR_ALTITUDE_M,
        min_radius: float = 0.0,
    ) -> _Part:
        """Groups for ``n`` robots of ``kind``: one circle (radius a little above what its
        slots need, random phase) for a small team, concentric rings for a large one."""
        sp = self.spacing(kind) + SLOT_SLACK_M
        base = UAV_BASE_RADIUS_M if kind == "uav" else UGV_BASE_RADIUS_M
        if n <= (8 if kind == "uav" else 9):
            r = base if n == 1 else max(base, min_radius, sp / (2.0 * math.sin(math.pi / n)))
            r += self.u(0.0, 0.5)
            rings = [Ring(n, r, self.u(0.0, 2.0 * math.pi / n))]
        else:
            turn = self.u(0.0, 2.0 * math.pi)
            rings = [
                Ring(g.count, g.radius_m, g.phase_rad + turn) for g in ring_layout(n, sp, base)
            ]
        names = [label] if len(rings) == 1 else [f"{label}{k}" for k in range(len(rings))]
        offs, group_of = [], []
        r_out = 0.0
        for gname, g in zip(names, rings, strict=True):
            radius = math.ceil(g.radius_m * 1000.0) / 1000.0
            phase = round(g.phase_rad % (2.0 * math.pi), 4)
            grp: dict[str, Any] = {
                "name": gname,
                "type": kind,
                "radius_m": radius,
                "phase_rad": phase,
                "speed_m_s": UAV_SPEED_M_S if kind == "uav" else UGV_SPEED_M_S,
                "gain_1_s": 1.0,
            }
            if kind == "uav":
                grp["altitude_m"] = float(altitude)
            self.groups.append(grp)
            offs.append(circle_offsets(g.count, radius, phase))
            group_of += [gname] * g.count
            if g.count > 1:
                r_out = max(r_out, radius)
        return _Part(
            kind,
            names,
            group_of,
            np.concatenate(offs),
            r_out,
            r_out + self.rad(kind),
            float(altitude) if kind == "uav" else None,
        )

    def _robot(self, part: _Part, k: int, xy: Vec, yaw: float, z: float | None) -> None:
        kind = part.kind
        name = f"{kind}{self.counts[kind]}"
        self.counts[kind] += 1
        start = [round(float(xy[0]), 4), round(float(xy[1]), 4)]
        if kind == "uav":
            start.append(round(float(UAV_START_Z_M if z is None else z), 4))
        self.robots.append(
            {
                "name": name,
                "type": kind,
                "group": part.group_of[k],
                "start": start,
                "yaw_rad": round(float(math.remainder(yaw, 2.0 * math.pi)), 4),
            }
        )
        self.keep.append((float(xy[0]), float(xy[1]), self.rad(kind) + KEEP_SLACK_M))

    def on_slots(self, part: _Part, centre: Vec, yaw: float = 0.0, jitter: float = 0.0) -> None:
        """Robots on their formation slots about ``centre`` (UAVs hovering 1 m up); cars
        head ``yaw`` give or take ``jitter``."""
        c = np.asarray(centre, dtype=float)
        for k in range(part.n):
            y = 0.0 if part.kind == "uav" else yaw + self.u(-jitter, jitter)
            self._robot(part, k, c + part.offsets[k], y, None)

    def scatter(
        self,
        part: _Part,
        centre: Vec,
        spread: float,
        yaw: float | None = None,
        z: tuple[float, float] = (UAV_START_Z_M, UAV_START_Z_M),
    ) -> None:
        """Robots at random points of a disc of radius ``spread`` (then shifted so their
        mean is ``centre``, where the formation's centre starts), pairs at least
        ``rho + pair_margin + 0.2`` apart; cars at random headings unless ``yaw``."""
        need = self.spacing(part.kind) + 0.2
        pts: list[np.ndarray] = []
        for _ in range(4000):
            a, r = self.u(0.0, 2.0 * math.pi), spread * math.sqrt(self.u(0.0, 1.0))
            q = np.array([r * math.cos(a), r * math.sin(a)])
            if all(float(np.linalg.norm(q - p)) >= need for p in pts):
                pts.append(q)
                if len(pts) == part.n:
                    break
        else:
            raise _Retry(f"{part.n} {part.kind}s do not fit in a disc of {spread:.1f} m")
        arr = np.array(pts)
        arr += np.asarray(centre, dtype=float) - arr.mean(axis=0)
        for k in range(part.n):
            h = self.u(-math.pi, math.pi) if yaw is None else yaw
            self._robot(part, k, arr[k], h, self.u(*z) if part.kind == "uav" else None)

    def on_rings(self, part: _Part, centre: Vec, radii: Sequence[float], yaw: float) -> None:
        """Robots on the concentric ``radii`` (inner ones filled first, random phases),
        not on their group's slots."""
        need = self.spacing(part.kind) + 0.1
        left = part.n
        k = 0
        c = np.asarray(centre, dtype=float)
        for j, r in enumerate(radii):
            cap = 1 if r <= 0 else int(math.pi / math.asin(min(1.0, need / (2.0 * r))))
            m = left if j == len(radii) - 1 else min(cap, left)
            if m > cap:
                raise _Retry(f"{m} robots do not fit on a ring of {r} m")
            ph = self.u(0.0, 2.0 * math.pi)
            for q in circle_offsets(m, r, ph) if m > 1 or r > 0 else np.zeros((m, 2)):
                self._robot(part, k, c + q, yaw + self.u(-0.3, 0.3), None)
                k += 1
            left -= m
            if left == 0:
                break
        if left:
            raise _Retry("rings too small")  # pragma: no cover - the last ring takes the rest

    # -- obstacles -------------------------------------------------------------------------
    def lane(
        self,
        pts: Sequence[Vec] | np.ndarray,
        parts: Sequence[_Part],
        uav_level: float | None = None,
    ) -> None:
        """Keep a lane for a stage's formation along the polyline ``pts``: obstacles that
        block its robots stay its extent + LANE_SLACK_M away. ``uav_level``: the altitude
        its UAVs fly at (air-ground: the formation's; separate: one sampled altitude)."""
        ext = max(p.extent for p in parts)
        arr = np.asarray(pts, dtype=float).reshape(-1, 2)
        m = ext + LANE_SLACK_M
        sx, sy, sz = self.size
        if (
            np.any(arr < m - 1e-9)
            or np.any(arr[:, 0] > sx - m + 1e-9)
            or np.any(arr[:, 1] > sy - m + 1e-9)
        ):
            raise _Retry("a lane point is too close to the workspace walls")
        has_uav = any(p.kind == "uav" for p in parts)
        if has_uav:
            if uav_level is None:
                raise AssertionError("a lane with UAVs needs their altitude")  # pragma: no cover
            room = planning_radius("uav") + ALTITUDE_SLACK_M
            if not room <= uav_level <= sz - room:
                raise AssertionError(f"UAV altitude {uav_level} leaves no room")  # pragma: no cover
        self.lanes.append(
            _Lane(arr, m, any(p.kind == "ugv" for p in parts), uav_level if has_uav else None)
        )

    def keep_out(self, xy: Vec, radius: float) -> None:
        self.keep.append((float(xy[0]), float(xy[1]), float(radius)))

    def fits(self, lo: Vec, hi: Vec) -> bool:
        for ln in self.lanes:
            if ln.blocked_by(lo[2], hi[2]) and _poly_rect_dist(ln.pts, lo, hi) < ln.half:
                return False
        return all(_pt_rect_dist((x, y), lo, hi) >= r for x, y, r in self.keep)

    def box(self, lo: Vec, hi: Vec, required: bool = False) -> bool:
        """Add the box ``lo``..``hi`` (clipped to the workspace, rounded to cm) when it keeps
        clear of every lane and start; a ``required`` one that does not: draw again."""
        top = np.asarray(self.size)
        a = np.round(np.clip(np.asarray(lo, dtype=float), 0.0, top), 2)
        b = np.round(np.clip(np.asarray(hi, dtype=float), 0.0, top), 2)
        if np.any(b - a < 0.05):
            return False
        if not self.fits(a, b):
            if required:
                raise _Retry(f"box {a.tolist()}..{b.tolist()} is in the way of a lane")
            return False
        self.boxes.append((tuple(a.tolist()), tuple(b.tolist())))
        return True

    def clutter(
        self,
        density: float,
        low_fraction: float,
        side: tuple[float, float] = (1.0, 5.0),
        low_top: tuple[float, float] = (0.8, 1.8),
        tall_top: tuple[float, float] = (3.0, 5.0),
        tries: int = 600,
    ) -> tuple[int, int, float]:
        """Random boxes until ``density`` of the floor is covered (or ``tries`` run out);
        ``low_fraction`` of them low. Returns (boxes, low boxes, covered fraction)."""
        sx, sy, sz = self.size
        target = density * sx * sy
        area, n, low = 0.0, 0, 0
        for _ in range(tries):
            if area >= target:
                break
            w, d = self.u(*side), self.u(*side)
            x0, y0 = self.u(-0.5, sx - w + 0.5), self.u(-0.5, sy - d + 0.5)
            is_low = self.u(0.0, 1.0) < low_fraction
            top = self.u(*low_top) if is_low else min(self.u(*tall_top), sz)
            if self.box((x0, y0, 0.0), (x0 + w, y0 + d, top)):
                area += w * d
                n += 1
                low += is_low
        return n, low, area / (sx * sy)

    # -- mission ---------------------------------------------------------------------------
    def point(self, margin: float, fx: tuple[float, float], fy: tuple[float, float]) -> np.ndarray:
        """A random point in the fractions ``fx``, ``fy`` of the workspace, ``margin`` from
        its walls."""
        sx, sy, _ = self.size
        x = self.u(max(margin, fx[0] * sx), min(sx - margin, fx[1] * sx))
        y = self.u(max(margin, fy[0] * sy), min(sy - margin, fy[1] * sy))
        return np.array([round(x, 2), round(y, 2)])

    def via(self, k: int, margin: float) -> list[np.ndarray]:
        return [self.point(margin, (0.0, 1.0), (0.0, 1.0)) for _ in range(k)]

    def corners(self, margin: float) -> tuple[np.ndarray, np.ndarray]:
        """Two points in opposite thirds of the workspace (which pair of corners: random)."""
        a = self.point(margin, (0.0, 0.33), (0.0, 0.33))
        b = self.point(margin, (0.67, 1.0), (0.67, 1.0))
        sx = self.size[0]
        if self.u(0.0, 1.0) < 0.5:
            a[0], b[0] = sx - a[0], sx - b[0]
        if self.u(0.0, 1.0) < 0.5:
            a, b = b, a
        return a, b

    def stage(
        self,
        name: str,
        parts: Sequence[_Part],
        formation: str,
        start: Vec,
        goal: Vec,
        goal_r: float | None = None,
        sample_altitude: tuple[float, float] | None = None,
    ) -> None:
        radius = max(p.radius for p in parts)
        r = goal_r if goal_r is not None else max(5.0, radius + 3.0)
        st: dict[str, Any] = {
            "name": name,
            "groups": [g for p in parts for g in p.groups],
            "formation": formation,
            "goal": {
                "center_m": [round(float(goal[0]), 3), round(float(goal[1]), 3)],
                "radius_m": round(float(r), 3),
            },
        }
        if sample_altitude is not None:
            st["sample_altitude_m"] = [float(sample_altitude[0]), float(sample_altitude[1])]
        self.stages.append(st)
        speed = min(UAV_SPEED_M_S if p.kind == "uav" else UGV_SPEED_M_S for p in parts)
        self.travel_s += float(np.hypot(goal[0] - start[0], goal[1] - start[1])) / speed

    def air_levels(self, lo: float = 1.5) -> tuple[tuple[float, float], float, float]:
        """(sample altitude range of a separate UAV stage, its low and its upper-middle
        level): two of the altitudes the geodesic field tries (it tries 4, evenly spaced)."""
        hi = self.size[2] - 1.0
        return (lo, hi), lo, lo + 2.0 * (hi - lo) / 3.0

    def data(self, name: str, description: str, seed: int) -> dict[str, Any]:
        d = _defaults()
        dur = min(MAX_DURATION_S, float(math.ceil(3.0 * self.travel_s + 60.0)))
        return {
            "name": name,
            "description": description,
            "seed": seed,
            "workspace": {
                "size_m": list(self.size),
                "obstacles": [{"min_m": list(a), "max_m": list(b)} for a, b in self.boxes],
            },
            "timing": {
                "cycle_s": d.timing.cycle_s,
                "control_dt_s": d.timing.control_dt_s,
                "max_duration_s": dur,
            },
            "noise": d.noise.model_dump(exclude_none=True),
            "planner": d.planner.model_dump(),
            "constraints": d.constraints.model_dump(),
            "groups": self.groups,
            "robots": self.robots,
            "mission": {"stages": self.stages},
        }


def _pt_rect_dist(p: Vec, lo: Vec, hi: Vec) -> float:
    dx = max(lo[0] - p[0], p[0] - hi[0], 0.0)
    dy = max(lo[1] - p[1], p[1] - hi[1], 0.0)
    return math.hypot(dx, dy)


def _pt_seg_dist(p: Vec, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    den = float(ab @ ab)
    t = 0.0 if den == 0.0 else min(max(float((np.asarray(p) - a) @ ab) / den, 0.0), 1.0)
    return float(np.linalg.norm(np.asarray(p) - (a + t * ab)))


def _seg_hits_rect(a: np.ndarray, b: np.ndarray, lo: Vec, hi: Vec) -> bool:
    """Liang-Barsky: does the segment a-b meet the rectangle lo..hi (x, y)?"""
    t0, t1 = 0.0, 1.0
    d = b - a
    for k in range(2):
        for p, q in ((-d[k], a[k] - lo[k]), (d[k], hi[k] - a[k])):
            if p == 0.0:
                if q < 0.0:
                    return False
            else:
                t = q / p
                if p < 0.0:
                    t0 = max(t0, t)
                else:
                    t1 = min(t1, t)
    return t0 <= t1


def _poly_rect_dist(pts: np.ndarray, lo: Vec, hi: Vec) -> float:
    """Exact distance (x, y) from a polyline to an axis-aligned rectangle."""
    corners = ((lo[0], lo[1]), (lo[0], hi[1]), (hi[0], lo[1]), (hi[0], hi[1]))
    best = min(_pt_rect_dist(p, lo, hi) for p in pts)
    for a, b in itertools.pairwise(pts):
        if _seg_hits_rect(a, b, lo, hi):
            return 0.0
        best = min(best, *(_pt_seg_dist(c, a, b) for c in corners))
    return best


def _heading(a: Vec, b: Vec) -> float:
    return math.atan2(b[1] - a[1], b[0] - a[0])


def _complement(
    size: tuple[float, float, float], free: Sequence[tuple[float, float, float, float]]
) -> list[tuple[tuple[float, ...], tuple[float, ...]]]:
    """Full-height boxes filling the workspace outside the rectangles ``free``
    (x0, y0, x1, y1) on a 0.5 m grid: a cell is free when it overlaps one of them. Rows of
    blocked cells are merged into runs and equal runs of consecutive rows into boxes."""
    cell = 0.5
    nx, ny = int(round(size[0] / cell)), int(round(size[1] / cell))
    lo = np.arange(nx) * cell
    blocked = np.ones((nx, ny), dtype=bool)
    ylo = np.arange(ny) * cell
    for x0, y0, x1, y1 in free:
        ix = (lo + cell > x0 + 1e-9) & (lo < x1 - 1e-9)
        iy = (ylo + cell > y0 + 1e-9) & (ylo < y1 - 1e-9)
        blocked[np.ix_(ix, iy)] = False
    out = []
    open_runs: dict[tuple[int, int], int] = {}
    for j in range(ny + 1):
        runs = set()
        if j < ny:
            i = 0
            while i < nx:
                if blocked[i, j]:
                    k = i
                    while k < nx and blocked[k, j]:
                        k += 1
                    runs.add((i, k))
                    i = k
                else:
                    i += 1
        for r in sorted(set(open_runs) - runs):
            j0 = open_runs.pop(r)
            out.append(((r[0] * cell, j0 * cell, 0.0), (r[1] * cell, j * cell, size[2])))
        for r in sorted(runs - set(open_runs)):
            open_runs[r] = j
    return sorted(out)


def _team(
    b: _Builder, n_uav: tuple[int, int], n_ugv: tuple[int, int], **kw: Any
) -> tuple[_Part, _Part]:
    """An ``air`` part of n_uav[0]..n_uav[1] UAVs and a ``ground`` part of cars."""
    return b.part("uav", b.i(*n_uav), "air", **kw), b.part("ugv", b.i(*n_ugv), "ground")


def _count(air: _Part | None, ground: _Part | None) -> str:
    return f"{air.n if air else 0} UAV(s) + {ground.n if ground else 0} UGV(s)"


def _sar(
    b: _Builder, air: _Part, ground: _Part, base: np.ndarray, site: np.ndarray, vias: int = 1
) -> str:
    """The paper's mission: UAVs hover on their slots at the base, cars wait on theirs at
    the site; search (UAVs to the site, separate), rescue (all to the base, air-ground)."""
    m = max(air.extent, ground.extent) + LANE_SLACK_M + 0.5
    via_s = b.via(b.i(0, vias), m)
    via_r = b.via(b.i(0, vias), m)
    b.on_slots(air, base)
    nxt = via_r[0] if via_r else base
    b.on_slots(ground, site, yaw=_heading(site, nxt), jitter=0.4)
    alt, _, upper = b.air_levels()
    goal_r = max(5.0, max(air.radius, ground.radius) + 3.0)
    b.stage("search", [air], "separate", base, site, goal_r, alt)
    b.lane([base, *via_s, site], [air], upper)
    b.stage("rescue", [air, ground], "air-ground", site, base, goal_r)
    b.lane([site, *via_r, base], [air, ground], air.altitude)
    return "search (UAVs to the cars) then rescue (all to the base in air-ground formation)"


# -- the families -------------------------------------------------------------------------

CLUTTER_DENSITIES = (0.05, 0.10, 0.15, 0.20)


def _clutter(b: _Builder, index: int) -> tuple[str, bool]:
    density = CLUTTER_DENSITIES[index % len(CLUTTER_DENSITIES)]
    b.world(b.u(30, 50), b.u(30, 50))
    air, ground = _team(b, (1, 3), (2, 6))
    base, site = b.corners(max(air.extent, ground.extent) + LANE_SLACK_M + 0.5)
    mission = _sar(b, air, ground, base, site)
    n, low, cover = b.clutter(density, 0.4)
    sx, sy, sz = b.size
    return (
        f"{_count(air, ground)} in a {sx:g} x {sy:g} x {sz:g} m world with {n} random boxes "
        f"covering {100 * cover:.0f} % of the floor ({low} low enough for the UAVs to fly "
        f"over); {mission}.",
        True,
    )


def _corridor(b: _Builder, index: int) -> tuple[str, bool]:
    kind = index % 3
    two_stage = (index // 3) % 2 == 1
    air, ground = _team(b, (1, 2), (2, 5))
    ext = max(air.extent, ground.extent)
    w = 2.0 * ext + b.u(2.0, 3.0)
    W, H = b.u(max(30.0, 2.0 * w + 8.0), 45.0), b.u(40.0, 50.0)
    ys, ye = w / 2.0 + b.u(0.5, 2.0), H - w / 2.0 - b.u(0.5, 2.0)
    narrow = None
    if kind == 0:
        x = b.u(w / 2.0 + 1.0, W - w / 2.0 - 1.0)
        pts = [(x, ys), (x, ye)]
        narrow = 2.0 * (ext + LANE_SLACK_M) + b.u(0.4, 1.0)
        shape = f"a straight corridor {w:.1f} m wide, {narrow:.1f} m in its second half"
    else:
        x1 = b.u(w / 2.0 + 0.5, W / 2.0 - 1.0)
        x2 = b.u(max(x1 + w + 3.0, W / 2.0 + 1.0), W - w / 2.0 - 0.5)
        if kind == 1:
            y1 = b.u(0.35 * H, 0.65 * H)
            pts = [(x1, ys), (x1, y1), (x2, y1), (x2, ye)]
            shape = f"a corridor {w:.1f} m wide with one jog (two 90 degree bends)"
        else:
            y1 = b.u(0.25 * H, 0.4 * H)
            y2 = y1 + w + b.u(3.0, 6.0)
            if y2 > ye - w:
                raise _Retry("the S does not fit")
            pts = [(x1, ys), (x1, y1), (x2, y1), (x2, y2), (x1, y2), (x1, ye)]
            shape = f"an S-bend corridor {w:.1f} m wide (four 90 degree bends)"
    P = np.array(pts)
    if b.u(0.0, 1.0) < 0.5:  # mirror
        P[:, 0] = W - P[:, 0]
    if b.u(0.0, 1.0) < 0.5:  # run along x instead of y
        P = P[:, ::-1].copy()
        W, H = H, W
    if b.u(0.0, 1.0) < 0.5:  # the other way
        P = P[::-1].copy()
    P = np.round(P * 2.0) / 2.0  # on the 0.5 m grid of the walls
    b.size = (float(round(W * 2.0) / 2.0), float(round(H * 2.0) / 2.0), 5.0)
    rects = []
    for p, q in itertools.pairwise(P):
        if narrow is not None:  # the second half of a straight corridor is narrower
            mid = 0.5 * (p + q)
            rects += [_seg_rect(p, mid, w / 2.0), _seg_rect(mid, q, narrow / 2.0)]
        else:
            rects.append(_seg_rect(p, q, w / 2.0))
    start, goal = P[0], P[-1]
    goal_r = max(5.0, max(air.radius, ground.radius) + 3.0)
    head = _heading(start, P[1])
    b.on_slots(air, start)
    b.on_slots(ground, start, yaw=head, jitter=0.3)
    if two_stage:
        alt, _, upper = b.air_levels()
        b.stage("scout", [air], "separate", start, goal, goal_r, alt)
        b.lane(P, [air], upper)
        b.stage("convoy", [ground], "separate", start, goal, goal_r)
        b.lane(P, [ground])
        mission = "scout (UAVs through the corridor, separate), then convoy (the cars)"
    else:
        b.stage("transit", [air, ground], "air-ground", start, goal, goal_r)
        b.lane(P, [air, ground], air.altitude)
        mission = "transit of the whole team through it in air-ground formation"
    for lo, hi in _complement(b.size, rects):
        b.box(lo, hi, required=True)
    return (
        f"{_count(air, ground)} in a {b.size[0]:g} x {b.size[1]:g} x 5 m world that is "
        f"{shape}, full-height walls; {mission}.",
        True,
    )


def _seg_rect(p: np.ndarray, q: np.ndarray, half: float) -> tuple[float, float, float, float]:
    return (
        float(min(p[0], q[0]) - half),
        float(min(p[1], q[1]) - half),
        float(max(p[0], q[0]) + half),
        float(max(p[1], q[1]) + half),
    )


PILLAR_PITCHES_M = (3.0, 4.0, 5.0, 6.5)


def _pillars(b: _Builder, index: int) -> tuple[str, bool]:
    pitch = PILLAR_PITCHES_M[index % len(PILLAR_PITCHES_M)]
    b.world(b.u(30, 45), b.u(30, 45))
    air, ground = _team(b, (1, 2), (2, 5))
    m = max(air.extent, ground.extent) + LANE_SLACK_M + 0.5
    a, c = b.corners(m)
    if (index // 4) % 2 == 0:
        b.on_slots(air, a)
        vias = b.via(b.i(1, 2), m)
        b.on_slots(ground, a, yaw=_heading(a, vias[0]), jitter=0.4)
        b.stage("cross", [air, ground], "air-ground", a, c)
        b.lane([a, *vias, c], [air, ground], air.altitude)
        mission = "the whole team crosses the forest in air-ground formation"
    else:
        mission = _sar(b, air, ground, a, c, vias=2)
    sx, sy, sz = b.size
    n = 0
    for gx in np.arange(pitch / 2.0, sx, pitch):
        for gy in np.arange(pitch / 2.0, sy, pitch):
            x, y = gx + b.u(-0.3, 0.3) * pitch, gy + b.u(-0.3, 0.3) * pitch
            s = b.u(0.4, 1.2) / 2.0
            top = sz if b.u(0.0, 1.0) < 0.85 else b.u(1.0, 1.8)
            n += b.box((x - s, y - s, 0.0), (x + s, y + s, top))
    return (
        f"{_count(air, ground)} in a {sx:g} x {sy:g} x {sz:g} m forest of {n} pillars on a "
        f"{pitch:g} m pitch (jittered); {mission}.",
        True,
    )


def _deck(b: _Builder, index: int) -> tuple[str, bool]:
    variant = index % 3
    b.world(b.u(32, 44), b.u(36, 48))
    sx, sy, sz = b.size
    low = variant == 0
    air, ground = _team(b, (1, 3), (2, 5), altitude=1.2 if low else AIR_ALTITUDE_M)
    ext = max(air.extent, ground.extent)
    goal_r = max(5.0, max(air.radius, ground.radius) + 3.0)
    m = ext + LANE_SLACK_M + 0.5
    if variant == 2:  # low tables: cars drive under, UAVs fly over
        base, site = b.corners(m)
        mission = _sar(b, air, ground, base, site)
        n = 0
        for _ in range(b.i(4, 9)):
            w, d = b.u(3.0, 8.0), b.u(3.0, 8.0)
            x0, y0 = b.u(0.0, sx - w), b.u(0.0, sy - d)
            z0 = b.u(0.6, 1.1)
            n += b.box((x0, y0, z0), (x0 + w, y0 + d, z0 + b.u(0.2, 0.6)))
        nb, _, _ = b.clutter(0.04, 0.0, tall_top=(sz, sz))
        return (
            f"{_count(air, ground)} in a {sx:g} x {sy:g} x {sz:g} m world with {n} low decks "
            f"(0.6-1.1 m up: the cars drive under, the UAVs fly over) and {nb} towers; "
            f"{mission}.",
            True,
        )
    # a full-height wall across the world; door A under a deck, (variant 1) gap B open
    depth = b.u(2.0, 6.0)
    ym = b.u(0.45 * sy, 0.55 * sy)
    reach = depth / 2.0 + ext + 1.0
    base = b.point(m, (0.0, 1.0), (0.0, (ym - reach - 2.0) / sy))
    site = b.point(m, (0.0, 1.0), ((ym + reach + 2.0) / sy, 1.0))
    wa = 2.0 * (ext + LANE_SLACK_M) + b.u(0.5, 1.5)
    xa = b.u(m, sx - m)
    doors = [(xa, wa)]
    alt, lo_level, upper = b.air_levels(1.2)
    if variant == 0:
        z0 = b.u(2.5, 3.0)
        b.on_slots(air, base)
        b.on_slots(ground, site, yaw=-math.pi / 2.0, jitter=0.4)
        b.stage("search", [air], "separate", base, site, goal_r, alt)
        b.lane([base, (xa, ym - reach), (xa, ym + reach), site], [air], lo_level)
        b.stage("rescue", [air, ground], "air-ground", site, base, goal_r)
        b.lane([site, (xa, ym + reach), (xa, ym - reach), base], [air, ground], air.altitude)
        text = (
            f"a deck {z0:.1f} m up over the only door: the UAVs fly under it (searching low, "
            "and at 1.2 m in air-ground formation) with the cars"
        )
        mission = "search then rescue, both through the door"
    else:
        z0 = b.u(1.0, 1.6)
        wb = 2.0 * (air.extent + LANE_SLACK_M) + b.u(0.3, 1.0)
        xb = b.u(m, sx - m)
        if abs(xb - xa) < wa / 2.0 + wb / 2.0 + 4.0 + depth:
            raise _Retry("the two doors overlap")
        doors.append((xb, wb))
        b.on_slots(air, base)
        b.on_slots(ground, site, yaw=-math.pi / 2.0, jitter=0.4)
        gate_b = [(xb, ym - reach), (xb, ym + reach)]
        gate_a = [(xa, ym + reach), (xa, ym - reach)]
        b.stage("search", [air], "separate", base, site, goal_r, alt)
        b.lane([base, *gate_b, site], [air], upper)
        b.stage("return", [ground], "separate", site, base, goal_r)
        b.lane([site, *gate_a, base], [ground])
        b.stage("home", [air], "separate", site, base, goal_r, alt)
        b.lane([site, *gate_b[::-1], base], [air], upper)
        text = (
            f"a deck {z0:.1f} m up over door A that only the cars fit under; the UAVs go "
            f"round through gap B ({wb:.1f} m wide)"
        )
        mission = "search (UAVs via B), return (cars under the deck), home (UAVs via B)"
    x = 0.0
    for xc, wd in sorted(doors):
        b.box((x, ym - 0.5, 0.0), (xc - wd / 2.0, ym + 0.5, sz), required=True)
        x = xc + wd / 2.0
    b.box((x, ym - 0.5, 0.0), (sx, ym + 0.5, sz), required=True)
    b.box(
        (xa - wa / 2.0 - 0.5, ym - depth / 2.0, z0),
        (xa + wa / 2.0 + 0.5, ym + depth / 2.0, sz),
        required=True,
    )
    nb, _, _ = b.clutter(0.04, 0.3)
    return (
        f"{_count(air, ground)} in a {sx:g} x {sy:g} x {sz:g} m world cut by a full-height "
        f"wall; {text}; {nb} more boxes; {mission}.",
        True,
    )


def _headings(b: _Builder, index: int) -> tuple[str, bool]:
    b.world(b.u(30, 40), b.u(30, 40))
    sx, sy, sz = b.size
    n_uav = index % 2
    ground = b.part("ugv", b.i(3, 6), "ground")
    air = b.part("uav", 1, "air") if n_uav else None
    # a canonical layout in the south-west corner, then mirrored into a random corner
    fx, fy = b.u(0.0, 1.0) < 0.5, b.u(0.0, 1.0) < 0.5

    def pt(x: float, y: float) -> tuple[float, float]:
        return (sx - x if fx else x, sy - y if fy else y)

    def yaw(h: float) -> float:
        if fx:
            h = math.pi - h
        if fy:
            h = -h
        return h

    # the block the third car faces: 1 m thick, 4 m long, full height
    bx, by = b.u(11.0, 14.0), b.u(4.0, 9.0)
    poses = [
        (b.u(6.0, 10.0), 2.0, -math.pi / 2.0, "faces the wall 2.0 m ahead"),
        (1.5, 1.5, -3.0 * math.pi / 4.0, "is nosed into the corner"),
        (bx - 2.0, by + 2.0, 0.0, "faces a block 2.0 m ahead"),
    ]
    need = b.spacing("ugv") + 0.2
    pts = [np.array(p[:2]) for p in poses]
    heads = [p[2] for p in poses]
    for _ in range(4000):
        if len(pts) == ground.n:
            break
        q = np.array([b.u(1.5, 15.0), b.u(1.5, 15.0)])
        if all(float(np.linalg.norm(q - p)) >= need for p in pts) and (
            _pt_rect_dist(q, (bx, by), (bx + 1.0, by + 4.0))
            >= planning_radius("ugv") + KEEP_SLACK_M
        ):
            pts.append(q)
            heads.append(b.u(-math.pi, math.pi))
    else:
        raise _Retry("the cars do not fit in the start region")
    pts = pts[: ground.n]
    heads = heads[: ground.n]
    for k, (p, h) in enumerate(zip(pts, heads, strict=True)):
        b._robot(ground, k, pt(*p), yaw(h), None)
        # open space behind each car
        back = np.array(pt(*(p - 2.5 * np.array([math.cos(h), math.sin(h)]))))
        b.keep_out(back, 1.5)
    centre = np.array(pt(*np.mean(pts, axis=0)))
    goal = _far_corner(b, ground, centre)
    vias = b.via(b.i(0, 1), ground.extent + LANE_SLACK_M + 0.5)
    if air is not None:
        hover = np.array(pt(b.u(3.0, 12.0), b.u(8.0, 14.0)))
        b._robot(air, 0, hover, 0.0, b.u(1.0, 2.0))
        b.stage("depart", [air, ground], "air-ground", centre, goal)
        b.lane([centre, *vias, goal], [air, ground], air.altitude)
        mission = "the team departs in air-ground formation"
    else:
        b.stage("depart", [ground], "separate", centre, goal)
        b.lane([centre, *vias, goal], [ground])
        mission = "the cars depart in formation"
    lo, hi = pt(bx, by), pt(bx + 1.0, by + 4.0)
    b.box(
        (min(lo[0], hi[0]), min(lo[1], hi[1]), 0.0),
        (max(lo[0], hi[0]), max(lo[1], hi[1]), sz),
        required=True,
    )
    nb, _, _ = b.clutter(0.05, 0.3)
    notes = "; ".join(f"ugv{k} {p[3]}" for k, p in enumerate(poses))
    return (
        f"{_count(air, ground)} in a {sx:g} x {sy:g} x {sz:g} m world; the cars start at "
        f"random headings off their slots in a corner ({notes}; open space behind each), "
        f"{nb} boxes; {mission} to the far side.",
        True,
    )


def _far_corner(b: _Builder, part: _Part, centre: np.ndarray) -> np.ndarray:
    """A goal in the third of the workspace opposite to ``centre``."""
    sx, sy, _ = b.size
    fx = (0.6, 1.0) if centre[0] < sx / 2.0 else (0.0, 0.4)
    fy = (0.6, 1.0) if centre[1] < sy / 2.0 else (0.0, 0.4)
    return b.point(part.extent + LANE_SLACK_M + 0.5, fx, fy)


def _scattered(b: _Builder, index: int) -> tuple[str, bool]:
    variant = index % 3
    b.world(b.u(32, 45), b.u(32, 45))
    sx, sy, sz = b.size
    if variant == 0:  # one circle of 7-9 cars starting on rings of 1.4 m and 3.2 m
        ground = b.part("ugv", b.i(7, 9), "ground", min_radius=3.2)
        air = b.part("uav", b.i(1, 2), "air")
        ext = max(air.extent, ground.extent, 3.2 + planning_radius("ugv"))
        a, c = b.corners(ext + LANE_SLACK_M + 0.5)
        vias = b.via(b.i(0, 1), ext + LANE_SLACK_M + 0.5)
        b.on_rings(ground, a, (1.4, 3.2), _heading(a, vias[0] if vias else c))
        b.on_slots(air, a)
        b.stage("gather", [air, ground], "air-ground", a, c)
        b.lane([a, *vias, c], [air, ground], air.altitude)
        text = (
            f"the {ground.n} cars of one circle ({ground.radius:.2f} m) start on rings of "
            "1.4 m and 3.2 m; the team gathers at the goal in air-ground formation"
        )
    elif variant == 1:  # search and rescue, both groups scattered around their points
        air, ground = _team(b, (2, 3), (3, 6))
        ext = max(air.extent, ground.extent)
        base, site = b.corners(ext + LANE_SLACK_M + 3.0)
        b.scatter(air, base, air.extent + 1.0, z=(1.0, 2.5))
        b.scatter(ground, site, ground.extent + 1.0)
        for p in (base, site):
            b.keep_out(p, ext + 1.0 + planning_radius("ugv") + KEEP_SLACK_M)
        mission = _sar_stages(b, air, ground, base, site)
        text = (
            "the UAVs start scattered (1-2.5 m up) around the base, the cars scattered at "
            f"random headings around the site; {mission}"
        )
    else:  # cars on two rings off the circle, UAVs scattered; one stage
        air, ground = _team(b, (1, 3), (4, 7))
        ext = max(air.extent, ground.extent)
        a, c = b.corners(ext + LANE_SLACK_M + 2.0)
        inner = b.u(0.0, 1.0) * 1.2
        b.on_rings(ground, a, (inner, inner + b.spacing("ugv") + 0.2), _heading(a, c))
        b.scatter(air, a, air.extent + 1.5, z=(1.0, 2.0))
        b.keep_out(a, ext + 1.5 + KEEP_SLACK_M)
        b.stage("gather", [air, ground], "air-ground", a, c)
        b.lane([a, c], [air, ground], air.altitude)
        text = (
            f"the cars start on two rings ({inner:.1f} m and more) instead of their circle, "
            "the UAVs scattered over them; the team gathers at the goal in air-ground formation"
        )
    nb, _, _ = b.clutter(0.07, 0.3)
    return f"{_count(air, ground)} in a {sx:g} x {sy:g} x {sz:g} m world, {nb} boxes; {text}.", True


def _sar_stages(b: _Builder, air: _Part, ground: _Part, base: np.ndarray, site: np.ndarray) -> str:
    """The search and rescue stages and lanes of :func:`_sar`, for robots already placed."""
    alt, _, upper = b.air_levels()
    goal_r = max(5.0, max(air.radius, ground.radius) + 3.0)
    b.stage("search", [air], "separate", base, site, goal_r, alt)
    b.lane([base, site], [air], upper)
    b.stage("rescue", [air, ground], "air-ground", site, base, goal_r)
    b.lane([site, base], [air, ground], air.altitude)
    return "search then rescue"


def _waypoints(b: _Builder, part: _Part, k: int) -> list[np.ndarray]:
    """A start and ``k`` waypoints, each at least 0.4 x the shorter side from the last."""
    m = part.extent + LANE_SLACK_M + 0.5
    start = b.point(m, (0.0, 1.0), (0.0, 1.0))
    pts = [start]
    for _ in range(k):
        for _ in range(200):
            q = b.point(m, (0.0, 1.0), (0.0, 1.0))
            if float(np.linalg.norm(q - pts[-1])) >= 0.4 * min(b.size[0], b.size[1]):
                break
        pts.append(q)
    return pts


def _single_type(b: _Builder, index: int, kind: str) -> tuple[str, bool]:
    b.world(b.u(30, 50), b.u(30, 50), 5.0 if kind == "ugv" or index % 2 == 0 else 6.0)
    sx, sy, sz = b.size
    label = "air" if kind == "uav" else "convoy"
    n = b.i(1, 3) if kind == "uav" else b.i(2, 6)
    part = b.part(kind, n, label)
    k = b.i(1, 3)
    alt, _, upper = b.air_levels() if kind == "uav" else ((0.0, 0.0), 0.0, 0.0)
    pts = _waypoints(b, part, k)
    if kind == "uav":
        b.on_slots(part, pts[0])
    else:
        b.on_slots(part, pts[0], yaw=_heading(pts[0], pts[1]), jitter=0.5)
    for j in range(k):
        name = f"wp{j + 1}"
        if kind == "uav":
            b.stage(name, [part], "separate", pts[j], pts[j + 1], sample_altitude=alt)
            b.lane(pts[j : j + 2], [part], upper)
        else:
            b.stage(name, [part], "separate", pts[j], pts[j + 1])
            b.lane(pts[j : j + 2], [part])
    if kind == "uav":
        nb, low, _ = b.clutter(0.12, 0.5, low_top=(0.8, 2.0), tall_top=(3.5, sz))
        extra = f"{nb} boxes ({low} low enough to fly over)"
    else:
        nb, _, _ = b.clutter(0.10, 0.0)
        nd = 0
        for _ in range(b.i(1, 4)):
            w, d = b.u(3.0, 7.0), b.u(3.0, 7.0)
            x0, y0 = b.u(0.0, sx - w), b.u(0.0, sy - d)
            z0 = b.u(0.8, 2.5)
            nd += b.box((x0, y0, z0), (x0 + w, y0 + d, min(sz, z0 + b.u(0.3, 1.5))))
        extra = f"{nb} boxes and {nd} decks the cars drive under"
    who = f"{n} UAV(s)" if kind == "uav" else f"{n} UGV(s)"
    return (
        f"{who} only, in a {sx:g} x {sy:g} x {sz:g} m world with {extra}; {k} waypoint "
        "stage(s) in formation.",
        True,
    )


def _uav_only(b: _Builder, index: int) -> tuple[str, bool]:
    return _single_type(b, index, "uav")


def _ugv_only(b: _Builder, index: int) -> tuple[str, bool]:
    return _single_type(b, index, "ugv")


def _multistage(b: _Builder, index: int) -> tuple[str, bool]:
    variant = index % 3
    b.world(b.u(36, 50), b.u(36, 50))
    sx, sy, sz = b.size
    air, ground = _team(b, (1, 3), (2, 5))
    ext = max(air.extent, ground.extent)
    m = ext + LANE_SLACK_M + 0.5
    goal_r = max(5.0, max(air.radius, ground.radius) + 3.0)
    alt, _, upper = b.air_levels()
    base, site = b.corners(m)
    depot = b.point(m, (0.2, 0.8), (0.2, 0.8))
    for p, q in ((base, depot), (site, depot)):
        if float(np.linalg.norm(p - q)) < 8.0:
            raise _Retry("the depot is too close")
    b.on_slots(air, base)
    if variant == 0:
        b.on_slots(ground, site, yaw=_heading(site, depot), jitter=0.4)
        steps = [
            ("search", [air], "separate", base, site),
            ("rescue", [air, ground], "air-ground", site, depot),
            ("return", [air, ground], "air-ground", depot, base),
        ]
    elif variant == 1:
        b.on_slots(ground, site, yaw=_heading(site, depot), jitter=0.4)
        steps = [
            ("scout", [air], "separate", base, site),
            ("convoy", [ground], "separate", site, depot),
            ("escort", [air], "separate", site, depot),
            ("rescue", [air, ground], "air-ground", depot, base),
        ]
    else:
        b.on_slots(ground, depot, yaw=_heading(depot, site), jitter=0.4)
        steps = [
            ("regroup", [ground], "separate", depot, site),
            ("search", [air], "separate", base, site),
            ("rescue", [air, ground], "air-ground", site, base),
        ]
    for name, parts, form, p, q in steps:
        if form == "separate" and parts[0].kind == "uav":
            b.stage(name, parts, form, p, q, goal_r, alt)
            b.lane([p, q], parts, upper)
        elif form == "separate":
            b.stage(name, parts, form, p, q, goal_r)
            b.lane([p, q], parts)
        else:
            b.stage(name, parts, form, p, q, goal_r)
            b.lane([p, q], parts, air.altitude)
    nb, _, _ = b.clutter(0.07, 0.4)
    plan = " -> ".join(f"{s[0]} ({s[2]})" for s in steps)
    return (
        f"{_count(air, ground)} in a {sx:g} x {sy:g} x {sz:g} m world with {nb} boxes; "
        f"{len(steps)} stages: {plan}.",
        True,
    )


def _sizes(b: _Builder, index: int) -> tuple[str, bool]:
    n_uav, n_ugv = SIZES[index % len(SIZES)]
    n = n_uav + n_ugv
    sz = float(5 + round(3 * (n - 2) / 22))
    air = b.part("uav", n_uav, "air")
    ground = b.part("ugv", n_ugv, "ground")
    ext = max(air.extent, ground.extent)
    side = min(60.0, max(30.0, 6.0 * ext + 24.0 + b.u(0.0, 6.0)))
    b.world(side, min(60.0, side + b.u(-5.0, 5.0)), sz)
    base, site = b.corners(ext + LANE_SLACK_M + 0.5)
    mission = _sar(b, air, ground, base, site)
    nb, _, _ = b.clutter(0.05, 0.4, side=(1.5, 6.0), tall_top=(3.0, sz))
    sx, sy, _ = b.size
    return (
        f"{n_uav} UAV(s) + {n_ugv} UGV(s) ({len(air.groups)} + {len(ground.groups)} ring(s)) in "
        f"a {sx:g} x {sy:g} x {sz:g} m world with {nb} boxes; {mission}.",
        True,
    )


def _x_extent(parts: Sequence[_Part]) -> float:
    """Width of the formation across a wall that runs along x (its slots' x spread plus
    their planning radii): a gap narrower than this does not let it through."""
    lo = min(float(np.min(p.offsets[:, 0])) - p.extent + p.radius for p in parts)
    hi = max(float(np.max(p.offsets[:, 0])) + p.extent - p.radius for p in parts)
    return hi - lo


def _infeasible(b: _Builder, index: int) -> tuple[str, bool]:
    variant = index % 3
    b.world(b.u(32, 45), b.u(36, 48))
    sx, sy, sz = b.size
    air, ground = _team(b, (1, 1) if variant == 2 else (1, 2), (3, 5))
    ext = max(air.extent, ground.extent)
    m = ext + LANE_SLACK_M + 0.5
    goal_r = max(5.0, max(air.radius, ground.radius) + 3.0)
    if variant == 0:  # the goal inside a closed full-height enclosure
        a, c = b.corners(m + goal_r + 2.0)
        b.on_slots(air, a)
        b.on_slots(ground, a, yaw=_heading(a, c), jitter=0.4)
        b.stage("rescue", [air, ground], "air-ground", a, c, goal_r)
        half = goal_r + ext + 1.0
        t = 1.0
        x0, y0, x1, y1 = c[0] - half, c[1] - half, c[0] + half, c[1] + half
        if x0 - t < 0.0 or y0 - t < 0.0 or x1 + t > sx or y1 + t > sy:
            raise _Retry("the enclosure does not fit")
        for lo, hi in (
            ((x0 - t, y0 - t), (x1 + t, y0)),
            ((x0 - t, y1), (x1 + t, y1 + t)),
            ((x0 - t, y0), (x0, y1)),
            ((x1, y0), (x1 + t, y1)),
        ):
            b.box((lo[0], lo[1], 0.0), (hi[0], hi[1], sz), required=True)
        b.keep_out(a, m)
        b.keep_out(c, half - 0.5)
        b.clutter(0.05, 0.3)
        text = (
            f"the goal at ({c[0]:.1f}, {c[1]:.1f}) is walled off on every side by a "
            "full-height enclosure; the team is to reach it in air-ground formation"
        )
        return f"{_count(air, ground)} in a {sx:g} x {sy:g} x {sz:g} m world; {text}.", False
    ym = b.u(0.45 * sy, 0.55 * sy)
    base = b.point(m, (0.0, 1.0), (0.0, (ym - ext - 3.0) / sy))
    site = b.point(m, (0.0, 1.0), ((ym + ext + 3.0) / sy, 1.0))
    across = _x_extent([air, ground])
    if variant == 1:  # every gap narrower than the formation
        gaps = [round(b.u(0.4, 0.8) * (across - 0.5), 2) for _ in range(b.i(1, 3))]
        b.on_slots(air, site)
        b.on_slots(ground, site, yaw=-math.pi / 2.0, jitter=0.4)
        b.stage("cross", [air, ground], "air-ground", site, base, goal_r)
        text = (
            f"a full-height wall across the world with {len(gaps)} gap(s) of "
            f"{', '.join(f'{g:.1f}' for g in gaps)} m, narrower than the formation "
            f"({across:.1f} m across)"
        )
    else:  # the search passes a gap that the air-ground formation does not fit
        need_air = _x_extent([air]) + 2.0 * LANE_SLACK_M + 0.3
        if need_air > across - 1.0:
            raise _Retry("no gap between the two formations' widths")
        gaps = [round(b.u(need_air, across - 1.0), 2)]
        b.on_slots(air, base)
        b.on_slots(ground, site, yaw=-math.pi / 2.0, jitter=0.4)
        alt, _, upper = b.air_levels()
        text = (
            f"a full-height wall with one gap of {gaps[0]:.1f} m: the UAVs' search passes "
            f"it, the air-ground formation ({across:.1f} m across) does not"
        )
    # gaps along the wall, further apart than the formation is wide
    spots: list[float] = []
    for g in gaps:
        for _ in range(200):
            xc = b.u(g / 2.0 + 1.0, sx - g / 2.0 - 1.0)
            if all(abs(xc - s) > 2.0 * ext + g + 2.0 for s in spots):
                spots.append(xc)
                break
        else:
            raise _Retry("the gaps do not fit along the wall")
    x = 0.0
    for xc, g in sorted(zip(spots, gaps, strict=True)):
        b.box((x, ym - 0.5, 0.0), (xc - g / 2.0, ym + 0.5, sz), required=True)
        x = xc + g / 2.0
    b.box((x, ym - 0.5, 0.0), (sx, ym + 0.5, sz), required=True)
    for xc, g in zip(spots, gaps, strict=True):  # no clutter in (or just by) the gaps
        b.keep_out((xc, ym), g / 2.0 + 3.0)
    if variant == 2:
        xc = spots[0]
        reach = ext + 1.5
        b.stage("search", [air], "separate", base, site, goal_r, alt)
        b.lane([base, (xc, ym - reach), (xc, ym + reach), site], [air], upper)
        b.stage("rescue", [air, ground], "air-ground", site, base, goal_r)
    b.keep_out(base, m)
    b.keep_out(site, m)
    b.clutter(0.04, 0.3)
    return f"{_count(air, ground)} in a {sx:g} x {sy:g} x {sz:g} m world; {text}.", False


_BUILDERS: dict[str, Callable[[_Builder, int], tuple[str, bool]]] = {
    "clutter": _clutter,
    "corridor": _corridor,
    "pillars": _pillars,
    "deck": _deck,
    "headings": _headings,
    "scattered": _scattered,
    "uav_only": _uav_only,
    "ugv_only": _ugv_only,
    "multistage": _multistage,
    "sizes": _sizes,
    "infeasible": _infeasible,
}

__all__ = [
    "FAMILIES",
    "FAMILY_INFO",
    "Generated",
    "family_scenarios",
    "feasibility",
    "generate",
    "start_problem",
]
