"""Run-log file format (``run.npz``) and ``summary.json``.

``run.npz`` is a NumPy archive (``numpy.load(path)``) with, for T recorded ticks,
nA UAVs and nG UGVs (team order: UAVs then UGVs, in scenario order):

=================  ==============  ====================================================
key                shape           meaning
=================  ==============  ====================================================
t                  (T,)            time of the tick (s)
true_uav           (T, nA, 12)     true UAV states [x,y,z,vx,vy,vz,phi,theta,psi,p,q,r]
true_ugv           (T, nG, 5)      true UGV states [x, y, v, psi, r]
meas_uav/meas_ugv  like true       measured (noisy, filtered) states
ref_uav            (T, nA, 4)      applied references [x, y, z, psi]
ref_ugv            (T, nG, 3)      applied references [x, y, psi]
pred_uav/pred_ugv  like true       prediction x_hat (tree root), NaN when not in the tree
stage              (T,)            mission stage index
safety             (T,)            a safety action was applied
tree_nodes         (T,)            nodes in the (first) agent's tree
k_team             (T,)            agreed sample index
cycle_ms           (T,)            mean wall time of one agent's Alg. 2 iteration (ms)
plan_ms            (T,)            of which before the expansion (ms; 0: did not run)
expand_ms          (T,)            of which the expansion, Alg. 1 (ms)
fingerprint        (T, n) uint64   committed tree fingerprint of each robot's agent after
                                   the tick (team order; shared planner: the same in all
                                   columns; 0 where absent)
alive              (T, n) bool     the robot's agent ran that tick
snap{i}_centres    (m, D) float32  tree snapshot i: node formation centres
snap{i}_parents    (m,) int32      parent index within the snapshot (-1: root)
snap{i}_path       (p, D) float32  best path of snapshot i (the node centres it goes by)
meta               ()              JSON string: scenario name, snapshot labels/ticks
=================  ==============  ====================================================

Snapshots. ``mrptree run`` takes a tree snapshot every second of mission time
(``MissionRunner(snapshot_every_s=1.0)``, labelled ``t = 12.0 s``) as well as at the key
moments (the initial configuration, each stage's beginning, the first time the tree
reaches each stage's goal, the end of the run), in time order; ``meta["snapshots"][i]``
holds snapshot i's ``tick``, ``t_s``, ``label`` and ``stage`` (the agreed sample index
``k_team`` at that tick is ``k_team[tick]``). D is the formation-centre dimension of the
stage (3 for a UAV-only stage, 2 for an air-ground formation), so it may change between
snapshots. The centres and paths are stored as float32 (exact to a few micrometres in a
workspace of tens of metres) and the parents as int32, which halves the file; logs
written before (float64 / int64 arrays, key moments only) load the same way, and
:func:`load_run` returns the arrays with the dtypes they were written with.

Size of the Fig. 4 run (``mrptree run sar_1uav_4ugv``, 661 ticks, 66 s of mission):
0.85 MB with the 5 key-moment snapshots only (before snapshots every second); 23.8 MB
with 71 snapshots (trees of up to 25 000 nodes) stored as float64/int64; 12.4 MB as
stored now (float32/int32), of which 0.5 MB is the per-tick log.

``scenario.json`` (written by ``mrptree run`` next to ``run.npz``) is the scenario
as it ran (``Scenario.model_dump(mode="json")``, seed overrides applied): what
``mrptree animate``, ``view`` and ``export`` draw the obstacles and goals from.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np


def save_run(
    out_dir: Path,
    summary: dict[str, Any],
    log: dict[str, np.ndarray],
    snapshots: list[dict[str, Any]],
) -> tuple[Path, Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    arrays = dict(log)
    snaps_meta: list[dict[str, Any]] = []
    meta: dict[str, Any] = {"scenario": summary.get("scenario"), "snapshots": snaps_meta}
    for i, s in enumerate(snapshots):
        arrays[f"snap{i}_centres"] = np.asarray(s["centres"], dtype=np.float32)
        arrays[f"snap{i}_parents"] = np.asarray(s["parents"], dtype=np.int32)
        arrays[f"snap{i}_path"] = np.asarray(s["path"], dtype=np.float32)
        snaps_meta.append({k: s[k] for k in ("tick", "t_s", "label", "stage")})
    arrays["meta"] = np.array(json.dumps(meta))
    npz = out_dir / "run.npz"
    np.savez_compressed(npz, **arrays)  # type: ignore[arg-type]
    js = out_dir / "summary.json"
    js.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return js, npz


def load_run(path: Path) -> tuple[dict[str, np.ndarray], list[dict[str, Any]]]:
    with np.load(path, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    meta = json.loads(str(data.pop("meta")))
    snaps = []
    for i, m in enumerate(meta["snapshots"]):
        snaps.append(
            {
                **m,
                "centres": data.pop(f"snap{i}_centres"),
                "parents": data.pop(f"snap{i}_parents"),
                "path": data.pop(f"snap{i}_path"),
            }
        )
    return data, snaps
