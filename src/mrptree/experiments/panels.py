"""Which snapshots of a mission make the panels of the paper's Figs. 4 and 5.

The runner records "initial configuration", "<stage> begins", "tree reaches goal of
<stage>", "t = X s" (every ``snapshot_every_s``) and "mission complete"/"end of run".
The panels (labels as in the paper's captions):

Fig. 4 (six):
  (a) initial configuration;
  (b) search begins: the UAV under way, the periodic snapshot nearest 40 % of the
      search stage;
  (c) first goal reached: the tree reaches the search goal; when it already did at
      t = 0 (the initial expansion reaches it) the last snapshot of the search stage,
      as the UAV arrives (the title says both times);
  (d) rescue begins: the team leaving in air-ground formation, the periodic snapshot
      nearest 25 % of the way from the start of the rescue to the tree reaching its goal
      (or 10 s into the rescue when the tree never reaches it), so (d) never comes after
      (e);
  (e) second goal: the tree reaches the rescue goal;
  (f) mission complete (or end of run).

Fig. 5 (four): (a) initial configuration; (b) aerial robots find ground robots (last
snapshot of the search stage); (c) team returns to the goal (the tree reaches the
rescue goal, else halfway through the rescue); (d) mission complete (or end of run).

A panel whose event never happened shows the nearest fallback and says so in its title.
"""

from __future__ import annotations

from typing import Any

from mrptree.errors import ConfigurationError, DataError


def _periodic(snaps: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [s for s in snaps if str(s["label"]).startswith("t = ")]


def _find(snaps: list[dict[str, Any]], label: str) -> dict[str, Any] | None:
    for s in snaps:
        if s["label"] == label:
            return s
    return None


def _nearest(
    snaps: list[dict[str, Any]], t: float, stage: int | None = None
) -> dict[str, Any] | None:
    pool = [s for s in _periodic(snaps) if stage is None or s["stage"] == stage]
    if not pool:
        pool = [s for s in snaps if stage is None or s["stage"] == stage] or snaps
    if not pool:
        return None
    return min(pool, key=lambda s: (abs(float(s["t_s"]) - t), s["tick"]))


def _last_of_stage(snaps: list[dict[str, Any]], stage: int) -> dict[str, Any] | None:
    pool = [s for s in snaps if s["stage"] == stage]
    return max(pool, key=lambda s: s["tick"]) if pool else None


def _as(s: dict[str, Any] | None, label: str, fallback: dict[str, Any]) -> dict[str, Any]:
    base = s if s is not None else fallback
    return {**base, "label": label, "source_label": base["label"]}


def select_panels(
    snaps: list[dict[str, Any]], summary: dict[str, Any], layout: str
) -> list[dict[str, Any]]:
    """The panel snapshots (copies with the panel's label; see the module doc)."""
    if not snaps:
        raise DataError("the run recorded no snapshots")
    stages = summary["stages"]
    first, last = snaps[0], snaps[-1]
    end_label = "mission complete" if summary.get("mission_complete") else "end of run"
    names = [st["name"] for st in stages]
    s_end = stages[0].get("reached_at_s") if stages else None  # first stage complete
    if len(stages) < 2:
        raise ConfigurationError("the figure layouts need a two-stage mission (search, rescue)")
    tree2 = stages[1].get("tree_reached_at_s")
    t_last = float(last["t_s"])
    if layout == "fig4":
        a = _as(_find(snaps, "initial configuration"), "initial configuration", first)
        t_b = 0.4 * s_end if s_end is not None else min(5.0, 0.2 * t_last)
        b = _as(_nearest(snaps, t_b, stage=0), f"{names[0]} begins", first)
        tr1 = _find(snaps, f"tree reaches goal of {names[0]}")
        if tr1 is not None and tr1["tick"] > 0:
            c = _as(tr1, "first goal reached by the tree", first)
        else:
            lab = "first goal reached"
            if tr1 is not None:
                lab += " (tree: t = 0.0 s)"
            c = _as(
                _last_of_stage(snaps, 0),
                lab if s_end is not None else "first goal not reached",
                first,
            )
        if s_end is not None:
            if tree2 is not None and tree2 >= s_end:
                t_d = s_end + 0.25 * (tree2 - s_end)  # before (e), however soon that is
            else:
                t_d = s_end + 10.0
            begins = _find(snaps, f"{names[1]} begins")
            near = _nearest(snaps, t_d, stage=1)
            if begins is not None and (near is None or (tree2 is not None and near["t_s"] > tree2)):
                near = begins  # the tree reached the goal too soon for a later snapshot
            d = _as(
                near,
                f"{names[1]} begins",
                last,
            )
        else:
            d = _as(None, f"{names[1]} never began", last)
        tr2 = _find(snaps, f"tree reaches goal of {names[1]}")
        e = (
            _as(tr2, "second goal reached by the tree", last)
            if tr2 is not None
            else _as(None, "second goal not reached by the tree", last)
        )
        f = _as(last, end_label, last)
        return [a, b, c, d, e, f]
    if layout == "fig5":
        a = _as(_find(snaps, "initial configuration"), "initial configuration", first)
        if s_end is not None:
            b = _as(_last_of_stage(snaps, 0), "aerial robots find ground robots", first)
        else:
            b = _as(
                _last_of_stage(snaps, 0), "aerial robots did not reach the ground robots", first
            )
        tr2 = _find(snaps, f"tree reaches goal of {names[1]}")
        if tr2 is not None:
            c = _as(tr2, "team returns to the goal (tree reaches it)", last)
        elif s_end is not None:
            c = _as(
                _nearest(snaps, 0.5 * (s_end + t_last), stage=1),
                "rescue under way (the tree never reached the goal)",
                last,
            )
        else:
            c = _as(None, "rescue never began", last)
        d = _as(last, end_label, last)
        return [a, b, c, d]
    raise ConfigurationError(f"unknown panel layout {layout!r}; allowed: fig4, fig5")
