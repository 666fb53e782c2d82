"""Benchmark of :class:`mrptree.planning.nnindex.NearestIndex`.

Run ``python -m mrptree.bench.nnindex`` (or ``python benchmarks/bench_nnindex.py`` in the
repository) to print query and insert timings for 10^3, 10^4 and 10^5 nodes;
:func:`mrptree.bench.bench_nn` puts :func:`bench_nn_query` in ``mrptree bench``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from mrptree.planning.nnindex import NearestIndex


def _warm_up(dim: int, groups: list[tuple[int, int, float]]) -> None:
    """Compile (or load from cache) every kernel so that timings exclude the JIT."""
    idx = NearestIndex(dim, groups, min_buffer=4)
    pts = np.random.default_rng(0).random((64, dim))
    for i in range(32):
        idx.insert(i, pts[i], i)
    idx.insert_many(np.arange(32, 64), pts[32:], np.arange(32, 64))
    idx.nearest(pts[0])
    idx.nearest_many(pts[:4])
    idx.remove(0)
    idx.remove_many(np.arange(1, 40))
    idx.rebuild()


def _time_queries(idx: NearestIndex, queries: np.ndarray) -> np.ndarray:
    """Wall time of each single ``nearest`` call, in microseconds."""
    out = np.empty(queries.shape[0])
    clock = time.perf_counter
    for j in range(queries.shape[0]):
        q = queries[j]
        t0 = clock()
        idx.nearest(q)
        out[j] = clock() - t0
    return out * 1e6


def bench_nn_query(
    n_nodes: int, dim: int = 3, n_queries: int = 2000, seed: int = 0
) -> dict[str, Any]:
    """Time inserts and single nearest-neighbour queries on ``n_nodes`` random points.

    The index is filled twice: once by ``n_nodes`` single :meth:`NearestIndex.insert`
    calls (as an RRT grows, so the insert buffer is in a typical, partly filled state and
    the time includes every automatic rebuild), once by one ``insert_many`` (a bulk build).
    Queries are timed one ``nearest`` call at a time, Python overhead included, on the
    incrementally built index; a few results are checked against brute force.

    Parameters
    ----------
    n_nodes : int
        Number of points (uniform in the unit cube).
    dim : int, optional
        Dimension; the metric is Euclidean (one group). Default 3.
    n_queries : int, optional
        Number of timed queries (uniform in the unit cube). Default 2000.
    seed : int, optional
        Random seed. Default 0.

    Returns
    -------
    dict
        ``n_nodes``, ``dim``, ``n_queries``; ``query_median_us``, ``query_mean_us``,
        ``query_p95_us`` (incrementally built index); ``bulk_query_median_us``,
        ``bulk_query_mean_us`` (bulk-built index, empty buffer); ``insert_total_s``
        (all single inserts, rebuilds included), ``insert_mean_us``; ``bulk_build_s``
        (``insert_many`` of all points, one tree build); ``buffer_size`` (points in the
        insert buffer during the incremental queries).
    """
    groups = [(0, dim, 1.0)]
    _warm_up(dim, groups)
    rng = np.random.default_rng(seed)
    pts = rng.random((n_nodes, dim))
    keys = rng.permutation(n_nodes).astype(np.int64)
    queries = rng.random((n_queries, dim))

    inc = NearestIndex(dim, groups)
    t0 = time.perf_counter()
    for i in range(n_nodes):
        inc.insert(i, pts[i], int(keys[i]))
    insert_total = time.perf_counter() - t0

    bulk = NearestIndex(dim, groups)
    t0 = time.perf_counter()
    bulk.insert_many(np.arange(n_nodes), pts, keys)
    bulk_build = time.perf_counter() - t0

    # correctness spot check against brute force (same result on both indexes)
    for q in queries[:20]:
        d = np.sqrt(((pts - q) ** 2).sum(axis=1))
        want = int(np.lexsort((keys, d))[0])
        if inc.nearest(q) != want or bulk.nearest(q) != want:
            raise AssertionError("NearestIndex disagrees with brute force")

    t_inc = _time_queries(inc, queries)
    t_bulk = _time_queries(bulk, queries)
    return {
        "n_nodes": n_nodes,
        "dim": dim,
        "n_queries": n_queries,
        "query_median_us": float(np.median(t_inc)),
        "query_mean_us": float(t_inc.mean()),
        "query_p95_us": float(np.percentile(t_inc, 95)),
        "bulk_query_median_us": float(np.median(t_bulk)),
        "bulk_query_mean_us": float(t_bulk.mean()),
        "insert_total_s": insert_total,
        "insert_mean_us": insert_total / n_nodes * 1e6,
        "bulk_build_s": bulk_build,
        "buffer_size": inc.buffer_size,
    }


def main() -> None:
    """Print the benchmark for 10^3, 10^4 and 10^5 nodes in dimension 3."""
    header = (
        f"{'nodes':>8} {'median us':>10} {'mean us':>9} {'p95 us':>8} {'bulk med':>9} "
        f"{'inserts s':>10} {'us/ins':>7} {'bulk s':>8} {'buffer':>7}"
    )
    print(header)
    for n in (10**3, 10**4, 10**5):
        r = bench_nn_query(n)
        print(
            f"{n:>8} {r['query_median_us']:>10.2f} {r['query_mean_us']:>9.2f} "
            f"{r['query_p95_us']:>8.2f} {r['bulk_query_median_us']:>9.2f} "
            f"{r['insert_total_s']:>10.3f} {r['insert_mean_us']:>7.2f} "
            f"{r['bulk_build_s']:>8.4f} {r['buffer_size']:>7}"
        )


if __name__ == "__main__":
    main()
