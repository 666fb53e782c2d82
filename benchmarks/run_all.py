"""Every mrptree benchmark (``mrptree.bench.run_bench``); prints the JSON, table on stderr.

python benchmarks/run_all.py [--quick] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from _common import emit, sizes_arg
from rich.console import Console

from mrptree import bench


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--quick", action="store_true", help="short run (about two minutes)")
    p.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    sizes_arg(p, bench.SIZES)
    a = p.parse_args()
    err = Console(stderr=True)
    res = bench.run_bench(
        quick=a.quick,
        sizes=tuple(a.sizes),
        out=a.out,
        progress=lambda m: err.print(f"[dim]bench: {m}[/]"),
    )
    wide = err if err.is_terminal else Console(stderr=True, width=120)
    wide.print(bench.format_table(res))
    emit(res)
    sys.exit(0)


if __name__ == "__main__":
    main()
