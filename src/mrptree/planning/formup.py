"""Form-up: the cars of a stage turned in place to a common heading before they depart.

A ground formation moves along one heading (the Dubins-like centre of
:func:`mrptree.planning.kernels.expand_segment`). Cars parked at other headings (facing a
wall, nosed into a corner, across the direction of travel) can follow their slots only
by backing up all the way (slower than the formation) or by swinging wide through their
neighbours, and in a tight start the tree finds no path at all: the team stalls. So
before such a formation departs, every car more than :data:`TURN_TOLERANCE_RAD` off the
*departure heading* (the first :data:`DEPART_LOOK_M` of the cost-to-go's descent from
the formation centre toward the goal) turns in place with a multi-point turn: arcs
forward and backing up, alternately, each steered so that it turns the car the same
way (forward with the wheels toward the turn, backing up with them away from it), until
it faces the departure heading; then it brakes where it is. The UAVs of the stage hover
where they are meanwhile.

Each arc is driven in closed loop by the car's own tracking law
(:func:`mrptree.control.car.car_control`) toward a fixed point on a circle of radius
:data:`TURN_RADIUS_FACTOR` x the car's minimum turning radius, tangent to the car (pure
pursuit then steers that circle); an arc ends when the car is near its point or stops.
The whole form-up is planned once, from shared data (the stage's starting states), by
propagating the team with the planner's closed-loop model (no noise, no wind) and the
feasibility test of every step (:func:`mrptree.planning.kernels.team_cycle`, against
the floors of the start, so a constraint already inside its margin may only move away):
every robot computes the same form-up. For every car the variants (turn direction,
which way the first arc goes, arc length) are tried and the quickest feasible one is
kept; the cars turn together when that is feasible, otherwise one at a time. When some
car cannot turn at all, there is no form-up (the tree plans from where the cars are).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mrptree.planning.heuristic import EuclideanHeuristic, GeodesicHeuristic, descent_path
from mrptree.planning.kdata import TeamKernel
from mrptree.planning.kernels import ratchet_ok, ref_slack, start_floors, team_cycle

TRIGGER_RAD = math.radians(60.0)
"""A form-up is planned when some car of the stage is this far off the departure heading."""

TURN_TOLERANCE_RAD = math.radians(20.0)
"""Cars this far off the departure heading turn (the others only hold)."""

ALIGNED_RAD = math.radians(8.0)
"""A turning car this close to the departure heading brakes: its turn is done."""

DEPART_LOOK_M = 3.0
"""The departure heading looks this far down the cost-to-go's descent."""

TURN_RADIUS_FACTOR = 1.15
"""Radius of the arcs: this times the car's minimum turning radius."""

ARC_LENGTHS_M = (2.0, 1.2, 0.7)
"""Arc lengths tried (the quickest feasible variant of each car is kept)."""

ARC_REACHED_M = 0.25
"""An arc ends when the car is this close to its point ..."""

ARC_STOPPED_M_S = 0.05
"""... or, after :data:`ARC_MIN_S`, slower than this ..."""

ARC_MIN_S = 1.0

ARC_MAX_S = 6.0
"""... or after this long."""

TURN_MAX_S = 45.0
"""A car's turn that takes longer than this is not feasible."""

SETTLED_M_S = 0.05
"""A car that has turned holds until it is slower than this."""


def wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def departure_heading(cost: EuclideanHeuristic, c: np.ndarray) -> float | None:
    """The heading the formation at centre ``c`` departs along: toward the point
    :data:`DEPART_LOOK_M` down the geodesic descent (the goal's direction for a
    Euclidean cost-to-go, or when the centre's cell has no path); None at the goal."""
    c2 = np.asarray(c[:2], dtype=np.float64)
    v = np.asarray(cost.goal_c, dtype=np.float64) - c2
    if isinstance(cost, GeodesicHeuristic):
        path = descent_path(cost, c2)
        if path.shape[0] >= 2:
            d = np.linalg.norm(path - c2, axis=1)
            far = np.nonzero(d >= DEPART_LOOK_M)[0]
            v = path[far[0] if far.size else -1] - c2
    if float(np.hypot(v[0], v[1])) < 1e-6:
        return None
    return math.atan2(float(v[1]), float(v[0]))


