"""``smampc run`` and ``smampc identify``: controllers on a rig in real time, models from rigs
and logs."""

from __future__ import annotations

import csv
import dataclasses
import math
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.validation import check_range
from smampc.model import Carima
from smampc.rig._base import MonotonicClock, Rig, RigError
from smampc.rig._loop import RigRun, run_realtime
from smampc.rig._output import load_model_file, write_model_file, write_run
from smampc.rig._simulated import SimulatedRig
from smampc.sim import Reference

__all__ = [
    "CONTROLLER_CHOICES",
    "REFERENCE_CHOICES",
    "FileReference",
    "OpenLoop",
    "build_controller",
    "identify_log_main",
    "identify_rig_main",
    "load_reference",
    "open_rig",
    "run_main",
]

FloatArray = NDArray[np.float64]

#: ``--controller`` values: adaptive GPC (closed form), constrained GPC (OSQP), PI(D), and the
#: adaptive GPC as generated C loaded through ctypes (needs a C compiler).
CONTROLLER_CHOICES = ("gpc", "cgpc", "pid", "gpc-c")
#: ``--reference`` names (the paper's experiments); anything else is read as a CSV file.
REFERENCE_CHOICES = ("pulse", "step", "sine20", "sine80")


@dataclass(frozen=True)
class FileReference(Reference):
    """A reference read from a CSV file: ``r(t)`` linearly interpolated, held at both ends.

    Attributes
    ----------
    times : tuple of float
        s, strictly increasing.
    values : tuple of float
        mm.
    """

    times: tuple[float, ...]
    values: tuple[float, ...]

    def __call__(self, t: ArrayLike) -> FloatArray:
        return np.interp(np.asarray(t, dtype=float), self.times, self.values).astype(float)

    def to_dict(self) -> dict[str, Any]:
        """The reference's description for a run's metadata.

        Returns
        -------
        dict
            ``type``, the number of points ``n`` and the last time ``t_end`` (s).
        """
        return {"type": "FileReference", "n": len(self.times),
                "t_end": self.times[-1] if self.times else 0.0}


def load_reference(name: str) -> tuple[Reference, float]:
    """A named experiment's reference and duration, or a CSV file's (``t_s, r_mm`` columns).

    The CSV may have a header; the first two numeric columns are time (s, increasing) and
    reference (mm).

    Parameters
    ----------
    name : str
        One of :data:`REFERENCE_CHOICES`, or the path of a CSV file.

    Returns
    -------
    reference : Reference
        ``r(t)`` in mm (a :class:`FileReference` for a file: interpolated, held at the ends).
    duration : float
        The experiment's duration, or the file's last time, s.

    Raises
    ------
    ValueError
        If ``name`` is neither a known experiment nor a readable CSV of at least two rows
        with finite, increasing times.
    """
    if name in REFERENCE_CHOICES:
        from smampc.experiments import EXPERIMENTS

        spec = EXPERIMENTS[name]
        return spec.reference, spec.duration
    path = Path(name)
    if not path.is_file():
        raise ValueError(f"reference={name!r} is neither one of {REFERENCE_CHOICES} nor a "
                         "CSV file")
    rows = []
    with path.open() as fh:
        for row in csv.reader(fh):
            try:
                rows.append([float(v) for v in row[:2]])
            except (ValueError, IndexError):
                continue  # header or blank line
    arr = np.array(rows, dtype=float)
    if arr.ndim != 2 or arr.shape[0] < 2 or arr.shape[1] != 2:
        raise ValueError(f"reference file {path}: needs at least two rows of 't_s, r_mm'")
    if not np.all(np.isfinite(arr)) or np.any(np.diff(arr[:, 0]) <= 0):
        raise ValueError(f"reference file {path}: times must be finite and increasing")
    ref = FileReference(tuple(arr[:, 0].tolist()), tuple(arr[:, 1].tolist()))
    return ref, float(arr[-1, 0])


