"""Export a run as an MCAP recording with Foxglove schemas (``foxglove-sdk``).

Open the file in Foxglove (File > Open local file) and add a 3D panel: the obstacles,
goals, robots, the tree and the best path are scene entities in the ``world`` frame, and
each robot has its own frame. Topics (``T`` recorded ticks, ``S`` snapshots, one
``<name>`` per robot, team order):

======================  =======================  ========  ==================================
topic                   schema                   messages  content
======================  =======================  ========  ==================================
/scene/world            foxglove.SceneUpdate     1         obstacles (cubes) and goal regions
                                                           (flat cylinders), at the first tick
/scene/robots           foxglove.SceneUpdate     T         one entity per robot: a box along
                                                           a car's heading, a sphere for a
                                                           UAV, with its name
/scene/tree             foxglove.SceneUpdate     S         the snapshot's tree (a line list
                                                           of its edges) and best path
/tf/<name>              foxglove.FrameTransform  T         world -> <name>: position and
                                                           attitude (cars: heading)
/best_path              foxglove.PosesInFrame    S         the snapshot's best path (poses)
/state/<name>           mrptree.RobotState       T         JSON: true, measured, predicted
                        (JSON schema)                      states and the applied reference
/mission                mrptree.MissionStatus    T         JSON: stage, safety action, tree
                        (JSON schema)                      nodes, k_team, cycle time
======================  =======================  ========  ==================================

Every message's log time (and its ``timestamp`` field) is the mission time of its tick,
from 0 ns at the first tick; snapshots at the time of the tick they were taken. The state
layouts are those of :mod:`mrptree.runlog` (UAV: ``[x,y,z,vx,vy,vz,phi,theta,psi,p,q,r]``,
UGV: ``[x,y,v,psi,r]``; predicted: ``null`` where the robot was not in the tree).

Like the rest of :mod:`mrptree.viz`, this module writes what it is given and imports no
other mrptree module; ``foxglove-sdk`` (the ``foxglove`` extra) is imported when a file is
written.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.colors import to_rgba

from mrptree.viz.plots import TREE_COLOR, UAV_COLOR, UGV_COLORS, robot_names

STATE_SCHEMA: dict[str, Any] = {
    "title": "mrptree.RobotState",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
        "robot": {"type": "string"},
        "type": {"type": "string", "enum": ["uav", "ugv"]},
        "layout": {"type": "array", "items": {"type": "string"}},
        "true": {"type": "array", "items": {"type": "number"}},
        "measured": {"type": "array", "items": {"type": "number"}},
        "predicted": {"type": ["array", "null"], "items": {"type": "number"}},
        "reference": {"type": "array", "items": {"type": "number"}},
    },
}
MISSION_SCHEMA: dict[str, Any] = {
    "title": "mrptree.MissionStatus",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
        "t_s": {"type": "number"},
        "stage": {"type": "integer"},
        "stage_name": {"type": "string"},
        "safety": {"type": "boolean"},
        "tree_nodes": {"type": "integer"},
        "k_team": {"type": "integer"},
        "cycle_ms": {"type": "number"},
    },
}
UAV_LAYOUT = ["x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r"]
UGV_LAYOUT = ["x", "y", "v", "psi", "r"]


def _ns(t_s: float, t0: float) -> int:
    return int(round((t_s - t0) * 1e9))


def _quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the ZYX rotation yaw, pitch, roll."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def _list(a: np.ndarray) -> list[float]:
    return [float(v) for v in np.asarray(a, dtype=np.float64).ravel()]


def write_mcap(
    out: Path,
    scenario: Any,
    log: dict[str, np.ndarray],
    snaps: list[dict[str, Any]],
) -> dict[str, int]:
    """Write the recording to ``out`` (overwritten); returns the message count per topic."""
    import foxglove
    from foxglove import channels as ch
    from foxglove import messages as fm

    t = np.asarray(log["t"], dtype=np.float64)
    t0 = float(t[0])
    uav = np.asarray(log["true_uav"], dtype=np.float64)
    ugv = np.asarray(log["true_ugv"], dtype=np.float64)
    nA, nG = uav.shape[1], ugv.shape[1]
    uav_names, ugv_names = robot_names(scenario)
    names = [uav_names[i] if i < len(uav_names) else f"uav{i}" for i in range(nA)] + [
        ugv_names[i] if i < len(ugv_names) else f"ugv{i}" for i in range(nG)
    ]
    stage_names = [st.name for st in scenario.mission.stages]

    def color(c: Any, a: float = 1.0) -> Any:
        r, g, b, _ = to_rgba(c)
        return fm.Color(r=r, g=g, b=b, a=a)

    def stamp(ns: int) -> Any:
        return fm.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)

    def pose(x: float, y: float, z: float, q=(0.0, 0.0, 0.0, 1.0)) -> Any:
        return fm.Pose(
            position=fm.Vector3(x=x, y=y, z=z),
            orientation=fm.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
        )

    counts: dict[str, int] = {}

    def log_to(channel: Any, msg: Any, ns: int) -> None:
        channel.log(msg, log_time=ns)
        counts[channel.topic] = counts.get(channel.topic, 0) + 1

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    ctx = foxglove.Context()
    writer = foxglove.open_mcap(out, allow_overwrite=True, context=ctx)
    try:
        world_ch = ch.SceneUpdateChannel("/scene/world", context=ctx)
        robots_ch = ch.SceneUpdateChannel("/scene/robots", context=ctx)
        tree_ch = ch.SceneUpdateChannel("/scene/tree", context=ctx)
        path_ch = ch.PosesInFrameChannel("/best_path", context=ctx)
        tf_ch = [ch.FrameTransformChannel(f"/tf/{n}", context=ctx) for n in names]
        state_ch = [
            foxglove.Channel(
                f"/state/{n}", schema=STATE_SCHEMA, message_encoding="json", context=ctx
            )
            for n in names
        ]
        mission_ch = foxglove.Channel(
            "/mission", schema=MISSION_SCHEMA, message_encoding="json", context=ctx
        )

        # -- the world, once -------------------------------------------------------------
        sx, sy, sz = scenario.workspace.size_m
        cubes = []
        for o in scenario.workspace.obstacles:
            lo, hi = np.asarray(o.min_m, float), np.asarray(o.max_m, float)
            c = 0.5 * (lo + hi)
            g = 0.35 + 0.5 * (1 - hi[2] / sz)
            cubes.append(
                fm.CubePrimitive(
                    pose=pose(*c),
                    size=fm.Vector3(x=hi[0] - lo[0], y=hi[1] - lo[1], z=hi[2] - lo[2]),
                    color=fm.Color(r=g, g=g, b=g, a=0.8),
                )
            )
        goals = []
        for j, st in enumerate(scenario.mission.stages):
            cx, cy = st.goal.center_m
            d = 2 * st.goal.radius_m
            col = "tab:blue" if j == len(stage_names) - 1 else "tab:red"
            goals.append(
                fm.CylinderPrimitive(
                    pose=pose(cx, cy, 0.01),
                    size=fm.Vector3(x=d, y=d, z=0.02),
                    bottom_scale=1.0,
                    top_scale=1.0,
                    color=color(col, 0.35),
                )
            )
        ns0 = _ns(t0, t0)
        border = [
            fm.Point3(x=x, y=y, z=0.0) for x, y in ((0, 0), (sx, 0), (sx, sy), (0, sy), (0, 0))
        ]
        log_to(
            world_ch,
            fm.SceneUpdate(
                entities=[
                    fm.SceneEntity(
                        timestamp=stamp(ns0), frame_id="world", id="obstacles", cubes=cubes
                    ),
                    fm.SceneEntity(
                        timestamp=stamp(ns0), frame_id="world", id="goals", cylinders=goals
                    ),
                    fm.SceneEntity(
                        timestamp=stamp(ns0),
                        frame_id="world",
                        id="workspace",
                        lines=[
                            fm.LinePrimitive(
                                type=fm.LinePrimitiveLineType.LineStrip,
                                thickness=0.1,
                                points=border,
                                color=color("k"),
                            )
                        ],
                    ),
                ]
            ),
            ns0,
        )

        # -- every tick: robots, transforms, states, mission status ---------------------
        meas_uav = np.asarray(log.get("meas_uav", uav), dtype=np.float64)
        meas_ugv = np.asarray(log.get("meas_ugv", ugv), dtype=np.float64)
        pred_uav = np.asarray(log.get("pred_uav", np.full_like(uav, np.nan)), dtype=np.float64)
        pred_ugv = np.asarray(log.get("pred_ugv", np.full_like(ugv, np.nan)), dtype=np.float64)
        ref_uav = np.asarray(log.get("ref_uav", np.zeros((len(t), nA, 4))), dtype=np.float64)
        ref_ugv = np.asarray(log.get("ref_ugv", np.zeros((len(t), nG, 3))), dtype=np.float64)
        stage = np.asarray(log.get("stage", np.zeros(len(t), int)))
        safety = np.asarray(log.get("safety", np.zeros(len(t), bool)), dtype=bool)
        nodes = np.asarray(log.get("tree_nodes", np.zeros(len(t), int)))
        k_team = np.asarray(log.get("k_team", np.zeros(len(t), int)))
        cycle_ms = np.asarray(log.get("cycle_ms", np.zeros(len(t))), dtype=np.float64)
        for k in range(len(t)):
            ns = _ns(float(t[k]), t0)
            ts = stamp(ns)
            ents = []
            for r in range(nA + nG):
                if r < nA:
                    x, y, z = uav[k, r, :3]
                    q = _quat(*uav[k, r, 6:9])
                    kind, true, meas, pred, ref = (
                        "uav",
                        uav[k, r],
                        meas_uav[k, r],
                        pred_uav[k, r],
                        ref_uav[k, r],
                    )
                    prim: dict[str, Any] = {
                        "spheres": [
                            fm.SpherePrimitive(
                                pose=pose(x, y, z, q),
                                size=fm.Vector3(x=0.8, y=0.8, z=0.4),
                                color=color(UAV_COLOR),
                            )
                        ]
                    }
                    layout = UAV_LAYOUT
                else:
                    i = r - nA
                    x, y, z = ugv[k, i, 0], ugv[k, i, 1], 0.0
                    q = _quat(0.0, 0.0, ugv[k, i, 3])
                    kind, true, meas, pred, ref = (
                        "ugv",
                        ugv[k, i],
                        meas_ugv[k, i],
                        pred_ugv[k, i],
                        ref_ugv[k, i],
                    )
                    prim = {
                        "cubes": [
                            fm.CubePrimitive(
                                pose=pose(x, y, 0.25, q),
                                size=fm.Vector3(x=1.2, y=0.8, z=0.5),
                                color=color(UGV_COLORS[i % len(UGV_COLORS)]),
                            )
                        ]
                    }
                    layout = UGV_LAYOUT
                prim["texts"] = [
                    fm.TextPrimitive(
                        pose=pose(x, y, z + 1.0),
                        billboard=True,
                        font_size=14.0,
                        scale_invariant=True,
                        color=color("k"),
                        text=names[r],
                    )
                ]
                ents.append(fm.SceneEntity(timestamp=ts, frame_id="world", id=names[r], **prim))
                log_to(
                    tf_ch[r],
                    fm.FrameTransform(
                        timestamp=ts,
                        parent_frame_id="world",
                        child_frame_id=names[r],
                        translation=fm.Vector3(x=x, y=y, z=z),
                        rotation=fm.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
                    ),
                    ns,
                )
                log_to(
                    state_ch[r],
                    {
                        "timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000},
                        "robot": names[r],
                        "type": kind,
                        "layout": layout,
                        "true": _list(true),
                        "measured": _list(meas),
                        "predicted": None if np.isnan(pred).any() else _list(pred),
                        "reference": _list(ref),
                    },
                    ns,
                )
            log_to(robots_ch, fm.SceneUpdate(entities=ents), ns)
            st = int(stage[k])
            log_to(
                mission_ch,
                {
                    "timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000},
                    "t_s": float(t[k]),
                    "stage": st,
                    "stage_name": stage_names[st] if st < len(stage_names) else str(st),
                    "safety": bool(safety[k]),
                    "tree_nodes": int(nodes[k]),
                    "k_team": int(k_team[k]),
                    "cycle_ms": float(cycle_ms[k]),
                },
                ns,
            )

        # -- snapshots: the tree and the best path ----------------------------------------
        for s in sorted(snaps, key=lambda s: int(s["tick"])):
            k = min(max(int(s["tick"]), 0), len(t) - 1)
            ns = _ns(float(t[k]), t0)
            ts = stamp(ns)
            C = np.asarray(s["centres"], dtype=np.float64)
            P = np.asarray(s["parents"])
            pts3 = np.zeros((len(C), 3))
            if len(C):
                pts3[:, : min(3, C.shape[1])] = C[:, :3]
            child = np.flatnonzero(P >= 0)
            idx = np.stack([P[child], child], axis=1).ravel().astype(int).tolist()
            points = [fm.Point3(x=p[0], y=p[1], z=p[2]) for p in pts3.tolist()]
            path = np.asarray(s["path"], dtype=np.float64)
            p3 = np.zeros((len(path), 3))
            if len(path):
                p3[:, : min(3, path.shape[1])] = path[:, :3]
            lines = []
            if idx:
                lines.append(
                    fm.LinePrimitive(
                        type=fm.LinePrimitiveLineType.LineList,
                        thickness=0.05,
                        points=points,
                        indices=idx,
                        color=color(TREE_COLOR, 0.7),
                    )
                )
            if len(p3) > 1:
                lines.append(
                    fm.LinePrimitive(
                        type=fm.LinePrimitiveLineType.LineStrip,
                        thickness=0.15,
                        points=[fm.Point3(x=a, y=b, z=c) for a, b, c in p3.tolist()],
                        color=color("k"),
                    )
                )
            log_to(
                tree_ch,
                fm.SceneUpdate(
                    entities=[
                        fm.SceneEntity(
                            timestamp=ts,
                            frame_id="world",
                            id="tree",
                            lines=lines,
                            metadata=[fm.KeyValuePair(key="label", value=str(s["label"]))],
                        )
                    ]
                ),
                ns,
            )
            log_to(
                path_ch,
                fm.PosesInFrame(
                    timestamp=ts,
                    frame_id="world",
                    poses=[pose(a, b, c) for a, b, c in p3.tolist()],
                ),
                ns,
            )
    finally:
        writer.close()
    return counts