class _Turn:
    """One car's multi-point turn to ``target`` (a state machine on the car's state)."""

    def __init__(
        self,
        target: float,
        direction: int,
        forward_first: bool,
        arc_m: float,
        radius_m: float,
        cycle_s: float,
    ) -> None:
        self.target = target
        self.direction = direction  # +1 turns counter-clockwise
        self.forward = forward_first
        self.arc_m = arc_m
        self.radius_m = radius_m
        self.cycle_s = cycle_s
        self.point: np.ndarray | None = None
        self.phase_ticks = 0
        self.hold: np.ndarray | None = None
        self.done = False

    def _arc_point(self, x: np.ndarray) -> np.ndarray:
        psi = float(x[3])
        to_go = (self.direction * (self.target - psi)) % (2.0 * math.pi)
        th = min(self.arc_m / self.radius_m, max(to_go, 0.05))
        along = math.sin(th) if self.forward else -math.sin(th)
        side = self.direction if self.forward else -self.direction
        lat = side * (1.0 - math.cos(th))
        cp, sp = math.cos(psi), math.sin(psi)
        r = self.radius_m
        return np.array([x[0] + r * (along * cp - lat * sp), x[1] + r * (along * sp + lat * cp)])

    def ref(self, x: np.ndarray) -> np.ndarray:
        """The car's reference this cycle, from its state ``x`` (5,)."""
        if self.hold is not None:
            if abs(float(x[2])) < SETTLED_M_S:
                self.done = True
            return self.hold
        if abs(wrap(float(x[3]) - self.target)) <= ALIGNED_RAD:
            self.hold = np.array([x[0], x[1], x[3]], dtype=np.float64)
            return self.hold
        if self.point is None:
            self.point = self._arc_point(x)
            self.phase_ticks = 0
        else:
            self.phase_ticks += 1
            t = self.phase_ticks * self.cycle_s
            near = math.hypot(x[0] - self.point[0], x[1] - self.point[1]) < ARC_REACHED_M
            stopped = t >= ARC_MIN_S and abs(float(x[2])) < ARC_STOPPED_M_S
            if near or stopped or t >= ARC_MAX_S:
                self.forward = not self.forward
                self.point = self._arc_point(x)
                self.phase_ticks = 0
        return np.array([self.point[0], self.point[1], self.target])