class OpenLoop:
    """Plays a fixed current sequence (A), ignoring the measurement (identification runs).

    Parameters
    ----------
    current : array_like, shape (n,)
        A, one value a sample; the last is held after the end.
    """

    horizon = 0

    def __init__(self, current: ArrayLike) -> None:
        self.current = np.asarray(current, dtype=float)
        self.k = 0

    def reset(self) -> None:
        """Back to the first sample."""
        self.k = 0

    def step(self, y: float, w_future: FloatArray) -> float:
        """The next current of the sequence.

        Parameters
        ----------
        y : float
            Measurement, mm (ignored).
        w_future : ndarray
            Reference preview, mm (ignored).

        Returns
        -------
        float
            A.
        """
        u = float(self.current[min(self.k, self.current.size - 1)])
        self.k += 1
        return u


def build_controller(name: str, model: Carima, hold_current: float, i_max: float,
                     *, build_dir: Path | None = None) -> Any:
    """A controller for ``run``: ``"gpc"``, ``"cgpc"``, ``"pid"`` or ``"gpc-c"``.

    All start bumplessly at ``hold_current`` (:class:`smampc.experiments.StartFromHold`);
    ``"gpc-c"`` is the same adaptive GPC generated as C (``build_step_function`` with this
    model), compiled with the host's C compiler into ``build_dir`` and started from the
    Python controller's reset state (``set_x``), so both begin identically.

    Parameters
    ----------
    name : str
        One of :data:`CONTROLLER_CHOICES`.
    model : Carima
        The start model (its ``na``, ``nb``, ``delay`` and ``dt`` set the controller's).
    hold_current : float
        A; the current the controller starts from.
    i_max : float
        A; the command limit (``u_max``).
    build_dir : Path, optional
        Where ``"gpc-c"`` generates and builds the C (default: a new temporary directory).

    Returns
    -------
    controller
        ``reset()``/``step(y, w)``/``horizon`` (a :class:`~smampc.experiments.StartFromHold`
        or, for ``"gpc-c"``, the compiled controller started in the same state).

    Raises
    ------
    ValueError
        If ``name`` is not one of :data:`CONTROLLER_CHOICES`.
    """
    from smampc.adaptive.controller import AdaptiveGpc, AdaptiveGpcSettings
    from smampc.experiments import StartFromHold
    from smampc.pid import design_pid

    if name not in CONTROLLER_CHOICES:
        raise ValueError(f"controller={name!r} is not one of {CONTROLLER_CHOICES}")
    gs = AdaptiveGpcSettings(na=model.na, nb=model.nb, delay=model.delay, dt=model.dt,
                             u_min=0.0, u_max=i_max)
    if name == "pid":
        pid = design_pid(model, method="ms", ms_target=1.5).pid(u_min=0.0, u_max=i_max)
        return StartFromHold(pid, hold_current, name=name)
    if name == "cgpc":
        gs = dataclasses.replace(gs, law="qp")
    py = StartFromHold(AdaptiveGpc(model, gs), hold_current, name=name)
    if name != "gpc-c":
        return py
    return compiled_like(py, gs, model, build_dir)


class _CompiledStart:
    """A CompiledController that resets to a fixed state (the Python controller's reset)."""

    def __init__(self, ctl: Any, x0: FloatArray) -> None:
        self.ctl = ctl
        self.x0 = x0
        self.horizon = ctl.horizon
        self.reset()

    def reset(self) -> None:
        self.ctl.reset()
        self.ctl.set_x(self.x0)

    def step(self, y: float, w_future: FloatArray) -> float:
        return float(self.ctl.step(y, w_future))

    @property
    def info(self) -> dict[str, float]:
        return dict(self.ctl.info)


