"""The ``smampc`` command line.

Subcommands
-----------
plant
    Drive the simulated wire through a current triangle and minor loops, save PNG plots and
    print the validation table of ``../shared/sma-plant.md``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

__all__ = ["main"]


def _cmd_plant(args: argparse.Namespace) -> int:
    from smampc.plant_demo import plant_demo

    t0 = time.perf_counter()
    ok = plant_demo(Path(args.out), seed=args.seed)
    print(f"total wall time {time.perf_counter() - t0:.1f} s")
    return 0 if ok else 1


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``smampc`` command."""
    parser = argparse.ArgumentParser(
        prog="smampc",
        description="Adaptive predictive control of SMA wire actuators.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("plant", help="SMA wire demonstration: hysteresis plots and validation")
    p.add_argument("--out", default="results/plant", help="output directory for PNGs")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed")
    p.set_defaults(func=_cmd_plant)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``smampc`` command."""
    args = build_parser().parse_args(argv)
    result: int = args.func(args)
    return result


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
