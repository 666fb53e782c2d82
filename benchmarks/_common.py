"""Shared helpers of the benchmark scripts: argument parsing and JSON printing."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def sizes_arg(parser: argparse.ArgumentParser, default: tuple[int, ...]) -> None:
    parser.add_argument(
        "--sizes",
        type=int,
        nargs="+",
        default=list(default),
        help="team sizes (half UAVs, half UGVs)",
    )


def emit(result: Any) -> None:
    """Print one JSON document on stdout (machine-readable)."""
    json.dump(result, sys.stdout, indent=2)
    sys.stdout.write("\n")