def compiled_like(py: Any, settings: Any, model: Carima, build_dir: Path | None,
                  *, precision: str = "double") -> Any:
    """The generated C of ``py`` (a StartFromHold AdaptiveGpc), built and loaded (ctypes).

    Parameters
    ----------
    py : StartFromHold
        The Python controller (an :class:`~smampc.adaptive.AdaptiveGpc` inside); reset here.
    settings : AdaptiveGpcSettings
        Its settings (the step Function is built from them and ``model``).
    model : Carima
        Its start model.
    build_dir : Path or None
        Where the C is generated (``gen/``) and built (``build/``); None: a new temporary
        directory.
    precision : {"double", "float"}
        The C floating type.

    Returns
    -------
    controller
        ``reset()``/``step(y, w)``/``horizon``/``info``: the compiled controller, reset to
        the Python controller's reset state.

    Raises
    ------
    CompileError
        If the build fails.
    """
    from smampc.adaptive.controller import build_step_function
    from smampc.codegen import CompiledController, build_host, generate

    root = Path(tempfile.mkdtemp(prefix="smampc_rig_")) if build_dir is None else build_dir
    step, man = build_step_function(settings, model)
    g = generate(step, man, root / "gen", precision=precision)
    b = build_host(g.out_dir, root / "build", replay=False)
    ctl = CompiledController(b.shared_library, g.manifest)
    py.reset()
    return _CompiledStart(ctl, np.asarray(py.inner.x, dtype=float).copy())


def open_rig(spec: str, *, params: Any = None, seed: int = 0, lockstep: bool = False,
             initial_current: float = 0.0, timeout: float = 0.5) -> Rig:
    """``"sim"`` → :class:`SimulatedRig`; ``"serial:PORT"`` → :class:`SerialRig` (pyserial).

    Parameters
    ----------
    spec : str
        ``"sim"`` or ``"serial:PORT"`` (e.g. ``serial:/dev/ttyACM0``).
    params : SmaParameters, optional
        The simulated wire's parameters.
    seed : int
        The simulated wire's seed.
    lockstep : bool
        The simulated wire on a :class:`VirtualClock`.
    initial_current : float
        A; the simulated drive holds it from ``start()`` until the first ``write``.
    timeout : float
        s; the serial link's reply timeout.

    Returns
    -------
    Rig
        The rig, not started.

    Raises
    ------
    ValueError
        If ``spec`` is neither form.
    RigError
        If the serial port cannot be opened.
    """
    if spec == "sim":
        return SimulatedRig(params, seed=seed, lockstep=lockstep,
                            initial_current=initial_current)
    if spec.startswith("serial:") and len(spec) > len("serial:"):
        from smampc.rig._serial import SerialRig

        return SerialRig(spec[len("serial:"):], timeout=timeout)
    raise ValueError(f"rig={spec!r} must be 'sim' or 'serial:PORT' (e.g. serial:/dev/ttyACM0)")


def _progress(stat: dict[str, float]) -> None:
    sys.stderr.write(
        f"\r t {stat['elapsed']:7.1f} s  sample {int(stat['k']) + 1}/{int(stat['n'])}  "
        f"RMSE {stat['rmse']:.3f} mm  period {1e3 * stat['period']:7.2f} ms  "
        f"compute {1e3 * stat['compute']:6.2f} ms  overruns {int(stat['overruns'])}   ")
    sys.stderr.flush()


def _summary_line(run: RigRun) -> str:
    s = run.stats
    return (f"{s['n_samples']} samples{' (interrupted)' if run.interrupted else ''}: "
            f"RMSE {s['rmse_mm']:.4f} mm; period p50 {1e3 * s['period_s']['p50']:.3f} ms, "
            f"jitter p99 {1e3 * s['jitter_s']['p99_abs']:.3f} ms; compute p99 "
            f"{1e3 * s['compute_s']['p99']:.3f} ms; overruns {s['overruns']['count']} "
            f"(longest {1e3 * s['overruns']['longest_s']:.2f} ms"
            f"{', LATCHED' if s['overruns']['latched'] else ''}); loop CPU "
            f"{100 * s['cpu']['loop_fraction']:.1f} % of a core; {s['scheduling']}")


