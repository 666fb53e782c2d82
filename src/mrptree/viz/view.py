"""A self-contained HTML replay page of a run (plotly; works offline).

The page has a 3D view (orbit, zoom: the obstacles as boxes, the goal regions, the
robots, their trails, the tree edges and the best path) beside a top view of the same, a
time slider and play / pause buttons. One frame per ``step_s`` of mission time (and the
last tick); the tree and best path are those of the latest snapshot at or before the
frame's time, at most ``max_edges`` tree edges per frame (an even subset of a larger tree,
to keep the page small). plotly.js is embedded in the file (``include_plotlyjs=True``), so
no network access is needed to open it.

Like the rest of :mod:`mrptree.viz`, this module draws what it is given and imports no
other mrptree module; ``plotly`` (the ``viz`` extra) is imported when a page is written.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.colors import to_hex

from mrptree.viz.plots import TREE_COLOR, UAV_COLOR, UGV_COLORS, robot_names

TRAIL_STEP = 5
"""Ticks between two trail points (the trails are drawn from the start of the run)."""


def frame_ticks(t: np.ndarray, step_s: float) -> np.ndarray:
    """The recorded ticks the page has frames for: one per ``step_s``, and the last tick."""
    t = np.asarray(t, dtype=np.float64)
    want = np.arange(t[0], t[-1] + 1e-9, step_s)
    ticks = np.searchsorted(t, want + 1e-9, side="right") - 1
    ticks = np.unique(np.clip(np.append(ticks, len(t) - 1), 0, len(t) - 1))
    return ticks


def _edges(snap: dict[str, Any] | None, max_edges: int) -> tuple[np.ndarray, np.ndarray]:
    """Tree edges as NaN-separated polylines: (3k, 3) points, and the best path (p, 3)."""
    if snap is None:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32)
    C = np.asarray(snap["centres"], dtype=np.float32)
    if C.ndim != 2 or C.shape[0] == 0:
        C3 = np.zeros((0, 3), np.float32)
    elif C.shape[1] >= 3:
        C3 = C[:, :3]
    else:
        C3 = np.column_stack([C[:, :2], np.zeros(len(C), np.float32)])
    P = np.asarray(snap["parents"])
    child = np.flatnonzero(P >= 0)
    if child.size > max_edges:
        child = child[np.linspace(0, child.size - 1, max_edges).astype(np.int64)]
    seg = np.full((child.size, 3, 3), np.nan, np.float32)
    if child.size:
        seg[:, 0] = C3[P[child]]
        seg[:, 1] = C3[child]
    path = np.asarray(snap["path"], dtype=np.float32)
    if path.ndim == 2 and path.shape[0] and path.shape[1] < 3:
        path = np.column_stack([path[:, :2], np.zeros(len(path), np.float32)])
    elif path.ndim != 2 or not path.shape[0]:
        path = np.zeros((0, 3), np.float32)
    return seg.reshape(-1, 3), path[:, :3]


def _boxes(scenario: Any) -> dict[str, Any]:
    """All obstacles as one triangle mesh (12 triangles a box), grey shaded by height."""
    sz = scenario.workspace.size_m[2]
    xs: list[float] = []
    ys: list[float] = []
    zs: list[float] = []
    ii: list[int] = []
    jj: list[int] = []
    kk: list[int] = []
    cols: list[str] = []
    tri = [
        (0, 1, 3),
        (0, 3, 2),
        (4, 5, 7),
        (4, 7, 6),
        (0, 1, 5),
        (0, 5, 4),
        (2, 3, 7),
        (2, 7, 6),
        (0, 2, 6),
        (0, 6, 4),
        (1, 3, 7),
        (1, 7, 5),
    ]
    for o in scenario.workspace.obstacles:
        (x0, y0, z0), (x1, y1, z1) = o.min_m, o.max_m
        base = len(xs)
        for z in (z0, z1):
            for y in (y0, y1):
                for x in (x0, x1):
                    xs.append(x)
                    ys.append(y)
                    zs.append(z)
        g = int(255 * (0.35 + 0.5 * (1 - z1 / sz)))
        for a, b, c in tri:
            ii.append(base + a)
            jj.append(base + b)
            kk.append(base + c)
            cols.append(f"rgb({g},{g},{g})")
    return {"x": xs, "y": ys, "z": zs, "i": ii, "j": jj, "k": kk, "facecolor": cols}


def build_figure(
    scenario: Any,
    log: dict[str, np.ndarray],
    snaps: list[dict[str, Any]],
    *,
    step_s: float = 1.0,
    max_edges: int = 1200,
):
    """The plotly figure (with its frames, slider and play / pause buttons)."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    t = np.asarray(log["t"], dtype=np.float64)
    uav = np.asarray(log["true_uav"], dtype=np.float32)
    ugv = np.asarray(log["true_ugv"], dtype=np.float32)
    nA, nG = uav.shape[1], ugv.shape[1]
    uav_names, ugv_names = robot_names(scenario)
    names = [uav_names[i] if i < len(uav_names) else f"UAV {i}" for i in range(nA)] + [
        ugv_names[i] if i < len(ugv_names) else f"UGV {i}" for i in range(nG)
    ]
    colors = [to_hex(UAV_COLOR)] * nA + [to_hex(UGV_COLORS[i % len(UGV_COLORS)]) for i in range(nG)]
    stage_names = [st.name for st in scenario.mission.stages]
    snaps = sorted(snaps, key=lambda s: int(s["tick"]))
    snap_ticks = np.array([int(s["tick"]) for s in snaps], dtype=np.int64)
    tree_col = to_hex(TREE_COLOR)
    sx, sy, sz = scenario.workspace.size_m

    def pos3(k: int) -> np.ndarray:
        p = np.zeros((nA + nG, 3), np.float32)
        p[:nA] = uav[k, :, :3]
        p[nA:, :2] = ugv[k, :, :2]
        return p

    def car(k: int, i: int) -> np.ndarray:
        """The car's outline: a triangle along its heading (closed polyline, metres)."""
        x, y, _v, psi = ugv[k, i, :4]
        pts = np.array([[1.0, 0.0], [-0.6, 0.6], [-0.6, -0.6], [1.0, 0.0]], np.float32)
        c, s = np.cos(psi), np.sin(psi)
        return pts @ np.array([[c, s], [-s, c]], np.float32) + np.array([x, y], np.float32)

    def dynamic(k: int) -> list[Any]:
        i = int(np.searchsorted(snap_ticks, k, side="right")) - 1
        snap = snaps[i] if i >= 0 and snaps else None
        seg, path = _edges(snap, max_edges)
        p = pos3(k)
        trail_ticks = np.append(np.arange(0, k + 1, TRAIL_STEP), k)
        traces: list[Any] = [
            go.Scatter3d(x=seg[:, 0], y=seg[:, 1], z=seg[:, 2]),
            go.Scatter3d(x=path[:, 0], y=path[:, 1], z=path[:, 2]),
            go.Scatter3d(
                x=p[:, 0],
                y=p[:, 1],
                z=p[:, 2],
                text=[f"{n} {z:.1f} m" for n, z in zip(names, p[:, 2], strict=True)],
            ),
            go.Scatter(x=seg[:, 0], y=seg[:, 1]),
            go.Scatter(x=path[:, 0], y=path[:, 1]),
            go.Scatter(x=p[:, 0], y=p[:, 1]),
        ]
        for i in range(nG):
            c = car(k, i)
            traces.append(go.Scatter(x=c[:, 0], y=c[:, 1]))
        for r in range(nA + nG):
            src = uav[trail_ticks, r, :3] if r < nA else ugv[trail_ticks, r - nA, :2]
            z = src[:, 2] if r < nA else np.zeros(len(src), np.float32)
            traces.append(go.Scatter3d(x=src[:, 0], y=src[:, 1], z=z))
            traces.append(go.Scatter(x=src[:, 0], y=src[:, 1]))
        return traces

    def title(k: int) -> str:
        st = int(log["stage"][k]) if "stage" in log else 0
        name = stage_names[st] if st < len(stage_names) else str(st)
        extra = ""
        if "safety" in log and bool(np.asarray(log["safety"])[: k + 1].any()):
            extra = f", safety actions so far: {int(np.asarray(log['safety'])[: k + 1].sum())}"
        return (
            f"{scenario.name}: t = {t[k]:.1f} s, stage {st + 1}/{len(stage_names)} ({name}){extra}"
        )

    fig = make_subplots(
        rows=1,
        cols=2,
        specs=[[{"type": "scene"}, {"type": "xy"}]],
        column_widths=[0.58, 0.42],
        subplot_titles=("3D view (drag to orbit)", "top view"),
        horizontal_spacing=0.04,
    )
    # static: obstacles, goals
    fig.add_trace(
        go.Mesh3d(
            **_boxes(scenario),
            opacity=0.55,
            flatshading=True,
            name="obstacles",
            hoverinfo="skip",
            showlegend=True,
        ),
        row=1,
        col=1,
    )
    ang = np.linspace(0, 2 * np.pi, 64)
    for j, st in enumerate(scenario.mission.stages):
        cx, cy = st.goal.center_m
        r = st.goal.radius_m
        col = "#1f77b4" if j == len(scenario.mission.stages) - 1 else "#d62728"
        gx, gy = cx + r * np.cos(ang), cy + r * np.sin(ang)
        fig.add_trace(
            go.Scatter3d(
                x=gx,
                y=gy,
                z=0 * gx,
                mode="lines",
                line={"color": col, "dash": "dash"},
                name=f"goal: {st.name}",
                legendgroup=f"goal{j}",
                hoverinfo="skip",
            ),
            row=1,
            col=1,
        )
        fig.add_trace(
            go.Scatter(
                x=gx,
                y=gy,
                mode="lines",
                line={"color": col, "dash": "dash"},
                name=f"goal: {st.name}",
                legendgroup=f"goal{j}",
                showlegend=False,
                hoverinfo="skip",
            ),
            row=1,
            col=2,
        )
    for o in scenario.workspace.obstacles:
        (x0, y0, _z0), (x1, y1, z1) = o.min_m, o.max_m
        g = int(255 * (0.35 + 0.5 * (1 - z1 / sz)))
        fig.add_shape(
            type="rect",
            x0=x0,
            y0=y0,
            x1=x1,
            y1=y1,
            fillcolor=f"rgb({g},{g},{g})",
            line={"color": "black", "width": 1},
            layer="below",
            row=1,
            col=2,
        )
    n_static = len(fig.data)
    # dynamic traces (styles here, data from the first frame)
    first = dynamic(0)
    styles: list[tuple[dict[str, Any], int]] = [
        (
            {
                "mode": "lines",
                "line": {"color": tree_col, "width": 1.5},
                "opacity": 0.6,
                "name": "tree",
                "legendgroup": "tree",
                "hoverinfo": "skip",
            },
            1,
        ),
        (
            {
                "mode": "lines",
                "line": {"color": "black", "width": 5},
                "name": "best path",
                "legendgroup": "path",
                "hoverinfo": "skip",
            },
            1,
        ),
        (
            {
                "mode": "markers",
                "marker": {"color": colors, "size": 6, "line": {"color": "black", "width": 1}},
                "name": "robots",
                "hoverinfo": "text",
            },
            1,
        ),
        (
            {
                "mode": "lines",
                "line": {"color": tree_col, "width": 0.8},
                "opacity": 0.7,
                "legendgroup": "tree",
                "showlegend": False,
                "hoverinfo": "skip",
            },
            2,
        ),
        (
            {
                "mode": "lines",
                "line": {"color": "black", "width": 2.5, "dash": "dot"},
                "legendgroup": "path",
                "showlegend": False,
                "hoverinfo": "skip",
            },
            2,
        ),
        (
            {
                "mode": "markers+text",
                "text": names,
                "textposition": "top right",
                "marker": {
                    "color": colors,
                    "size": [13] * nA + [4] * nG,
                    "line": {"color": "black", "width": 1},
                },
                "showlegend": False,
                "hoverinfo": "text+x+y",
            },
            2,
        ),
    ]
    for i in range(nG):
        styles.append(
            (
                {
                    "mode": "lines",
                    "fill": "toself",
                    "fillcolor": colors[nA + i],
                    "line": {"color": "black", "width": 1},
                    "showlegend": False,
                    "hoverinfo": "skip",
                },
                2,
            )
        )
    for r in range(nA + nG):
        styles.append(
            (
                {
                    "mode": "lines",
                    "line": {"color": colors[r], "width": 3},
                    "name": names[r],
                    "legendgroup": names[r],
                },
                1,
            )
        )
        styles.append(
            (
                {
                    "mode": "lines",
                    "line": {"color": colors[r], "width": 1.5},
                    "legendgroup": names[r],
                    "showlegend": False,
                },
                2,
            )
        )
    for tr, (style, subplot) in zip(first, styles, strict=True):
        tr.update(**style)
        fig.add_trace(tr, row=1, col=subplot)
    dyn_idx = list(range(n_static, len(fig.data)))
    ticks = frame_ticks(t, step_s)
    frames = [
        go.Frame(
            name=f"{t[k]:.1f}",
            data=dynamic(int(k)),
            traces=dyn_idx,
            layout={"title": {"text": title(int(k))}},
        )
        for k in ticks
    ]
    fig.frames = frames
    # the first frame's title and dynamic data are the initial state
    fig.update_layout(title={"text": title(0), "x": 0.02, "font": {"size": 14}})
    steps = [
        {
            "label": f.name,
            "method": "animate",
            "args": [
                [f.name],
                {
                    "frame": {"duration": 0, "redraw": True},
                    "mode": "immediate",
                    "transition": {"duration": 0},
                },
            ],
        }
        for f in frames
    ]
    fig.update_layout(
        height=760,
        margin={"l": 10, "r": 10, "t": 70, "b": 10},
        legend={"x": 0.0, "y": 0.0, "bgcolor": "rgba(255,255,255,0.7)", "font": {"size": 10}},
        scene={
            "xaxis": {"range": [0, sx], "title": {"text": "x (m)"}},
            "yaxis": {"range": [0, sy], "title": {"text": "y (m)"}},
            "zaxis": {"range": [0, sz], "title": {"text": "z (m)"}},
            "aspectmode": "manual",
            "aspectratio": {
                "x": sx / max(sx, sy),
                "y": sy / max(sx, sy),
                "z": 3 * sz / max(sx, sy),
            },
            "camera": {"eye": {"x": 0.9, "y": -1.4, "z": 0.9}},
        },
        xaxis={"range": [-0.5, sx + 0.5], "title": {"text": "x (m)"}, "constrain": "domain"},
        yaxis={"range": [-0.5, sy + 0.5], "title": {"text": "y (m)"}, "scaleanchor": "x"},
        updatemenus=[
            {
                "type": "buttons",
                "direction": "left",
                "x": 0.0,
                "y": -0.02,
                "xanchor": "left",
                "yanchor": "top",
                "showactive": False,
                "buttons": [
                    {
                        "label": "play",
                        "method": "animate",
                        "args": [
                            None,
                            {
                                "frame": {"duration": 250, "redraw": True},
                                "fromcurrent": True,
                                "transition": {"duration": 0},
                            },
                        ],
                    },
                    {
                        "label": "pause",
                        "method": "animate",
                        "args": [
                            [None],
                            {
                                "frame": {"duration": 0, "redraw": False},
                                "mode": "immediate",
                                "transition": {"duration": 0},
                            },
                        ],
                    },
                ],
            }
        ],
        sliders=[
            {
                "active": 0,
                "x": 0.12,
                "len": 0.88,
                "y": -0.02,
                "yanchor": "top",
                "currentvalue": {"prefix": "t = ", "suffix": " s"},
                "steps": steps,
            }
        ],
    )
    return fig


def write_view(
    out: Path,
    scenario: Any,
    log: dict[str, np.ndarray],
    snaps: list[dict[str, Any]],
    *,
    step_s: float = 1.0,
    max_edges: int = 1200,
) -> Path:
    """Write the replay page to ``out`` (one HTML file with plotly.js embedded)."""
    fig = build_figure(scenario, log, snaps, step_s=step_s, max_edges=max_edges)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.write_html(
        out,
        include_plotlyjs=True,
        include_mathjax=False,
        full_html=True,
        auto_play=False,
        config={"displaylogo": False, "responsive": True},
    )
    return out