@dataclass(frozen=True)
class FormUp:
    """A planned form-up: the references of every cycle and the predicted team states."""

    heading: float
    """The departure heading (rad)."""
    refA: np.ndarray
    """(nA, 4): the stage's UAVs hover where they are."""
    refsG: np.ndarray
    """(T, nG, 3): the stage's cars' references, cycle by cycle."""
    X: np.ndarray
    """(T, nx): the predicted team state (flat, the stage's robots) after each cycle."""
    cars: tuple[int, ...]
    """The stage's cars (indices among its UGVs) that turn."""
    together: bool
    """Whether the cars turn together (else one at a time, in this order)."""

    def __len__(self) -> int:
        return int(self.refsG.shape[0])

    def refs(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """References of cycle ``i`` (the last cycle's hold after the end)."""
        return self.refA, self.refsG[min(i, len(self) - 1)]


def _simulate(
    x0: np.ndarray,
    floors: np.ndarray,
    refA: np.ndarray,
    holdG: np.ndarray,
    turns: dict[int, _Turn],
    nA: int,
    nG: int,
    tm: TeamKernel,
    max_ticks: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Propagate the team while the cars in ``turns`` turn and the others hold; returns
    (references (T, nG, 3), states (T, nx), floors at the end), or None when a step is
    infeasible or the turns do not end in ``max_ticks``."""
    nS = nA + nG + 3
    sfloor = floors[:nS].copy()
    rfloor = floors[nS:].copy()
    posA = np.empty((nA, 3))
    posG = np.empty((nG, 2))
    rcur = np.empty(nA + nG)
    wind = np.zeros(3)
    x = x0.copy()
    xn = np.empty_like(x)
    base = 12 * nA
    refs: list[np.ndarray] = []
    states: list[np.ndarray] = []
    for _ in range(max_ticks):
        if all(t.done for t in turns.values()):
            return np.array(refs), np.array(states), np.concatenate([sfloor, rfloor])
        refG = holdG.copy()
        for i, turn in turns.items():
            refG[i] = turn.ref(x[base + 5 * i : base + 5 * i + 5])
        ref_slack(refA, refG, tm, rcur)
        if not ratchet_ok(rcur, rfloor):
            return None
        if not team_cycle(x, refA, refG, nA, nG, tm, wind, True, posA, posG, sfloor, xn):
            return None
        refs.append(refG)
        states.append(xn.copy())
        x, xn = xn, x
    return None


def _variants(err: float) -> list[tuple[int, bool, float]]:
    """(direction, forward first, arc length) in order of preference: the shorter way
    round first, then the longer arcs, forward first."""
    short = 1 if err > 0.0 else -1
    return [(d, fwd, arc) for d in (short, -short) for arc in ARC_LENGTHS_M for fwd in (True, False)]


def plan_form_up(
    x0: np.ndarray,
    nA: int,
    nG: int,
    tm: TeamKernel,
    heading: float,
    turn_radii: np.ndarray,
    cycle_s: float,
) -> FormUp | None:
    """The form-up of the stage's team at flat state ``x0`` (its UAVs then its cars) to
    ``heading``, or None when no car needs it (none is :data:`TRIGGER_RAD` off) or some
    car that should turn cannot (see the module's description). ``turn_radii`` are the
    cars' minimum turning radii."""
    base = 12 * nA
    yaw = [float(x0[base + 5 * i + 3]) for i in range(nG)]
    err = [wrap(heading - y) for y in yaw]
    if not any(abs(e) > TRIGGER_RAD for e in err):
        return None
    cars = [i for i in range(nG) if abs(err[i]) > TURN_TOLERANCE_RAD]
    refA = np.array([[x0[12 * i], x0[12 * i + 1], x0[12 * i + 2], x0[12 * i + 8]] for i in range(nA)])
    refA = refA.reshape(nA, 4)
    max_ticks = int(math.ceil(TURN_MAX_S / cycle_s))

    def hold_of(x: np.ndarray) -> np.ndarray:
        g = np.array([[x[base + 5 * i], x[base + 5 * i + 1], x[base + 5 * i + 3]] for i in range(nG)])
        return g.reshape(nG, 3)

    holdG = hold_of(x0)
    floors = np.empty(2 * (nA + nG) + 3)
    start_floors(x0, refA, holdG, nA, nG, tm, floors)

    def best_turn(x: np.ndarray, fl: np.ndarray, i: int):
        """The quickest feasible variant of car i's turn from x (the others hold)."""
        hold = hold_of(x)
        e = wrap(heading - float(x[base + 5 * i + 3]))
        best = None
        for d, fwd, arc in _variants(e):
            r = TURN_RADIUS_FACTOR * float(turn_radii[i])
            sim = _simulate(x, fl, refA, hold, {i: _Turn(heading, d, fwd, arc, r, cycle_s)}, nA, nG, tm, max_ticks)
            if sim is not None and (best is None or sim[0].shape[0] < best[1][0].shape[0]):
                best = ((d, fwd, arc, r), sim)
        return best

    solo = {}
    for i in cars:
        b = best_turn(x0, floors, i)
        if b is None:
            return None
        solo[i] = b
    if len(cars) > 1:
        turns = {i: _Turn(heading, *solo[i][0][:3], solo[i][0][3], cycle_s) for i in cars}
        sim = _simulate(x0, floors, refA, holdG, turns, nA, nG, tm, max_ticks)
        if sim is not None:
            return FormUp(heading, refA, sim[0], sim[1], tuple(cars), True)
    # one at a time, in the order of the stage's cars, each from where the others left it
    refs, states = [], []
    x, fl = x0, floors
    for q, i in enumerate(cars):
        b = solo[i] if q == 0 else best_turn(x, fl, i)
        if b is None:
            return None
        r, s, fl = b[1]
        refs.append(r)
        states.append(s)
        x = s[-1]
    return FormUp(heading, refA, np.concatenate(refs), np.concatenate(states), tuple(cars), False)
