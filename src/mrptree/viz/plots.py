"""Top views like the paper's Figs. 4-5, a 3D view, and helpers for the experiments.

The figures are :class:`matplotlib.figure.Figure` objects drawn without pyplot, so no
backend is selected (``matplotlib.use``) and the user's backend and pyplot state are
left alone: ``savefig`` renders them with the Agg canvas whatever the backend.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

UAV_COLOR = "tab:red"
UGV_COLORS = [
    "tab:green",
    "tab:purple",
    "tab:orange",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
]
BASE_COLOR = "tab:blue"
SITE_COLOR = "tab:red"
TREE_COLOR = "#2f6fb0"
"""The tree's edges: a mid blue that shows on the white ground and the grey obstacles."""


def new_figure(**kwargs: Any) -> Figure:
    """A figure not managed by pyplot (no backend selected; garbage-collected when unused)."""
    return Figure(**kwargs)


def draw_world(ax, scenario: Any) -> None:
    """Obstacles (shaded by height), workspace border, goal regions."""
    sx, sy, sz = scenario.workspace.size_m
    ax.add_patch(Rectangle((0, 0), sx, sy, fill=False, lw=1.5, color="k"))
    for o in scenario.workspace.obstacles:
        (x0, y0, _z0), (x1, y1, z1) = o.min_m, o.max_m
        shade = 0.35 + 0.5 * (1 - z1 / sz)
        ax.add_patch(
            Rectangle((x0, y0), x1 - x0, y1 - y0, color=str(shade), ec="k", lw=0.6, zorder=1)
        )
        ax.text(
            0.5 * (x0 + x1),
            0.5 * (y0 + y1),
            f"{z1:g} m",
            ha="center",
            va="center",
            fontsize=6,
            color="w",
            zorder=2,
        )
    stages = scenario.mission.stages
    for i, st in enumerate(stages):
        col = BASE_COLOR if i == len(stages) - 1 else SITE_COLOR
        ax.add_patch(
            Circle(
                st.goal.center_m,
                st.goal.radius_m,
                fill=False,
                color=col,
                lw=1.5,
                ls="--",
                zorder=3,
                label=f"goal: {st.name}",
            )
        )
    ax.set_xlim(-0.5, sx + 0.5)
    ax.set_ylim(-0.5, sy + 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def tree_to_show(
    snaps: list[dict[str, Any]], final_stage: int | None = None
) -> dict[str, Any] | None:
    """The snapshot a final top view shows.

    The very last snapshot (mission complete) is a tree pruned to the few nodes inside the
    goal. Shown instead: the moment the tree first reached the goal of the mission's last
    stage (``final_stage``, the index of the last stage), the tree that found the route;
    when the run never got there, the largest tree of the last stage it was in.
    """
    if not snaps:
        return None
    if final_stage is not None:
        reach = [
            s
            for s in snaps
            if int(s["stage"]) == final_stage and str(s["label"]).startswith("tree reaches goal")
        ]
        if reach:
            return reach[-1]
    last = max(int(s["stage"]) for s in snaps)
    same = [s for s in snaps if int(s["stage"]) == last]
    return max(same, key=lambda s: len(s["centres"]))


def draw_tree(
    ax,
    snap: dict[str, Any],
    color: str = TREE_COLOR,
    path_label: str = "best path $P$",
    tree_label: str = "tree $T_r$ (formation centres)",
) -> None:
    C = np.asarray(snap["centres"])
    P = np.asarray(snap["parents"])
    if C.shape[0] > 1:
        m = P >= 0
        segs = np.stack([C[P[m], :2], C[m, :2]], axis=1)
        ax.add_collection(
            LineCollection(
                list(segs),
                colors=color,
                linewidths=0.6,
                alpha=0.75,
                zorder=4,
                label=tree_label,
            )
        )
    path = np.asarray(snap["path"])
    if path.shape[0] > 1:
        ax.plot(path[:, 0], path[:, 1], "k:", lw=1.8, zorder=6, label=path_label)


def robot_names(scenario: Any) -> tuple[list[str], list[str]]:
    """The UAVs' and the UGVs' names in team order (the run log's column order)."""
    robots = getattr(scenario, "robots", None) or []
    return (
        [r.name for r in robots if r.type == "uav"],
        [r.name for r in robots if r.type == "ugv"],
    )


def draw_trajectories(
    ax,
    log: dict[str, np.ndarray],
    upto: int | None = None,
    names: tuple[list[str], list[str]] | None = None,
) -> None:
    """Trajectories, one colour per car (named in the legend), the UAVs in red."""
    tu = log["true_uav"][:upto] if upto is not None else log["true_uav"]
    tg = log["true_ugv"][:upto] if upto is not None else log["true_ugv"]
    for i in range(tu.shape[1]):
        ax.plot(
            tu[:, i, 0],
            tu[:, i, 1],
            color=UAV_COLOR,
            lw=1.0,
            zorder=7,
            label=("UAV trajectories" if tu.shape[1] > 1 else "UAV trajectory") if i == 0 else None,
        )
        ax.plot(tu[-1, i, 0], tu[-1, i, 1], "^", color=UAV_COLOR, ms=6, mec="k", zorder=8)
    ugv_names = names[1] if names else []
    for i in range(tg.shape[1]):
        col = UGV_COLORS[i % len(UGV_COLORS)]
        name = ugv_names[i] if i < len(ugv_names) else f"UGV {i}"
        ax.plot(
            tg[:, i, 0],
            tg[:, i, 1],
            color=col,
            lw=1.0,
            zorder=7,
            label=f"{name} (UGV) trajectory",
        )
        ax.plot(tg[-1, i, 0], tg[-1, i, 1], "s", color=col, ms=5, mec="k", zorder=8)


def top_view(
    scenario: Any,
    log: dict[str, np.ndarray],
    snap: dict[str, Any] | None,
    path: Path,
    title: str,
    path_label: str = "best path $P$",
) -> Path:
    fig = new_figure(figsize=(6.2, 7.6))
    ax = fig.subplots()
    draw_world(ax, scenario)
    if snap is not None:
        label = "tree $T_r$ (formation centres)"
        if "t_s" in snap:
            label += f", t = {float(snap['t_s']):.1f} s"
        draw_tree(ax, snap, path_label=path_label, tree_label=label)
    draw_trajectories(ax, log, names=robot_names(scenario))
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper left", fontsize=7, framealpha=0.85)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    return path


def panels(
    scenario: Any,
    log: dict[str, np.ndarray],
    snaps: list[dict[str, Any]],
    path: Path,
    title: str,
    ncols: int = 3,
) -> Path:
    """One panel per snapshot (tree, best path, trajectories up to that time)."""
    n = len(snaps)
    nrows = int(np.ceil(n / ncols))
    fig = new_figure(figsize=(4.2 * ncols, 5.2 * nrows))
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for k, ax in enumerate(axes.ravel()):
        if k >= n:
            ax.axis("off")
            continue
        s = snaps[k]
        draw_world(ax, scenario)
        draw_tree(ax, s)
        draw_trajectories(ax, log, upto=int(s["tick"]) + 1, names=robot_names(scenario))
        ax.set_title(f"({chr(97 + k)}) {s['label']}, t = {s['t_s']:.1f} s", fontsize=9)
        if k == 0:
            ax.legend(loc="upper left", fontsize=6, framealpha=0.85)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def frame_3d(ax, scenario: Any) -> None:
    """Limits, aspect (height drawn 3x) and labels of a 3-D view of the workspace."""
    sx, sy, sz = scenario.workspace.size_m
    ax.set_xlim(0, sx)
    ax.set_ylim(0, sy)
    ax.set_zlim(0, sz)
    ax.set_box_aspect((sx, sy, 3 * sz))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")


def view_3d(scenario: Any, log: dict[str, np.ndarray], path: Path, title: str) -> Path:
    fig = new_figure(figsize=(7, 6))
    ax = fig.add_subplot(111, projection="3d")
    for o in scenario.workspace.obstacles:
        (x0, y0, z0), (x1, y1, z1) = o.min_m, o.max_m
        xx, yy = np.meshgrid([x0, x1], [y0, y1])
        ax.plot_surface(xx, yy, np.full_like(xx, z1), color="0.6", alpha=0.5)
        for xs, ys in (
            ([x0, x1], [y0, y0]),
            ([x0, x1], [y1, y1]),
            ([x0, x0], [y0, y1]),
            ([x1, x1], [y0, y1]),
        ):
            X, Z = np.meshgrid(xs, [z0, z1])
            Y, _ = np.meshgrid(ys, [z0, z1])
            ax.plot_surface(X, Y, Z, color="0.6", alpha=0.35)
    tu = log["true_uav"]
    tg = log["true_ugv"]
    for i in range(tu.shape[1]):
        ax.plot(
            tu[:, i, 0],
            tu[:, i, 1],
            tu[:, i, 2],
            color=UAV_COLOR,
            lw=1.2,
            label="UAVs" if i == 0 else None,
        )
    for i in range(tg.shape[1]):
        ax.plot(
            tg[:, i, 0],
            tg[:, i, 1],
            np.zeros(tg.shape[0]),
            color=UGV_COLORS[i % 7],
            lw=1.0,
            label="UGVs" if i == 0 else None,
        )
    frame_3d(ax, scenario)
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path
