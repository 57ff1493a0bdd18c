"""The ``smampc`` command line.

Subcommands
-----------
plant
    Drive the simulated wire through a current triangle and minor loops, save PNG plots and
    print the validation table of ``../shared/sma-plant.md``.
reproduce
    The paper's experiments (pulse, step, 20 s and 80 s sines) with GPC, constrained GPC and
    PID on the simulated rig: PNG figures, ``metrics.json`` and ``report.md``.
codegen
    Generate the adaptive controller's step as a malloc-free C library.
robustness
    Monte Carlo study over perturbed wires, in parallel with Dask.

``python -m smampc`` runs the same :func:`main` as the ``smampc`` console script, and every
``--help`` shows the options' defaults.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

__all__ = ["main"]


def _invalid(command: str, exc: Exception) -> int:
    """Report an invalid argument in one line on stderr; the exit code 2 (as argparse)."""
    print(f"smampc {command}: {exc}", file=sys.stderr)
    return 2


def _cmd_plant(args: argparse.Namespace) -> int:
    from smampc._validation import check_int

    try:
        seed = check_int("seed", args.seed, 0)
    except (TypeError, ValueError) as exc:
        return _invalid("plant", exc)
    from smampc.plant_demo import plant_demo

    t0 = time.perf_counter()
    ok = plant_demo(Path(args.out), seed=seed)
    print(f"total wall time {time.perf_counter() - t0:.1f} s")
    return 0 if ok else 1


def _cmd_codegen(args: argparse.Namespace) -> int:
    from smampc.codegen import codegen_main

    return int(codegen_main(args.out, constrained=args.constrained, precision=args.precision))


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from smampc.experiments import reproduce_main

    return int(reproduce_main(Path(args.out), quick=args.quick, seed=args.seed))


def _cmd_robustness(args: argparse.Namespace) -> int:
    from smampc.robustness import robustness_main

    timeout = {} if args.connect_timeout is None else {"connect_timeout": args.connect_timeout}
    if args.controllers is not None:
        timeout["controllers"] = tuple(c.strip() for c in args.controllers.split(","))
    return int(
        robustness_main(
            n=args.n,
            out=Path(args.out),
            scheduler=args.scheduler,
            workers=args.workers,
            seed=args.seed,
            **timeout,
        )
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``smampc`` command (every ``--help`` shows the defaults)."""
    fmt = argparse.ArgumentDefaultsHelpFormatter
    parser = argparse.ArgumentParser(
        prog="smampc",
        description="Adaptive predictive control of SMA wire actuators.",
        formatter_class=fmt,
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name: str, summary: str) -> argparse.ArgumentParser:
        description = summary[0].upper() + summary[1:] + "."
        return sub.add_parser(name, help=summary, description=description, formatter_class=fmt)

    p = add("plant", "SMA wire demonstration: hysteresis plots and the validation table")
    p.add_argument("--out", default="results/plant", help="output directory for the PNGs")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (>= 0)")
    p.set_defaults(func=_cmd_plant)

    p = add("reproduce", "the paper's experiments: figures, metrics.json and report.md")
    p.add_argument("--out", default="results", help="output directory")
    p.add_argument("--quick", action="store_true", help="shorter runs (for smoke tests)")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (>= 0)")
    p.set_defaults(func=_cmd_reproduce)

    p = add("codegen", "generate the adaptive controller's step as a malloc-free C library")
    p.add_argument("--out", required=True, default=argparse.SUPPRESS,
                   help="output directory for the C sources (required)")
    p.add_argument("--constrained", action="store_true",
                   help="generate the current-limited (QP) variant")
    p.add_argument("--precision", choices=("double", "float"), default="double",
                   help="C floating type of the generated code")
    p.set_defaults(func=_cmd_codegen)

    p = add("robustness", "Monte Carlo study over perturbed wires, in parallel with Dask")
    p.add_argument("--n", type=int, default=100, help="number of perturbed wires")
    p.add_argument("--out", default="results/robustness", help="output directory")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help='address of an existing Dask scheduler (tcp://host:8786), or '
                        '"synchronous" to run in this process without Dask; '
                        'None: a local Dask cluster of --workers processes')
    p.add_argument("--connect-timeout", type=float, default=None, metavar="SECONDS",
                   help="seconds to wait for --scheduler; None: "
                        "smampc.robustness.CONNECT_TIMEOUT (10 s)")
    p.add_argument("--workers", type=int, default=2,
                   help="worker processes of the local cluster (without --scheduler)")
    p.add_argument("--seed", type=int, default=0,
                   help="master seed of the wire perturbations, faults and sensor noise")
    p.add_argument("--controllers", default=None, metavar="LIST",
                   help="comma-separated subset of gpc,cgpc,pid,pmpc; None: gpc,cgpc,pid")
    p.set_defaults(func=_cmd_robustness)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``smampc`` command.

    Returns
    -------
    int
        The exit code: 0 on success, 1 when a command's checks fail, 2 on invalid arguments
        (reported in one line on stderr, no traceback).
    """
    args = build_parser().parse_args(argv)
    result: int = args.func(args)
    return result


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