class _Exit(Exception):
    """Leave a command with ``code`` after writing ``message`` to stderr."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


@dataclass(frozen=True)
class _RunModel:
    """The model a run's controller starts from, its hold current and limit (A), and the
    simulated wire's parameters (None for a serial rig)."""

    model: Carima
    hold: float
    i_max: float
    params: Any


def _check_run_arguments(*, rig: str, controller: str, reference: str,
                         duration: float | None, model_file: str | Path | None
                         ) -> tuple[Reference, float]:
    """Stage 1 of ``smampc run``: the reference and the run's duration (s); every argument
    checked before anything is written.

    Raises
    ------
    ValueError
        An unknown reference or controller, a duration that is not > 0, or a serial rig
        without a model file (or with ``--model start``).
    """
    ref, ref_duration = load_reference(reference)
    dur = ref_duration if duration is None else float(duration)
    if not (math.isfinite(dur) and dur > 0):
        raise ValueError(f"duration={duration!r} must be > 0 s")
    if controller not in CONTROLLER_CHOICES:
        raise ValueError(f"controller={controller!r} is not one of {CONTROLLER_CHOICES}")
    if rig != "sim" and model_file is None:
        raise ValueError("a serial rig needs --model FILE (write one with 'smampc identify "
                         "--rig ...' or 'smampc identify --log ...')")
    if rig != "sim" and str(model_file) == "start":
        raise ValueError("--model start is for the simulated rig only")
    return ref, dur


def _start_model(ts: float | None) -> _RunModel:
    """``--model start``: no identification, the adaptive controller's default start-up model
    at Ts (s), from 0 A."""
    from smampc.adaptive.controller import AdaptiveGpcSettings, default_start_model
    from smampc.plant import SmaParameters

    p = SmaParameters() if ts is None else SmaParameters(dt=ts)
    model = default_start_model(AdaptiveGpcSettings(dt=p.dt, u_max=p.i_max))
    return _RunModel(model, 0.0, p.i_max, p)


def _file_model(model_file: str | Path, rig: str) -> _RunModel:
    """``--model FILE``: the model, hold current and limit a model file holds (the simulated
    wire, if that is the rig, at the model's Ts)."""
    try:
        mf = load_model_file(Path(model_file))
    except (OSError, ValueError, KeyError) as exc:
        raise _Exit(2, f"smampc run: --model {model_file}: {exc}") from exc
    params = None
    if rig == "sim":
        from smampc.plant import SmaParameters

        params = SmaParameters(dt=mf["model"].dt)
    return _RunModel(mf["model"], mf["hold_current"], mf["i_max"], params)


def _identified_model(out: Path, *, ts: float | None, seed: int, quiet: bool) -> _RunModel:
    """No model given, the simulated wire: the identification experiment first
    (:func:`smampc.experiments.suite.identify_rig`), its model written to ``model.json``."""
    from smampc.experiments import IdentificationSettings, identify_rig
    from smampc.plant import SmaParameters

    p = SmaParameters() if ts is None else SmaParameters(dt=ts)
    scale = max(1, round(0.1 / p.dt))
    ident = IdentificationSettings(n_samples=1200 * scale, clock=20 * scale)
    if not quiet:
        print(f"identifying the simulated wire (Ts = {p.dt:g} s) ...", file=sys.stderr)
    try:
        ir = identify_rig(p, seed=seed, settings=ident)
    except ValueError as exc:  # IdentificationError included
        raise _Exit(1, f"smampc run: identification of the simulated wire failed: {exc} (use "
                       "--model FILE, or --model start for the default start-up model)"
                    ) from exc
    write_model_file(out / "model.json", ir.model, hold_current=ir.hold_current, i_max=p.i_max,
                     source=f"identify_rig on the simulated wire (seed {seed})",
                     fit={"one_step_percent": ir.fit.fit,
                          "free_run_percent": ir.fit.fit_simulation})
    return _RunModel(ir.model, ir.hold_current, p.i_max, ir.initial_params)


