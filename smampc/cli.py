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
run
    A controller on a rig (simulated wire or serial link) in real time: logs, figures and
    ``timing.json``.
identify
    A CARIMA model from a rig (PRBS experiment in real time) or from a rig's CSV log.
hil
    Hardware in the loop: the generated controller in the rig firmware (QEMU Cortex-M4F or
    the host build) against the simulated wire over the serial protocol, vs Python.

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
from typing import Any, NoReturn

from smampc._lib.extras import MissingExtraError
from smampc.exceptions import SettingsError

__all__ = ["build_parser", "check_out_path", "main", "version"]


def version() -> str:
    """The installed smampc's version.

    Returns
    -------
    str
        ``smampc.__version__``, from the package metadata.
    """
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
    """An output directory that can be used: not empty, not a file, creatable (not created).

    Parameters
    ----------
    name : str
        The option's name for the message (``"--out"``).
    value : path
        The directory.

    Returns
    -------
    Path
        ``value`` as a path.

    Raises
    ------
    SettingsError
        Empty, an existing non-directory, or not creatable (under a file or not writable).
    """
    raw = os.fspath(value)
    if not str(raw).strip():
        raise SettingsError(f"{name}={raw!r} is empty: name the output directory explicitly")
    path = Path(raw)
    if path.exists() and not path.is_dir():
        raise SettingsError(f"{name}={raw!r} is an existing file, not a directory")
    # nothing is created here (an invalid argument checked later must leave no trace): the
    # nearest existing ancestor must be a writable directory, so the command can create it
    probe = path.absolute()
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise SettingsError(f"{name}={raw!r} cannot be created: {str(probe)!r} is a file")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise SettingsError(f"{name}={raw!r} is not writable")
    return path


def _cmd_plant(args: argparse.Namespace) -> int:
    from smampc._lib.validation import check_int

    try:
        seed = check_int("seed", args.seed, 0)
        check_out_path("--out", args.out)
    except (TypeError, ValueError) as exc:
        return _invalid("plant", exc)
    from smampc.plant.demo import plant_demo

    t0 = time.perf_counter()
    ok = plant_demo(Path(args.out), seed=seed)
    print(f"total wall time {time.perf_counter() - t0:.1f} s")
    return 0 if ok else 1


def _cmd_codegen(args: argparse.Namespace) -> int:
    if getattr(args, "controller", "adaptive") == "pmpc":
        from smampc.codegen.pmpc_c import pmpc_codegen_main

        if args.constrained or getattr(args, "config", None) is not None:
            print("smampc codegen: --constrained and --config are options of the adaptive "
                  "controller, not of --controller pmpc", file=sys.stderr)
            return 2

        return int(pmpc_codegen_main(args.out, precision=args.precision,
                                     horizon=getattr(args, "horizon", None),
                                     embedded=args.embedded,
                                     theta=args.theta, hold_current=args.hold_current))
    from smampc.codegen import codegen_main

    return int(codegen_main(args.out, constrained=args.constrained, precision=args.precision,
                            config=getattr(args, "config", None), memory=args.memory))


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from smampc.experiments import reproduce_main

    try:
        check_out_path("--out", args.out)
    except ValueError as exc:
        return _invalid("reproduce", exc)

    formats = tuple(f.strip() for f in args.formats.split(",") if f.strip())
    return int(reproduce_main(Path(args.out), quick=args.quick, seed=args.seed,
                              formats=formats, config=args.config, workers=args.workers))


def _cmd_bound(args: argparse.Namespace) -> int:
    from smampc.experiments.bound_study import bound_study_main

    return int(bound_study_main(Path(args.out), seed=args.seed, quick=args.quick,
                                block=args.block, max_iter=args.max_iter,
                                fallback=not args.no_fallback))


def _cmd_robustness(args: argparse.Namespace) -> int:
    from smampc.experiments.robustness import robustness_main

    try:  # the outputs are checked before the study runs, not after it
        check_out_path("--out", args.out)
    except ValueError as exc:
        return _invalid("robustness", exc)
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
            full=args.full,
            config=args.config,
            **timeout,
        )
    )


def _cmd_run(args: argparse.Namespace) -> int:
    from smampc.rig import run_main

    return run_main(rig=args.rig, controller=args.controller, reference=args.reference,
                    duration=args.duration, out=Path(args.out), model_file=args.model,
                    ts=args.ts, seed=args.seed, lockstep=args.lockstep,
                    hold_current=args.hold_current, figures=not args.no_figures,
                    realtime_priority=args.realtime_priority,
                    spin=None if args.spin_ms is None else 1e-3 * args.spin_ms)


def _cmd_identify(args: argparse.Namespace) -> int:
    from smampc.rig import identify_log_main, identify_rig_main

    if (args.log is None) == (args.rig is None):
        return _invalid("identify", ValueError("give exactly one of --log FILE.csv and --rig"))
    if args.log is not None:
        return identify_log_main(Path(args.log), Path(args.out), na=args.na, nb=args.nb,
                                 delay=args.delay)
    return identify_rig_main(args.rig, Path(args.out), bias=args.bias, amplitude=args.amplitude,
                             n_samples=args.samples, clock=args.clock, ts=args.ts,
                             seed=args.seed, lockstep=args.lockstep, na=args.na, nb=args.nb,
                             delay=args.delay)


