"""The ``smampc`` command line.

Subcommands
-----------
plant
    Drive the simulated wire through a current triangle and minor loops, save PNG plots and
    print the plant's validation table.
reproduce
    The paper's experiments (pulse, step, 20 s and 80 s sines) with GPC, constrained GPC and
    PID on the simulated rig: PNG figures, ``metrics.json`` and ``report.md``.
bound
    The best open-loop current found for each experiment from several warm starts
    (multi-start study): ``bound.json``, ``bound.md``, wall time.
codegen
    Generate the adaptive controller's step as a malloc-free C library.
robustness
    Monte Carlo study over perturbed wires, in parallel with Dask.

``python -m smampc`` runs the same :func:`main` as the ``smampc`` console script, and every
``--help`` shows the options' defaults.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from smampc._extras import MissingExtraError

__all__ = ["build_parser", "check_out_path", "main", "version"]


def version() -> str:
    """The installed smampc's version, from its package metadata (``smampc.__version__``)."""
    from smampc import __version__

    return __version__


class _Parser(argparse.ArgumentParser):
    """argparse's parser with its errors in one line on stderr (exit 2), no usage block."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _invalid(command: str, exc: Exception) -> int:
    """Report an invalid argument in one line on stderr; the exit code 2 (as argparse)."""
    print(f"smampc {command}: {_one_line(exc)}", file=sys.stderr)
    return 2


def _one_line(exc: BaseException) -> str:
    """An exception as one line (its message's lines joined)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text


def check_out_path(name: str, value: str | os.PathLike[str]) -> Path:
    """An output directory that can be used: not empty, not a file; created.

    Parameters
    ----------
    name : str
        The option's name for the message (``"--out"``).
    value : path
        The directory.

    Raises
    ------
    ValueError
        Empty, an existing non-directory, or not creatable (the OS's reason in the message).
    """
    raw = os.fspath(value)
    if not str(raw).strip():
        raise ValueError(f"{name}={raw!r} is empty: name the output directory explicitly")
    path = Path(raw)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{name}={raw!r} is an existing file, not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{name}={raw!r} cannot be created: {exc.strerror or exc}") from exc
    if not os.access(path, os.W_OK | os.X_OK):
        raise ValueError(f"{name}={raw!r} is not writable")
    return path


def _cmd_plant(args: argparse.Namespace) -> int:
    from smampc._validation import check_int

    try:
        seed = check_int("seed", args.seed, 0)
        check_out_path("--out", args.out)
    except (TypeError, ValueError) as exc:
        return _invalid("plant", exc)
    from smampc.plant_demo import plant_demo

    t0 = time.perf_counter()
    ok = plant_demo(Path(args.out), seed=seed)
    print(f"total wall time {time.perf_counter() - t0:.1f} s")
    return 0 if ok else 1


def _cmd_codegen(args: argparse.Namespace) -> int:
    from smampc.codegen import codegen_main

    return int(codegen_main(args.out, constrained=args.constrained, precision=args.precision,
                            config=getattr(args, "config", None)))


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from smampc.experiments import reproduce_main

    try:
        check_out_path("--out", args.out)
    except ValueError as exc:
        return _invalid("reproduce", exc)

    formats = tuple(f.strip() for f in args.formats.split(",") if f.strip())
    return int(reproduce_main(Path(args.out), quick=args.quick, seed=args.seed,
                              formats=formats))


def _cmd_bound(args: argparse.Namespace) -> int:
    from smampc._bound_study import bound_study_main

    return int(bound_study_main(Path(args.out), seed=args.seed, quick=args.quick,
                                block=args.block, max_iter=args.max_iter,
                                fallback=not args.no_fallback))


def _cmd_robustness(args: argparse.Namespace) -> int:
    from smampc.robustness import robustness_main

    try:  # the outputs are checked before the study runs, not after it
        check_out_path("--out", args.out)
    except ValueError as exc:
        return _invalid("robustness", exc)
    timeout = {} if args.connect_timeout is None else {"connect_timeout": args.connect_timeout}
    return int(
        robustness_main(
            n=args.n,
            out=Path(args.out),
            scheduler=args.scheduler,
            workers=args.workers,
            seed=args.seed,
            full=args.full,
            **timeout,
        )
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``smampc`` command (every ``--help`` shows the defaults)."""
    fmt = argparse.ArgumentDefaultsHelpFormatter
    parser = _Parser(
        prog="smampc",
        description="Adaptive predictive control of SMA wire actuators.",
        formatter_class=fmt,
    )
    parser.add_argument("--version", action="version", version=f"smampc {version()}",
                        help="print the installed version and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=_Parser)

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
    p.add_argument("--formats", default="png", metavar="LIST",
                   help="figure formats, comma-separated, from png, svg, pdf")
    p.set_defaults(func=_cmd_reproduce)

    p = add("bound", "multi-start study of the best open-loop current for each experiment")
    p.add_argument("--out", default="results/bound", help="output directory")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (>= 0)")
    p.add_argument("--quick", action="store_true", help="the suite's shorter runs")
    p.add_argument("--block", type=int, default=None,
                   help="samples per current block for every experiment (1 = a free "
                        "current every Ts); None: the study's per-experiment blocks")
    p.add_argument("--max-iter", type=int, default=None,
                   help="IPOPT iterations per start; None: the study's (300)")
    p.add_argument("--no-fallback", action="store_true",
                   help="report the optimiser's own answer from every start, even where "
                        "its warm start re-simulates better")
    p.set_defaults(func=_cmd_bound)

    p = add("codegen", "generate the adaptive controller's step as a malloc-free C library")
    p.add_argument("--out", required=True, default=argparse.SUPPRESS,
                   help="output directory for the C sources (required)")
    p.add_argument("--constrained", action="store_true",
                   help="generate the current-limited (QP) variant")
    p.add_argument("--precision", choices=("double", "float"), default="double",
                   help="C floating type of the generated code")
    p.add_argument("--config", default=argparse.SUPPRESS, metavar="FILE",
                   help="design file (TOML, smampc.design): generate exactly that controller")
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
    p.add_argument("--full", action="store_true",
                   help="full-size long runs (10 minutes of mixed duty per run instead of "
                        "2 minutes)")
    p.set_defaults(func=_cmd_robustness)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``smampc`` command.

    Returns
    -------
    int
        The exit code: 0 on success, 1 when a command's checks fail, 2 on any error —
        invalid arguments, unusable output paths, a missing optional extra, or an exception
        the command raised — reported in one line on stderr without a traceback
        (``SMAMPC_DEBUG=1`` in the environment re-raises it, for a developer), 130 when
        interrupted (Ctrl-C).
    """
    args = build_parser().parse_args(argv)
    try:
        result: int = args.func(args)
    except KeyboardInterrupt:
        print(f"smampc {args.command}: interrupted", file=sys.stderr)
        return 130
    except MissingExtraError as exc:
        print(f"smampc {args.command}: {_one_line(exc)}", file=sys.stderr)
        return 2
    except Exception as exc:  # the CLI's contract: one line, exit 2, never a traceback
        if os.environ.get("SMAMPC_DEBUG"):
            raise
        print(f"smampc {args.command}: error: {type(exc).__name__}: {_one_line(exc)}",
              file=sys.stderr)
        return 2
    return result


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