def _run_model(out: Path, *, rig: str, model_file: str | Path | None, ts: float | None,
               seed: int, quiet: bool) -> _RunModel:
    """Stage 2 of ``smampc run``: the start model from ``--model start``, a model file, or
    (no ``--model``) the identification of the simulated wire."""
    if model_file is not None and str(model_file) == "start":
        return _start_model(ts)
    if model_file is not None:
        return _file_model(model_file, rig)
    return _identified_model(out, ts=ts, seed=seed, quiet=quiet)


def _report_run(run: RigRun, out: Path, *, figures: bool) -> None:
    """Stage 4 of ``smampc run``: the metrics, the log and figures in ``out``, the summary."""
    from smampc.metrics import compute_metrics

    try:
        metrics = compute_metrics(run.result)
    except (ValueError, ZeroDivisionError):
        metrics = {}
    write_run(run, out, metrics=metrics, figures=figures)
    print(_summary_line(run))
    print(f"wrote {out}/log.csv, log.mat, timing.json, events.json"
          f"{', tracking.png, timing.png' if figures else ''}")


def run_main(*, rig: str, controller: str, reference: str, duration: float | None,
             out: Path, model_file: str | Path | None = None, ts: float | None = None,
             seed: int = 0, lockstep: bool = False, hold_current: float | None = None,
             figures: bool = True, quiet: bool = False,
             realtime_priority: int | None = None, spin: float | None = None) -> int:
    """``smampc run``: a controller on a rig in real time, logged to ``out``.

    The stages: check the arguments, get the start model (``--model start``, a model file,
    or the identification of the simulated wire), build the controller and open the rig,
    run :func:`~smampc.rig.run_realtime`, write the log, figures and ``timing.json``.

    Parameters
    ----------
    rig : str
        ``"sim"`` (the simulated wire in wall-clock time) or ``"serial:PORT"``.
    controller : str
        One of :data:`CONTROLLER_CHOICES`.
    reference : str
        One of :data:`REFERENCE_CHOICES` or a CSV file ``t_s, r_mm``.
    duration : float or None
        s; None: the experiment's (or the CSV's last time).
    out : Path
        Output directory (created).
    model_file : str or Path, optional
        A model file (``smampc identify``), or ``"start"`` (simulated rig only): the
        adaptive controller's default start-up model. Required for a serial rig; without
        it the simulated wire is identified first.
    ts : float, optional
        Sample time of the simulated wire, s (with ``--model start`` or identification).
    seed : int
        Seed of the simulated wire (and its identification).
    lockstep : bool
        Simulated rig on a virtual clock (deterministic, not wall-clock).
    hold_current : float, optional
        A; the bumpless start current (default: the model's hold current).
    figures : bool
        Write ``tracking.png`` and ``timing.png``.
    quiet : bool
        No progress line or messages on stderr (errors still are).
    realtime_priority : int, optional
        ``SCHED_FIFO`` priority of the loop (see :func:`~smampc.rig.run_realtime`).
    spin : float, optional
        s; the bounded spin before each deadline (see :func:`~smampc.rig.run_realtime`;
        None: its default).

    Returns
    -------
    int
        Exit code: 0 done, 1 stopped by an overrun latch (or the simulated wire's
        identification failed), 2 bad arguments or an unusable rig.
    """
    try:
        ref, dur = _check_run_arguments(rig=rig, controller=controller, reference=reference,
                                        duration=duration, model_file=model_file)
        if spin is not None:
            check_range("spin", spin, 0.0, 0.002)
    except ValueError as exc:
        print(f"smampc run: {exc}", file=sys.stderr)
        return 2
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        start = _run_model(out, rig=rig, model_file=model_file, ts=ts, seed=seed, quiet=quiet)
        return _run_on_rig(start, out, rig=rig, controller=controller, ref=ref, dur=dur,
                           seed=seed, lockstep=lockstep, hold_current=hold_current,
                           figures=figures, quiet=quiet, realtime_priority=realtime_priority,
                           spin=spin)
    except _Exit as stop:
        print(stop.message, file=sys.stderr)
        return stop.code


