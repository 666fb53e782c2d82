"""Eq. 21 by value: r_t = r|P(next node) + h, h = alpha * (P(x_hat) - P(x)), per-robot W_free drop.

The scenario is sar_1uav_4ugv without noise, reduced to its rescue stage (the whole
team in air-ground formation, so UAV and UGV corrections are both exercised), with the
UAV starting above the UGVs and every yaw/heading at 3.1 rad, close to the +-pi wrap.

The "next node" is path[1] of the checked best path: the cycle prunes the tree to its
subtree, so after the cycle ``agent.tree.root`` is that node and
``agent.node_refs(agent.tree.root)`` is the uncorrected reference r|P.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrptree.agent import Agent
from mrptree.scenario import load_scenario
from mrptree.team import Team

YAW0 = 3.1
ATOL = 1e-12


@pytest.fixture(scope="module")
def rescue_team():
    sc = load_scenario("sar_1uav_4ugv", noise={"profile": "none"})
    robots = [
        r.model_copy(
            update={"yaw_rad": YAW0} | ({"start": (21.0, 33.0, 3.0)} if r.type == "uav" else {})
        )
        for r in sc.robots
    ]
    mission = sc.mission.model_copy(update={"stages": [sc.mission.stages[1]]})
    team = Team(sc.model_copy(update={"robots": robots, "mission": mission}))
    assert team.nA == 1 and team.nG == 4
    return team


def _x_hat(agent: Agent) -> list[np.ndarray]:
    """The prediction for this tick: the root's packed team state, split per robot."""
    st = agent.stage
    flat = agent.tree.X[agent.tree.root]
    out: list[np.ndarray] = [None] * agent.team.n  # type: ignore[list-item]
    o = 0
    for t in st.activeA:
        out[t] = flat[o : o + 12].copy()
        o += 12
    for t in st.activeG:
        out[t] = flat[o : o + 5].copy()
        o += 5
    assert o == flat.size
    return out


def _predicted_next_key(agent: Agent) -> int:
    """Key of path[1] of the best path before the lazy check (it is not expected to cut it)."""
    sc = agent.team.scenario
    w = sc.planner.path_time_weight * agent.stage.formation.speed * sc.timing.cycle_s
    tree = agent.tree
    path = tree.path_to(tree.best_node(w))
    assert len(path) >= 2
    return int(tree.key[path[1]])


def _agent_after_quiet_cycles(team: Team, alpha: float, n: int = 3) -> Agent:
    """An agent run ``n`` cycles with measured = predicted (h = 0: refs are node refs)."""
    a = Agent(team, None, alpha=alpha)
    assert a.alpha == alpha
    assert a.stage.activeA.tolist() == [0] and a.stage.activeG.tolist() == [1, 2, 3, 4]
    for tick in range(n):
        xh = _x_hat(a)
        res = a.cycle(tick, [x.copy() for x in xh], [])
        assert not res.safety and res.stage == 0
        for p, q in zip(res.prediction, xh, strict=True):
            np.testing.assert_array_equal(p, q)
        ra, rg = a.node_refs(a.tree.root)
        np.testing.assert_array_equal(res.refA, ra)
        np.testing.assert_array_equal(res.refG, rg)
    return a


def _wrap_plus(angle: float, d: float) -> float:
    """angle + d expressed in (-pi, pi] (by hand, not with the code under test)."""
    v = angle + d
    if v > math.pi:
        v -= 2.0 * math.pi
    return v


# measured = predicted - DPOS (so the correction on position is +alpha * DPOS) and
# measured heading = predicted + DYAW across the wrap (correction -alpha * DYAW)
DPOS_UAV = np.array([0.3, -0.2, 0.25])
DYAW_UAV = 0.07
DPOS_UGV = {1: (0.3, 0.1), 2: (-0.2, 0.25), 3: (0.15, -0.3), 4: (-0.1, -0.2)}
DYAW_UGV = {1: 0.08, 2: 0.05, 3: -0.06, 4: 0.09}


def _offset_measurements(xh: list[np.ndarray]) -> list[np.ndarray]:
    meas = [x.copy() for x in xh]
    u = meas[0]
    u[:3] -= DPOS_UAV
    assert xh[0][8] > math.pi - DYAW_UAV  # the measured yaw is across the wrap
    u[8] = _wrap_plus(xh[0][8], DYAW_UAV)
    assert u[8] < -3.0
    for t in range(1, 5):
        g = meas[t]
        g[:2] -= DPOS_UGV[t]
        g[3] = _wrap_plus(xh[t][3], DYAW_UGV[t])
        if DYAW_UGV[t] > 0:
            assert xh[t][3] > 3.0 and g[3] < -3.0  # e.g. 3.1 predicted, -3.1 measured
    return meas


def _expected_h(alpha: float) -> tuple[np.ndarray, np.ndarray]:
    hA = alpha * np.array([[*DPOS_UAV, -DYAW_UAV]])
    hG = alpha * np.array([[*DPOS_UGV[t], -DYAW_UGV[t]] for t in range(1, 5)])
    return hA, hG


