"""Alg. 1 expansion time and Alg. 2 cycle time without expansion, per team size.

python benchmarks/planner.py [--sizes 2 10 50 100 200 1000] [--samples 21] [--cycles 30]
"""

from __future__ import annotations

import argparse

from _common import emit, sizes_arg

from mrptree import bench


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    sizes_arg(p, tuple(sorted(set(bench.SIZES) | set(bench.RATIO_SIZES))))
    p.add_argument("--samples", type=int, default=21, help="timed expansions per size")
    p.add_argument("--cycles", type=int, default=30, help="timed Alg. 2 cycles per size")
    p.add_argument("--budget", type=int, default=5, help="samples per Alg. 2 cycle")
    a = p.parse_args()
    with bench.one_core():
        exp = [bench.bench_expansion(n, samples=a.samples) for n in a.sizes]
        cyc = [bench.bench_cycle(n, cycles=a.cycles, budget=a.budget) for n in a.sizes]
        ratio = bench.bench_expansion_ratio(bench.RATIO_SIZES, samples=a.samples)
        emit(
            {
                "machine": bench.machine_info(),
                "expansion": exp,
                "cycle": cyc,
                "expansion_ratio": ratio,
            }
        )


if __name__ == "__main__":
    main()