def _run_on_rig(start: _RunModel, out: Path, *, rig: str, controller: str, ref: Reference,
                dur: float, seed: int, lockstep: bool, hold_current: float | None,
                figures: bool, quiet: bool, realtime_priority: int | None,
                spin: float | None) -> int:
    """Stage 3 of ``smampc run``: build the controller, open the rig, run it, report; the
    exit code (1 when the overrun latch stopped the run)."""
    hold = start.hold if hold_current is None else float(hold_current)
    try:
        ctrl = build_controller(controller, start.model, hold, start.i_max,
                                build_dir=out / "c_build")
        the_rig = open_rig(rig, params=start.params, seed=seed, lockstep=lockstep,
                           initial_current=hold)
    except (RigError, ValueError, RuntimeError, OSError) as exc:
        raise _Exit(2, f"smampc run: {exc}") from exc
    dt = start.model.dt
    if not quiet:
        print(f"running {controller} on {rig} at Ts = {dt:g} s for {dur:g} s "
              "(Ctrl-C stops: current cut first, log kept)", file=sys.stderr)
    try:
        run = run_realtime(ctrl, the_rig, ref, dt=dt, duration=dur,
                           progress=None if quiet else _progress,
                           realtime_priority=realtime_priority,
                           spin=spin,
                           controller_name=controller, seed=seed, hold_current=hold)
    except RigError as exc:
        raise _Exit(2, f"\nsmampc run: {exc} (current cut)") from exc
    finally:
        the_rig.close()
    if not quiet:
        sys.stderr.write("\n")
    _report_run(run, out, figures=figures)
    return 1 if run.stats["overruns"]["latched"] else 0


# ============================================================================ identify
def _fit_figure(path: Path, t: FloatArray, u: FloatArray, y: FloatArray, fit: Any) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from smampc.identification import predict_arx, simulate_arx

    sim = simulate_arx(fit.model, u, y)
    one = predict_arx(fit.model, u, y, horizon=1)
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax[0].plot(t, y, "k", lw=1, label="measured")
    ax[0].plot(t, one, lw=0.8, label=f"one-step prediction ({fit.fit:.1f} % on Δy)")
    ax[0].plot(t, sim, lw=1, label=f"free-run simulation ({fit.fit_simulation:.1f} %)")
    ax[0].set_ylabel("position, mm")
    ax[0].legend(loc="best", fontsize=8)
    ax[1].plot(t, u, lw=1)
    ax[1].set_ylabel("current, A")
    ax[1].set_xlabel("time, s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _identify(u: FloatArray, y: FloatArray, dt: float, *, na: int, nb: int, delay: int
              ) -> Any:
    from smampc.adaptive.controller import AdaptiveGpcSettings, model_check
    from smampc.identification import batch_arx

    ok = np.isfinite(u) & np.isfinite(y)
    if not np.all(ok):
        first_bad = int(np.flatnonzero(~ok)[0])
        if first_bad < 100:
            raise ValueError(f"non-finite sample at row {first_bad}: fewer than 100 usable rows")
        u, y = u[:first_bad], y[:first_bad]
    fit = batch_arx(u, y, na, nb, delay=delay, dt=dt)
    gs = AdaptiveGpcSettings(na=na, nb=nb, delay=delay, dt=dt)
    good, reason = model_check(fit.model, gs)
    if not good:
        # a hysteretic wire's static gain is ill-defined (its position at a constant current
        # depends on the history): the fit constrained to the estimator's DC-gain box, as the
        # suite's identification does (smampc.experiments.fit_in_gain_box)
        from smampc.experiments import fit_in_gain_box

        fit = fit_in_gain_box(fit, u, y, gs)
        good, reason = model_check(fit.model, gs)
    return fit, good, reason, u, y