def _cmd_hil(args: argparse.Namespace) -> int:
    from smampc.rig import hil_main

    return hil_main(duration=args.duration, out=Path(args.out), precision=args.precision,
                    target=args.target, reference=args.reference, seed=args.seed)


def _add_rig_commands(add: Any) -> None:
    """The ``run`` and ``identify`` subcommands (smampc.rig)."""
    from smampc.rig import CONTROLLER_CHOICES, REFERENCE_CHOICES

    p = add("run", "a controller on a rig in real time: log (CSV, .mat), figures, timing.json")
    p.add_argument("--rig", default="sim", help="'sim' (the simulated wire in wall-clock time) "
                   "or 'serial:PORT' (a microcontroller running the rig firmware)")
    p.add_argument("--controller", default="gpc", choices=CONTROLLER_CHOICES,
                   help="gpc-c: the adaptive GPC as generated C through ctypes")
    p.add_argument("--reference", default="sine80",
                   help=f"one of {', '.join(REFERENCE_CHOICES)} or a CSV file 't_s, r_mm'")
    p.add_argument("--duration", type=float, default=None,
                   help="s; None: the experiment's (or the CSV's last time)")
    p.add_argument("--out", default="results/run", help="output directory")
    p.add_argument("--model", default=None, help="model file from 'smampc identify'; 'start': "
                   "the adaptive GPC's default start-up model at --ts (sim only, no "
                   "identification); None (sim only): identify the simulated wire first")
    p.add_argument("--ts", type=float, default=None,
                   help="sample time on the sim rig (identification or --model start), s; "
                        "None: 0.1")
    p.add_argument("--hold-current", type=float, default=None,
                   help="A, the controllers' starting command; None: the model file's")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (sim rig)")
    p.add_argument("--lockstep", action="store_true",
                   help="sim rig in simulated time (deterministic, not real time)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNGs")
    p.add_argument("--realtime-priority", type=int, default=None, metavar="1-99",
                   help="run the loop under SCHED_FIFO at this priority (Linux; root or "
                        "CAP_SYS_NICE); None: normal scheduling")
    p.add_argument("--spin-ms", type=float, default=None, metavar="MS",
                   help="ms of polling before each deadline after the sleep (0-2); None: "
                        "0.5 (at most 5 %% of Ts) under SCHED_FIFO, 0 otherwise")
    p.set_defaults(func=_cmd_run)

    p = add("identify", "a CARIMA model from a rig (PRBS in real time) or a rig's CSV log")
    p.add_argument("--log", default=None, help="CSV log (time_s, current_A, measured_mm)")
    p.add_argument("--rig", default=None, help="'sim' or 'serial:PORT': run the PRBS on it")
    p.add_argument("--out", default="results/identify", help="output directory (model.json)")
    p.add_argument("--bias", type=float, default=None, help="PRBS mean current, A (serial: "
                   "required; sim: the current settling the wire at 1.1 mm)")
    p.add_argument("--amplitude", type=float, default=None, help="PRBS half-swing, A")
    p.add_argument("--samples", type=int, default=1200, help="record length, samples")
    p.add_argument("--clock", type=int, default=20, help="PRBS bit length, samples")
    p.add_argument("--ts", type=float, default=0.1, help="sample time, s")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (sim rig)")
    p.add_argument("--lockstep", action="store_true", help="sim rig in simulated time")
    p.add_argument("--na", type=int, default=5, help="CARIMA order of A")
    p.add_argument("--nb", type=int, default=4, help="CARIMA order of B (coefficients)")
    p.add_argument("--delay", type=int, default=3, help="dead time d, samples")
    p.set_defaults(func=_cmd_identify)

    p = add("hil", "the generated controller in the rig firmware against the simulated wire")
    p.add_argument("--duration", type=float, default=160.0, help="s")
    p.add_argument("--out", default="results/hil", help="output directory")
    p.add_argument("--precision", choices=("double", "float"), default="double",
                   help="C floating type of the firmware's controller")
    p.add_argument("--target", choices=("qemu", "host"), default="qemu",
                   help="qemu: Cortex-M4F on qemu-system-arm mps2-an386; host: this computer")
    p.add_argument("--reference", default="sine80",
                   help=f"one of {', '.join(REFERENCE_CHOICES)} or a CSV file 't_s, r_mm'")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed")
    p.set_defaults(func=_cmd_hil)