@pytest.mark.timeout(180)
@pytest.mark.parametrize("alpha", [0.1, 0.5])
def test_reference_is_node_reference_plus_alpha_times_projected_error(rescue_team, alpha):
    a = _agent_after_quiet_cycles(rescue_team, alpha)
    tick = 3
    xh = _x_hat(a)
    # sanity of the set-up: headings near +pi, so the offsets above cross the wrap
    assert xh[0][8] > 3.0 and all(xh[t][3] > 3.0 for t in range(1, 5))
    meas = _offset_measurements(xh)
    res = a.cycle(tick, meas, [])
    assert not res.safety
    for p, q in zip(res.prediction, xh, strict=True):
        np.testing.assert_array_equal(p, q)  # x_hat is the root state the offsets refer to
    ra, rg = a.node_refs(a.tree.root)
    hA, hG = _expected_h(alpha)
    np.testing.assert_allclose(res.refA, ra + hA, rtol=0, atol=ATOL)
    np.testing.assert_allclose(res.refG, rg + hG, rtol=0, atol=ATOL)
    # the heading part is the short way round: alpha * (-0.08), never alpha * (2 pi - 0.08)
    assert abs(res.refG[0, 2] - rg[0, 2] - alpha * -0.08) < ATOL
    assert abs(res.refA[0, 3] - ra[0, 3] - alpha * -DYAW_UAV) < ATOL
    # and h uses Team.project (Eq. 21's P): the same numbers from the projected states
    dA = Team.project(xh[0]) - Team.project(meas[0])
    assert dA[3] > 6.0  # raw difference is ~2 pi - 0.07 ...
    assert abs(res.refA[0, 3] - ra[0, 3] - alpha * (dA[3] - 2 * math.pi)) < ATOL  # ... wrapped


@pytest.mark.timeout(180)
def test_alpha_zero_gives_the_node_reference(rescue_team):
    a = _agent_after_quiet_cycles(rescue_team, 0.0)
    meas = _offset_measurements(_x_hat(a))
    res = a.cycle(3, meas, [])
    assert not res.safety
    ra, rg = a.node_refs(a.tree.root)
    np.testing.assert_array_equal(res.refA, ra)
    np.testing.assert_array_equal(res.refG, rg)


def _box_beyond(ref_xyz, direction: int, R: float, gap: float, ground: bool) -> np.ndarray:
    """A box whose face is ``R + gap`` from ``ref`` along +axis ``direction``."""
    lo = np.array(ref_xyz, dtype=float) - 0.5
    hi = np.array(ref_xyz, dtype=float) + 0.5
    lo[direction] = ref_xyz[direction] + R + gap
    hi[direction] = ref_xyz[direction] + R + gap + 0.4
    if ground:
        lo[2], hi[2] = 0.0, 1.0
    return np.concatenate([lo, hi])


@pytest.mark.timeout(180)
@pytest.mark.parametrize("victim", [0, 1])
def test_correction_leaving_w_free_is_dropped_for_that_robot_only(rescue_team, victim):
    """A box just beyond robot ``victim``'s uncorrected reference, in the direction of
    its correction: the corrected reference would be inside the planning margin, so that
    robot gets r|P; every other robot keeps r|P + h."""
    alpha = 0.5
    team = rescue_team
    a = _agent_after_quiet_cycles(team, alpha)
    xh = _x_hat(a)
    meas = _offset_measurements(xh)
    next_key = _predicted_next_key(a)
    slot = int(np.flatnonzero((a.tree.key[: a.tree.n] == next_key) & a.tree.alive[: a.tree.n])[0])
    ra0, rg0 = a.node_refs(slot)
    hA, hG = _expected_h(alpha)
    R = team.params[victim].radius_m + team.scenario.constraints.obstacle_margin_m
    if victim == 0:  # the UAV: box above it, the correction lifts it by alpha * 0.25
        ref = ra0[0, :3]
        box = _box_beyond(ref, 2, R, 0.05, ground=False)
        corr = ref + hA[0, :3]
    else:  # a UGV: box east of it, the correction moves it by alpha * 0.3 east
        ref = np.array([rg0[victim - 1, 0], rg0[victim - 1, 1], 0.0])
        box = _box_beyond(ref, 0, R, 0.05, ground=True)
        corr = ref + np.array([*hG[victim - 1, :2], 0.0])
    dims = 3 if victim == 0 else 2  # UAVs: 3-D boxes; UGVs: the footprint of ground boxes

    def dist(p: np.ndarray) -> float:
        lo, hi = box[:dims], box[3 : 3 + dims]
        return float(np.linalg.norm(np.maximum(np.maximum(lo - p[:dims], p[:dims] - hi), 0.0)))

    assert dist(ref) > R and dist(corr) < R  # r|P free, r|P + h not
    a.set_extra_obstacles(box[None, :])
    res = a.cycle(3, meas, [])
    assert not res.safety
    assert int(a.tree.key[a.tree.root]) == next_key  # the box did not change the next node
    ra, rg = a.node_refs(a.tree.root)
    expA, expG = ra + hA, rg + hG
    if victim == 0:
        expA[0] = ra[0]
    else:
        expG[victim - 1] = rg[victim - 1]
    np.testing.assert_allclose(res.refA, expA, rtol=0, atol=ATOL)
    np.testing.assert_allclose(res.refG, expG, rtol=0, atol=ATOL)
    # the dropped robot's reference is exactly the node's (no partial correction)
    if victim == 0:
        np.testing.assert_array_equal(res.refA[0], ra[0])
    else:
        np.testing.assert_array_equal(res.refG[victim - 1], rg[victim - 1])