def identify_log_main(log: Path, out: Path, *, na: int = 5, nb: int = 4, delay: int = 3,
                      i_max: float = 0.85) -> int:
    """``smampc identify --log FILE.csv``: CARIMA by batch least squares on a rig's log.

    The CSV needs a header with a time column (``time_s``, ``t_s`` or ``time``), a current
    column (``current_A``, else ``command_A``, else ``current``) and a position column
    (``measured_mm``, else ``position_mm``, ``y_mm``, ``y``), sample-aligned as ``smampc run``
    writes them (y read at t_k, then the current written for [t_k, t_k+1)); the sample time
    is the median time step. Writes ``model.json``, ``fit.png`` and prints the fit.

    Parameters
    ----------
    log : Path
        The CSV log.
    out : Path
        Output directory (created).
    na, nb, delay : int
        The CARIMA structure: numbers of a- and b-coefficients and the dead time d, samples
        (paper eqs. 14–15).
    i_max : float
        A; the current limit written into the model file.

    Returns
    -------
    int
        Exit code: 0 the model passed the model check, 1 it did not (still written), 2 an
        unreadable or unusable log.
    """
    try:
        with Path(log).open(newline="") as fh:
            rows = list(csv.reader(fh))
        if len(rows) < 3:
            raise ValueError("the log has fewer than two data rows")
        header = [h.strip() for h in rows[0]]

        def col(*names: str) -> int:
            for nm in names:
                if nm in header:
                    return header.index(nm)
            raise ValueError(f"no column named one of {names} (header: {header})")

        it = col("time_s", "t_s", "time")
        iu = col("current_A", "command_A", "current")
        iy = col("measured_mm", "position_mm", "y_mm", "y")
        data = np.array([[float(r[it]), float(r[iu]), float(r[iy])] for r in rows[1:] if r],
                        dtype=float)
        t, u, y = data[:, 0], data[:, 1], data[:, 2]
        steps = np.diff(t)
        if np.any(~np.isfinite(steps)) or np.any(steps <= 0):
            raise ValueError("time_s must be finite and increasing")
        dt = float(np.median(steps))
        if np.max(np.abs(steps - dt)) > 0.01 * dt:
            raise ValueError(f"the log is not uniformly sampled (Ts {dt:g} s, steps "
                             f"{steps.min():g} … {steps.max():g} s)")
        fit, good, reason, u, y = _identify(u, y, dt, na=na, nb=nb, delay=delay)
    except (OSError, ValueError, IndexError) as exc:
        print(f"smampc identify: --log {log}: {exc}", file=sys.stderr)
        return 2
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_model_file(out / "model.json", fit.model, hold_current=float(u[0]), i_max=i_max,
                     source=f"batch ARX on the log {Path(log).name}",
                     fit={"one_step_percent": fit.fit, "free_run_percent": fit.fit_simulation,
                          "dc_gain_mm_per_A": fit.model.dc_gain, "n_samples": int(u.size)})
    _fit_figure(out / "fit.png", t[: u.size], u, y, fit)
    print(f"CARIMA na={na} nb={nb} d={delay} Ts={dt:g} s from {u.size} samples: one-step fit "
          f"{fit.fit:.1f} % (on Δy), free-run fit {fit.fit_simulation:.1f} %, DC gain "
          f"{fit.model.dc_gain:.4g} mm/A; model check: {'passed' if good else reason}")
    print(f"wrote {out}/model.json, fit.png")
    return 0 if good else 1


