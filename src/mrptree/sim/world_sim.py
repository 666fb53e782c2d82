"""True dynamics, disturbances and sensors (paper Sec. 5.4).

Every control step (``control_dt_s``) each robot's controller acts on its *measured*
state, the true state is integrated with the disturbance (wind on UAVs, as drag on the
air-relative velocity), and a new measurement is formed:

* attitude and angular-rate noise: white Gaussian, ``attitude_std_rad`` and
  ``rate_std_rad_s`` (UGVs: on yaw and yaw rate);
* position and velocity errors: Ornstein-Uhlenbeck random walks (bounded drift) with
  stationary std ``position_walk_std_m`` / ``velocity_walk_std_m_s`` and time constant
  ``walk_time_constant_s``;
* a first-order linear smoothing filter with time constant ``filter_time_constant_s``
  (0: no filter) on every measured variable (angles filtered on the circle).

Every random draw comes from a generator keyed by (seed, robot, purpose). With the
``none`` profile the measurement is the true state exactly.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mrptree.control.car import car_control
from mrptree.control.quadrotor import quad_control
from mrptree.models.car import car_rk4
from mrptree.models.quadrotor import quad_rk4
from mrptree.summary import SafetyCounts
from mrptree.team import Team
from mrptree.world import min_pair_distance, point_free2, point_free3, sweep_violations

PURPOSES = {"position": 1, "velocity": 2, "attitude": 3, "rate": 4}
BLOCK = 250


@njit(cache=True)
def _substep(xA, mA, refA, PA, KA, CA, wind, xG, mG, refG, PG, CG, dt):  # pragma: no cover
    u = np.empty(4)
    o = np.empty(12)
    e = np.empty(12)
    wsA = np.empty((5, 12))
    for i in range(xA.shape[0]):
        quad_control(mA[i], refA[i], KA[i], CA[i], u, e)
        quad_rk4(xA[i], u, wind, PA[i], dt, o, wsA)
        xA[i] = o
    ug = np.empty(2)
    og = np.empty(5)
    wg = np.zeros(2)
    wsG = np.empty((5, 5))
    for i in range(xG.shape[0]):
        car_control(mG[i], refG[i], PG[i], CG[i], ug)
        car_rk4(xG[i], ug, wg, PG[i], dt, og, wsG)
        xG[i] = og


@njit(cache=True)
def collisions(xA, xG, radA, radG, boxes3, boxes2, size, rhoA, rhoG):  # pragma: no cover
    hitA = 0
    for i in range(xA.shape[0]):
        if not point_free3(xA[i, :3], radA[i], boxes3, size):
            hitA += 1
    hitG = 0
    for i in range(xG.shape[0]):
        if not point_free2(xG[i, 0], xG[i, 1], radG[i], boxes2, size):
            hitG += 1
    pa = np.ascontiguousarray(xA[:, :3])
    pg = np.ascontiguousarray(xG[:, :2])
    va = 0
    vg = 0
    da = np.inf
    dg = np.inf
    if pa.shape[0] > 1:
        va, _ = sweep_violations(pa, rhoA, 3, True, False)
        da = min_pair_distance(pa, 3)
    if pg.shape[0] > 1:
        vg, _ = sweep_violations(pg, rhoG, 2, True, False)
        dg = min_pair_distance(pg, 2)
    return hitA + hitG, va + vg, da, dg


class SafetyMonitor:
    """Contacts and G violations on true states, counted per control step.

    One instance per run: :class:`WorldSim` feeds it every control step; the launcher feeds
    it the robots' logged true states (only the robots alive at that step).
    """

    def __init__(self, team: Team) -> None:
        w = team.world
        sc = team.scenario
        self._size = np.ascontiguousarray(w.size, dtype=np.float64)
        self._rho = (float(sc.constraints.uav_rho_m), float(sc.constraints.ugv_rho_m))
        self._ground_clearance = float(w.ground_clearance_m)
        self._base = (np.asarray(w.obstacles), np.asarray(w.ground_obstacles))
        self.set_extra_obstacles(np.zeros((0, 6)))
        self.obstacle_steps = 0
        self.inter_robot_steps = 0
        self.min_sep_uav = math.inf
        self.min_sep_ugv = math.inf
        self.control_steps = 0

    def set_extra_obstacles(self, boxes: np.ndarray) -> None:
        extra = np.asarray(boxes, dtype=np.float64).reshape(-1, 6)
        self._b3 = np.ascontiguousarray(np.vstack([self._base[0], extra]), dtype=np.float64)
        ground = extra[extra[:, 2] < self._ground_clearance]
        self._b2 = np.ascontiguousarray(np.vstack([self._base[1], ground]), dtype=np.float64)

    def observe(self, xA: np.ndarray, xG: np.ndarray, radA: np.ndarray, radG: np.ndarray) -> None:
        """One control step: true states (nA', 12), (nG', 5) and the robots' body radii."""
        hits, viol, da, dg = collisions(
            np.ascontiguousarray(xA, dtype=np.float64),
            np.ascontiguousarray(xG, dtype=np.float64),
            np.ascontiguousarray(radA, dtype=np.float64),
            np.ascontiguousarray(radG, dtype=np.float64),
            self._b3,
            self._b2,
            self._size,
            self._rho[0],
            self._rho[1],
        )
        self.obstacle_steps += int(hits > 0)
        self.inter_robot_steps += int(viol > 0)
        self.min_sep_uav = min(self.min_sep_uav, float(da))
        self.min_sep_ugv = min(self.min_sep_ugv, float(dg))
        self.control_steps += 1

    def counts(self) -> SafetyCounts:
        return SafetyCounts(
            obstacle_steps=self.obstacle_steps,
            inter_robot_steps=self.inter_robot_steps,
            min_sep_uav_m=self.min_sep_uav,
            min_sep_ugv_m=self.min_sep_ugv,
            control_steps=self.control_steps,
        )


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