def _add_codegen(add: Any) -> None:
    """The ``codegen`` subcommand's arguments (``add(name, help)`` makes a subparser)."""
    p = add("codegen", "generate the adaptive controller's step (or, with --controller pmpc, "
                       "the physics-model MPC) as a malloc-free C library")
    p.description = (
        "Generate the adaptive controller's step as a malloc-free C library. OUT/lib/ is the "
        "library (add the folder to any IDE: every .c file in it compiles; smampc.c selects "
        "the core, -DSMAMPC_NO_FAST_CORE for CasADi's); OUT/examples/ holds replay, firmware "
        "(host-simulated loop), stm32 (STM32Cube HAL timer/ADC/PWM loop), fuzz and bench, "
        "each with its own main; OUT/Makefile and OUT/CMakeLists.txt build libsmampc.a, "
        "libsmampc.so and the host examples. With --controller pmpc: the physics-model MPC as "
        "one malloc-free C unit (pmpc.c, pmpc.h, pmpc_core.c, a replay example).")
    p.add_argument("--out", required=True, default=argparse.SUPPRESS,
                   help="output directory for the C sources (required)")
    p.add_argument("--controller", choices=("adaptive", "pmpc"), default="adaptive",
                   help="adaptive: the adaptive GPC (default); pmpc: the physics-model MPC "
                        "(estimator, Gauss-Newton/QP loop and conditioning; double is "
                        "bit-identical to PhysicsMpc.step)")
    p.add_argument("--horizon", type=int, default=argparse.SUPPRESS,
                   help="pmpc: prediction horizon N (default 50, or 40 with --embedded)")
    p.add_argument("--embedded", action="store_true",
                   help="pmpc: the Cortex-M4F tuning (smampc.codegen.pmpc_c."
                        "EMBEDDED_SETTINGS: N = 40, 2 RK4 steps per sample, one "
                        "Gauss-Newton start and iteration, one damping, 4 QP iterations, "
                        "eight 0 A / I_max candidates)")
    p.add_argument("--theta", type=float, nargs=3, default=(1.0, 0.0, 25.0),
                   metavar=("H_SCALE", "SHIFT", "T_AMB"),
                   help="pmpc: lot parameters of the predictor (a grey-box fit's)")
    p.add_argument("--hold-current", type=float, default=0.0, metavar="A",
                   help="pmpc: the current the wire is held at when the controller starts")
    p.add_argument("--constrained", action="store_true",
                   help="generate the current-limited (QP) variant")
    p.add_argument("--precision", choices=("double", "float"), default="double",
                   help="C floating type of the generated code")
    p.add_argument("--config", default=argparse.SUPPRESS, metavar="FILE",
                   help="design file (TOML, smampc.design): generate exactly that controller")
    p.add_argument("--memory", action="store_true",
                   help="also write OUT/memory.md and memory.json: flash, RAM and stack "
                        "(-fstack-usage) on a Cortex-M4F and, with qemu-system-arm, "
                        "instructions per step under emulation (needs arm-none-eabi-gcc)")
    p.set_defaults(func=_cmd_codegen)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``smampc`` command (every ``--help`` shows the defaults).

    Returns
    -------
    argparse.ArgumentParser
        With one subcommand per command of the module docstring.
    """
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
    p.add_argument("--config", default=None, metavar="FILE",
                   help="design file (TOML, smampc.design): the rig's Ts and current limit, "
                        "the model orders and the adaptive GPC's tuning of that design")
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                   help="processes for the runs and the bounds (1: in this process; the "
                        "numbers do not depend on it); default min(2, CPUs)")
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

    _add_codegen(add)

    p = add("robustness", "Monte Carlo study over perturbed wires, in parallel with Dask")
    p.add_argument("--n", type=int, default=100, help="number of perturbed wires")
    p.add_argument("--out", default="results/robustness", help="output directory")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help='address of an existing Dask scheduler (tcp://host:8786), or '
                        '"synchronous" to run in this process without Dask; '
                        'None: a local Dask cluster of --workers processes')
    p.add_argument("--connect-timeout", type=float, default=None, metavar="SECONDS",
                   help="seconds to wait for --scheduler; None: "
                        "smampc.experiments.robustness.CONNECT_TIMEOUT (10 s)")
    p.add_argument("--workers", type=int, default=2,
                   help="worker processes of the local cluster (without --scheduler)")
    p.add_argument("--seed", type=int, default=0,
                   help="master seed of the wire perturbations, faults and sensor noise")
    p.add_argument("--full", action="store_true",
                   help="full-size long runs (10 minutes of mixed duty per run instead of "
                        "2 minutes)")
    p.add_argument("--controllers", default=None, metavar="LIST",
                   help="comma-separated subset of gpc,cgpc,pid,pmpc; None: gpc,cgpc,pid")
    p.add_argument("--config", default=None, metavar="FILE",
                   help="design file (TOML, smampc.design): every wire's Ts and current "
                        "limit, the model orders and the adaptive GPC's tuning of that design")
    p.set_defaults(func=_cmd_robustness)
    _add_rig_commands(add)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``smampc`` command.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit code: 0 on success, 1 when a command's checks fail, 2 on any error —
        invalid arguments, unusable output paths, a missing optional extra, or an exception
        the command raised — reported in one line on stderr without a traceback
        (``SMAMPC_DEBUG=1`` in the environment re-raises it, for a developer), 130 when
        interrupted (Ctrl-C).
    """
    if "numpy" not in sys.modules:  # a fresh process: the smampc command itself
        # one BLAS thread: the toolbox's matrices are small (a BLAS thread pool only spins,
        # and starves the worker processes of reproduce and robustness of their cores)
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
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