def identify_rig_main(rig: str, out: Path, *, bias: float | None, amplitude: float | None,
                      n_samples: int = 1200, clock: int = 20, ts: float = 0.1, seed: int = 0,
                      lockstep: bool = False, na: int = 5, nb: int = 4, delay: int = 3) -> int:
    """``smampc identify --rig …``: the identification experiment through the rig in real time.

    A maximum-length PRBS ``bias ± amplitude`` (A; bit length ``clock`` samples) is played
    open loop at Ts; the log is written (``identification/``) and identified like
    :func:`identify_log_main`. On the simulated wire without ``bias``/``amplitude``: heat
    pulses and free cooling about the hold current at 2.5 mm (the suite's excitation; the wire
    has return-point memory, see :func:`smampc.identification.heat_cool_pulses`).

    Parameters
    ----------
    rig : str
        ``"sim"`` or ``"serial:PORT"``.
    out : Path
        Output directory (``model.json``, ``fit.png``, ``identification/``).
    bias, amplitude : float or None
        A; the PRBS level and swing (required for a serial rig; on the simulated wire
        derived from its settled currents when not given).
    n_samples : int
        Length of the experiment, samples.
    clock : int
        PRBS bit length, samples.
    ts : float
        Sample time, s.
    seed : int
        The simulated wire's seed.
    lockstep : bool
        The simulated wire on a virtual clock.
    na, nb, delay : int
        The CARIMA structure (paper eqs. 14–15).

    Returns
    -------
    int
        Exit code: 0 the model passed the model check, 1 it did not or the fit failed, 2
        bad arguments or an unusable rig.
    """
    from smampc.identification import heat_cool_pulses, prbs

    pulses = False
    try:
        if rig == "sim":
            from smampc.experiments import settle_current
            from smampc.plant import SmaParameters

            p = SmaParameters(dt=ts)
            pulses = bias is None and amplitude is None
            i_lo, state = settle_current(p, 2.5 if pulses else 1.1)
            if bias is None or amplitude is None:
                i_hi, _ = settle_current(p, 4.5)
                bias = i_lo if bias is None else bias
                amplitude = 0.5 * (i_hi - i_lo) if amplitude is None else amplitude
            params: Any = dataclasses.replace(p, initial_temperature=float(state[0]),
                                              initial_martensite=float(state[1]))
        else:
            if bias is None or amplitude is None:
                raise ValueError("a serial rig needs --bias and --amplitude (A): the PRBS "
                                 "must move the wire inside its transformation band")
            params = None
        the_rig = open_rig(rig, params=params, seed=seed, lockstep=lockstep,
                           initial_current=float(bias))
        if rig == "sim" and pulses:
            # the simulated wire has return-point memory: heat pulses and free cooling about
            # the hold current cross both branches (a PRBS closes a minor loop and stops)
            current = heat_cool_pulses(n_samples, hold=float(bias), dt=ts,
                                       i_max=the_rig.i_max, seed=7)
        else:
            current = prbs(n_samples, bias=float(bias), amplitude=float(amplitude),
                           i_max=the_rig.i_max, order=9, seed=7, clock=clock)
    except (RigError, ValueError, OSError) as exc:
        print(f"smampc identify: {exc}", file=sys.stderr)
        return 2
    out = Path(out)
    try:
        run = run_realtime(OpenLoop(current), the_rig, lambda t: np.full_like(t, np.nan),
                           dt=ts, n_steps=n_samples,
                           progress=_progress if isinstance(the_rig.clock, MonotonicClock)
                           else None)
    finally:
        the_rig.close()
    sys.stderr.write("\n")
    write_run(run, out / "identification", figures=False)
    u, y = run.result.current, run.result.measured
    try:
        fit, good, reason, u, y = _identify(u, y, ts, na=na, nb=nb, delay=delay)
    except ValueError as exc:
        print(f"smampc identify: {exc}", file=sys.stderr)
        return 1
    kind = "heat-pulse" if pulses else "PRBS"
    write_model_file(out / "model.json", fit.model, hold_current=float(bias),
                     i_max=the_rig.i_max, source=f"{kind} identification on rig {rig}",
                     fit={"one_step_percent": fit.fit, "free_run_percent": fit.fit_simulation,
                          "dc_gain_mm_per_A": fit.model.dc_gain, "n_samples": int(u.size)})
    _fit_figure(out / "fit.png", run.result.time[: u.size], u, y, fit)
    print(f"CARIMA from {u.size} samples on {rig}: one-step fit {fit.fit:.1f} %, free-run "
          f"{fit.fit_simulation:.1f} %, DC gain {fit.model.dc_gain:.4g} mm/A; model check: "
          f"{'passed' if good else reason}; overruns {run.stats['overruns']['count']}")
    print(f"wrote {out}/model.json, fit.png, identification/")
    return 0 if good else 1