class WorldSim:
    """True states of the whole team and their measurements (team order)."""

    def __init__(self, team: Team, noise: dict, seed: int) -> None:
        self.team = team
        sc = team.scenario
        self.dt = sc.timing.control_dt_s
        self.substeps = sc.timing.substeps
        self.noise = noise
        x0 = team.initial_states()
        nA = team.nA
        self.xA = np.array(x0[:nA]).reshape(nA, 12)
        self.xG = np.array(x0[nA:]).reshape(team.nG, 5)
        self.wind = np.asarray(noise["wind_m_s"], dtype=np.float64)
        tau = noise["filter_time_constant_s"]
        self.beta = self.dt / (tau + self.dt) if tau > 0 else 1.0
        self.a_walk = math.exp(-self.dt / noise["walk_time_constant_s"])
        self.seed = int(seed)
        self._gens = {
            (t, p): np.random.default_rng([self.seed, int(team.order[t]), code])
            for t in range(team.n)
            for p, code in PURPOSES.items()
        }
        self._blk = BLOCK
        self._draw_block()
        self.eA_p = np.zeros((nA, 3))
        self.eA_v = np.zeros((nA, 3))
        self.eG_p = np.zeros((team.nG, 2))
        self.eG_v = np.zeros(team.nG)
        self._init_walks()
        PA, KA, CA, radA, PG, CG, radG = team.packed
        self._pk = (PA, KA, CA, PG, CG)
        self._radA = radA
        self._radG = radG
        self.safety = SafetyMonitor(team)
        self.mA = self.xA.copy()
        self.mG = self.xG.copy()
        rA, rG = self._raw()
        self.mA[:] = rA
        self.mG[:] = rG

    # -- noise ----------------------------------------------------------------------------
    def _draw_block(self) -> None:
        nA = self.team.nA
        B = self._blk
        dims_uav = {"position": 3, "velocity": 3, "attitude": 3, "rate": 3}
        dims_ugv = {"position": 2, "velocity": 1, "attitude": 1, "rate": 1}
        self._nz: dict[str, list[np.ndarray]] = {p: [] for p in PURPOSES}
        for t in range(self.team.n):
            dims = dims_uav if t < nA else dims_ugv
            for p in PURPOSES:
                self._nz[p].append(self._gens[(t, p)].standard_normal((B, dims[p])))
        self._nzA = {
            p: np.stack(v[:nA], axis=1) if nA else np.zeros((B, 0, 3)) for p, v in self._nz.items()
        }
        self._nzG = {
            p: np.stack(v[nA:], axis=1) if self.team.nG else np.zeros((B, 0, 1))
            for p, v in self._nz.items()
        }
        self._pos = 0

    def _take(self) -> tuple[dict, dict]:
        if self._pos >= self._blk:
            self._draw_block()
        i = self._pos
        self._pos += 1
        return {p: v[i] for p, v in self._nzA.items()}, {p: v[i] for p, v in self._nzG.items()}

    def _init_walks(self) -> None:
        nzA, nzG = self._take()
        sp = self.noise["position_walk_std_m"]
        sv = self.noise["velocity_walk_std_m_s"]
        self.eA_p = sp * nzA["position"]
        self.eA_v = sv * nzA["velocity"]
        self.eG_p = sp * nzG["position"]
        self.eG_v = sv * nzG["velocity"][:, 0]

    def _raw(self) -> tuple[np.ndarray, np.ndarray]:
        nzA, nzG = self._take()
        n = self.noise
        a = self.a_walk
        s = math.sqrt(max(1.0 - a * a, 0.0))
        self.eA_p = a * self.eA_p + s * n["position_walk_std_m"] * nzA["position"]
        self.eA_v = a * self.eA_v + s * n["velocity_walk_std_m_s"] * nzA["velocity"]
        self.eG_p = a * self.eG_p + s * n["position_walk_std_m"] * nzG["position"]
        self.eG_v = a * self.eG_v + s * n["velocity_walk_std_m_s"] * nzG["velocity"][:, 0]
        rA = self.xA.copy()
        rA[:, 0:3] += self.eA_p
        rA[:, 3:6] += self.eA_v
        rA[:, 6:9] += n["attitude_std_rad"] * nzA["attitude"]
        rA[:, 9:12] += n["rate_std_rad_s"] * nzA["rate"]
        rG = self.xG.copy()
        rG[:, 0:2] += self.eG_p
        rG[:, 2] += self.eG_v
        rG[:, 3] += n["attitude_std_rad"] * nzG["attitude"][:, 0]
        rG[:, 4] += n["rate_std_rad_s"] * nzG["rate"][:, 0]
        return rA, rG

    def _filter(self) -> None:
        rA, rG = self._raw()
        b = self.beta
        if b >= 1.0:
            self.mA[:] = rA
            self.mG[:] = rG
            return
        dA = rA - self.mA
        dA[:, 6:9] = _wrap(dA[:, 6:9])
        self.mA += b * dA
        self.mA[:, 6:9] = _wrap(self.mA[:, 6:9])
        dG = rG - self.mG
        dG[:, 3] = _wrap(dG[:, 3])
        self.mG += b * dG
        self.mG[:, 3] = _wrap(self.mG[:, 3])

    def set_extra_obstacles(self, boxes: np.ndarray) -> None:
        """Obstacles that appear during the run (counted for collisions like the map)."""
        self.safety.set_extra_obstacles(boxes)

    # -- public ---------------------------------------------------------------------------
    def measured(self) -> list[np.ndarray]:
        """Measured (filtered) state of every robot, team order (copies)."""
        return [m.copy() for m in self.mA] + [m.copy() for m in self.mG]

    def true_states(self) -> list[np.ndarray]:
        return [x.copy() for x in self.xA] + [x.copy() for x in self.xG]

    def run_cycle(self, refA: np.ndarray, refG: np.ndarray) -> None:
        """Advance one planner cycle with references held; accumulates the metrics."""
        PA, KA, CA, PG, CG = self._pk
        refA = np.ascontiguousarray(refA, dtype=np.float64).reshape(self.team.nA, 4)
        refG = np.ascontiguousarray(refG, dtype=np.float64).reshape(self.team.nG, 3)
        for _ in range(self.substeps):
            _substep(
                self.xA,
                self.mA,
                refA,
                PA,
                KA,
                CA,
                self.wind,
                self.xG,
                self.mG,
                refG,
                PG,
                CG,
                self.dt,
            )
            self._filter()
            self.safety.observe(self.xA, self.xG, self._radA, self._radG)
