"""Closed-loop harness, references with preview, and :class:`SimResult`.

One sample ``k`` at ``t_k = k dt`` (the order of :func:`simulate_closed_loop`):

1. read ``y_k``, the plant's measurement at ``t_k`` (after the previous interval);
2. ``w_future = r(t_k + j dt)`` for ``j = 0 … horizon`` (the controller's preview);
3. ``u_k = controller.step(y_k, w_future)`` (A);
4. optionally ``u_k ← supervisor(u_k, y_k, t_k)``;
5. ``plant.step(u_k)`` holds ``u_k`` over ``[t_k, t_k + dt)``; if the current the plant really
   applied differs (clamp, overheat guard) and the controller has ``track``, it is told.

The harness knows the plant and the controller only through the structural protocols
:class:`Plant` and :class:`Controller`, so it runs the SMA simulator
(``smampc.plant.SmaActuator``) and the linear stand-in :class:`LinearPlant` alike.
"""

from __future__ import annotations

import abc
import csv
import dataclasses
import json
import math
import sys
import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.provenance import from_json_safe, to_json_safe, versions
from smampc._lib.validation import check_array, check_finite, check_int, check_range
from smampc.exceptions import InputError, MissingExtraError, SettingsError, SettingsTypeError
from smampc.model import Carima
from smampc.plant import PlantSample

__all__ = [
    "Controller",
    "LinearPlant",
    "LinearPlantParameters",
    "Plant",
    "Pulse",
    "Reference",
    "SimResult",
    "Sine",
    "Staircase",
    "Step",
    "pulse_reference",
    "simulate_closed_loop",
    "sine_reference",
    "staircase_reference",
    "step_reference",
]

FloatArray = NDArray[np.float64]


# ============================================================================ protocols
@runtime_checkable
class Controller(Protocol):
    """What the harness needs from a controller.

    Attributes
    ----------
    horizon : int
        Preview samples beyond ``t`` (0 for PID); ``w_future`` has ``horizon + 1`` entries.
    info : dict[str, float], optional
        Diagnostics of the last step; the harness logs every key.

    A controller may also have ``track(u_applied)``: the harness calls it when the current
    really applied differs from the command (see :func:`simulate_closed_loop`).
    """

    horizon: int

    def reset(self) -> None:
        """Return to the initial state."""

    def step(self, y: float, w_future: FloatArray) -> float:
        """Command (A) from the measurement ``y`` (mm) and ``w_future[k] = r(t + k)`` (mm).

        Parameters
        ----------
        y : float, mm
            The measurement at ``t``.
        w_future : ndarray, shape (horizon + 1,), mm
            The reference preview.

        Returns
        -------
        float, A
            The command to hold until the next sample.
        """
        ...


@runtime_checkable
class Plant(Protocol):
    """What the harness needs from a plant (``SmaActuator`` and :class:`LinearPlant`).

    ``reset()`` returns to the initial state; after it ``last`` is the sample at t = 0 (or
    None, in which case the harness takes one zero-current interval as a pre-roll).
    ``step(current, dt=None)`` holds ``current`` (A) for ``dt`` (default ``params.dt``) and
    returns the measured position (mm); ``last`` then describes the end of that interval, with
    ``current`` as actually applied.

    Fields of ``last`` the harness reads: ``measured`` (mm), ``position`` (mm), ``current``
    (A, as applied), and if present ``temperature`` (°C), ``martensite`` (–), ``power`` (W).
    Fields of ``params``: ``dt`` (s), ``i_max`` (A).
    """

    def reset(self) -> None: ...

    def step(self, current: float, dt: float | None = None) -> float:
        """Hold ``current`` for ``dt``; the measured position at the end.

        Parameters
        ----------
        current : float, A
            The command to hold.
        dt : float, s, optional
            The interval (default ``params.dt``).

        Returns
        -------
        float, mm
            The measured position at the end of the interval.
        """
        ...

    @property
    def last(self) -> Any: ...

    @property
    def params(self) -> Any: ...


# ============================================================================ references
class Reference(abc.ABC):
    """Base of the references: ``r(t)`` in mm and its preview.

    Subclasses implement :meth:`__call__` and :meth:`window` (the metric window).
    """

    @abc.abstractmethod
    def __call__(self, t: ArrayLike) -> FloatArray:
        """``r(t)`` in mm for an array of times in s.

        Parameters
        ----------
        t : array_like, s
            Times.

        Returns
        -------
        ndarray, mm
            ``r(t)``, the shape of ``t``.
        """

    def preview(self, t0: float, dt: float, horizon: int) -> FloatArray:
        """``r(t0 + k dt)`` for ``k = 0 … horizon``, shape (horizon + 1,), mm.

        Parameters
        ----------
        t0 : float, s
            The time of the current sample.
        dt : float, s
            The sample time.
        horizon : int
            Preview samples beyond ``t0``, ≥ 0.

        Returns
        -------
        ndarray, shape (horizon + 1,), mm
        """
        horizon = check_int("horizon", horizon, 0)
        return self(t0 + dt * np.arange(horizon + 1))

    def window(self) -> tuple[float, float]:
        """Default metric window ``(t_start, t_end)`` in s (documented per reference).

        Returns
        -------
        (float, float), s
        """
        return (0.0, math.inf)

    def to_dict(self) -> dict[str, Any]:
        """Type name and fields (for metadata).

        Returns
        -------
        dict
            ``{"type": class name, <field>: value, …}`` (tuples as lists).
        """
        d: dict[str, Any] = {"type": type(self).__name__}
        if dataclasses.is_dataclass(self):
            for f in dataclasses.fields(self):
                v = getattr(self, f.name)
                d[f.name] = list(v) if isinstance(v, tuple) else v
        return d


@dataclass(frozen=True)
class Step(Reference):
    """Step from ``initial`` to ``final`` (mm) at ``time`` (s). Metric window: from ``time``.

    Parameters
    ----------
    final : float, mm
        Value from ``time`` on.
    time : float, s
        Time of the step.
    initial : float, mm
        Value before ``time``.
    """

    final: float
    time: float = 0.0
    initial: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "final", check_finite("final", self.final))
        object.__setattr__(self, "time", check_finite("time", self.time))
        object.__setattr__(self, "initial", check_finite("initial", self.initial))

    def __call__(self, t: ArrayLike) -> FloatArray:
        t_arr = np.asarray(t, dtype=float)
        return np.where(t_arr >= self.time - 1e-9, self.final, self.initial).astype(float)

    def window(self) -> tuple[float, float]:
        return (self.time, math.inf)


@dataclass(frozen=True)
class Pulse(Reference):
    """``base + amplitude`` (mm) for ``start ≤ t < start + width``, ``base`` elsewhere.

    Metric window: from ``start`` (the whole response, rise and return).

    Parameters
    ----------
    amplitude : float, mm
        Height above ``base``.
    start : float, s
        Start of the pulse.
    width : float, s
        Duration, > 0.
    base : float, mm
        Value outside the pulse.
    """

    amplitude: float
    start: float = 0.0
    width: float = 10.0
    base: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude", check_finite("amplitude", self.amplitude))
        object.__setattr__(self, "start", check_finite("start", self.start))
        object.__setattr__(self, "width", check_range("width", self.width, 0.0, lo_open=True))
        object.__setattr__(self, "base", check_finite("base", self.base))

    def __call__(self, t: ArrayLike) -> FloatArray:
        t_arr = np.asarray(t, dtype=float)
        on = (t_arr >= self.start - 1e-9) & (t_arr < self.start + self.width - 1e-9)
        return np.where(on, self.base + self.amplitude, self.base).astype(float)

    def window(self) -> tuple[float, float]:
        return (self.start, math.inf)


@dataclass(frozen=True)
class Sine(Reference):
    """``offset + amplitude · sin(2π (t − start)/period + phase)`` (mm) for ``t ≥ start``.

    Before ``start`` the value at ``start`` is held. Metric window: after the first period,
    ``[start + period, ∞)`` (the initial transient from rest is excluded).

    Parameters
    ----------
    period : float, s
        > 0.
    amplitude : float, mm
    offset : float, mm
        Mean value.
    phase : float, rad
        Phase at ``start``.
    start : float, s
        Start of the oscillation.
    """

    period: float
    amplitude: float
    offset: float = 0.0
    phase: float = 0.0
    start: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "period", check_range("period", self.period, 0.0, lo_open=True))
        object.__setattr__(self, "amplitude", check_finite("amplitude", self.amplitude))
        object.__setattr__(self, "offset", check_finite("offset", self.offset))
        object.__setattr__(self, "phase", check_finite("phase", self.phase))
        object.__setattr__(self, "start", check_finite("start", self.start))

    def __call__(self, t: ArrayLike) -> FloatArray:
        tt = np.maximum(np.asarray(t, dtype=float) - self.start, 0.0)
        return np.asarray(
            self.offset + self.amplitude * np.sin(2.0 * np.pi * tt / self.period + self.phase),
            dtype=float,
        )

    def window(self) -> tuple[float, float]:
        return (self.start + self.period, math.inf)


@dataclass(frozen=True)
class Staircase(Reference):
    """``levels[j]`` (mm) on ``[start + j·dwell, start + (j+1)·dwell)``; the last level holds.

    Before ``start`` the first level. Metric window: from ``start``.

    Parameters
    ----------
    levels : tuple of float, mm
        At least one.
    dwell : float, s
        Time on each level, > 0.
    start : float, s
        Start of the first level.
    """

    levels: tuple[float, ...]
    dwell: float
    start: float = 0.0

    def __post_init__(self) -> None:
        lv = check_array("levels", self.levels, min_len=1)
        object.__setattr__(self, "levels", tuple(float(v) for v in lv))
        object.__setattr__(self, "dwell", check_range("dwell", self.dwell, 0.0, lo_open=True))
        object.__setattr__(self, "start", check_finite("start", self.start))

    def __call__(self, t: ArrayLike) -> FloatArray:
        tt = np.asarray(t, dtype=float) - self.start
        j = np.floor(tt / self.dwell + 1e-9)
        j = np.clip(j, 0, len(self.levels) - 1).astype(int)
        return np.asarray(self.levels, dtype=float)[j]

    def window(self) -> tuple[float, float]:
        return (self.start, math.inf)


def step_reference(final: float, *, time: float = 0.0, initial: float = 0.0) -> Step:
    """A :class:`Step` reference.

    Parameters
    ----------
    final : float, mm
        Value from ``time`` on.
    time : float, s
        Time of the step.
    initial : float, mm
        Value before ``time``.

    Returns
    -------
    Step
    """
    return Step(final, time, initial)


def pulse_reference(
    amplitude: float, *, start: float = 0.0, width: float = 10.0, base: float = 0.0
) -> Pulse:
    """A :class:`Pulse` reference.

    Parameters
    ----------
    amplitude : float, mm
        Height of the pulse above ``base``.
    start : float, s
        Start of the pulse.
    width : float, s
        Duration of the pulse, > 0.
    base : float, mm
        Value outside the pulse.

    Returns
    -------
    Pulse
    """
    return Pulse(amplitude, start, width, base)


def sine_reference(
    period: float, amplitude: float, offset: float = 0.0, *, phase: float = 0.0, start: float = 0.0
) -> Sine:
    """A :class:`Sine` reference.

    Parameters
    ----------
    period : float, s
        Period, > 0.
    amplitude : float, mm
    offset : float, mm
        Mean value.
    phase : float, rad
        Phase at ``start``.
    start : float, s
        Start of the oscillation (the value at ``start`` is held before it).

    Returns
    -------
    Sine
    """
    return Sine(period, amplitude, offset, phase, start)


def staircase_reference(levels: Sequence[float], dwell: float, *, start: float = 0.0) -> Staircase:
    """A :class:`Staircase` reference.

    Parameters
    ----------
    levels : sequence of float, mm
        The levels, in order (at least one); the last holds.
    dwell : float, s
        Time on each level, > 0.
    start : float, s
        Start of the first level (which is also held before it).

    Returns
    -------
    Staircase
    """
    return Staircase(tuple(levels), dwell, start)


# ============================================================================ linear plant
@dataclass(frozen=True)
class LinearPlantParameters:
    """Parameters of :class:`LinearPlant` (the attribute names match ``SmaParameters``).

    Attributes
    ----------
    dt : float
        Sample time (s), the model's.
    i_max, i_min : float
        Current limits (A); commands outside are clamped.
    noise_std : float
        Standard deviation of the additive Gaussian sensor noise (mm).
    resistance : float
        Wire resistance (Ω) used for the power log ``I² R`` (W).
    t_cutoff, t_amb : float
        Present for interface compatibility (no thermal state: inf and nan).
    """

    dt: float
    i_max: float = 0.85
    i_min: float = 0.0
    noise_std: float = 0.0
    resistance: float = 2.2
    t_cutoff: float = math.inf
    t_amb: float = math.nan


#: The sample of :class:`LinearPlant` is the plant's :class:`smampc.plant.PlantSample` (its
#: ``temperature``, ``martensite`` and ``stress`` NaN, ``memory`` None); the old name stays.
LinearPlantSample = PlantSample


class LinearPlant:
    """A linear stand-in plant: the deterministic part of a :class:`~smampc.model.Carima`.

    ``A(q⁻¹) x(t) = B(q⁻¹) u(t − 1 − d)`` (deviation from the rest point ``(u0, y0)``),
    measured ``y = x + n``, ``n ~ N(0, noise_std²)`` from a seeded generator. Useful to test a
    controller on a known linear model, and to check the harness against an exact closed loop.

    Parameters
    ----------
    model : Carima
        The model (its ``dt`` is the plant's sample time).
    i_max, i_min : float
        Current limits (A); a command outside is clamped and ``last.clamped`` is set.
    noise_std : float
        Sensor noise standard deviation (mm), ≥ 0.
    seed : int, optional
        Seed of the noise generator; ``reset()`` restarts the same noise sequence.
    u0, y0 : float
        Rest point: the plant is at ``y0`` (mm) under ``u0`` (A) at t < 0.
    resistance : float
        Ω, for the power log.
    """

    def __init__(
        self,
        model: Carima,
        *,
        i_max: float = 0.85,
        i_min: float = 0.0,
        noise_std: float = 0.0,
        seed: int | None = None,
        u0: float = 0.0,
        y0: float = 0.0,
        resistance: float = 2.2,
    ) -> None:
        if not isinstance(model, Carima):
            raise SettingsTypeError(f"model must be a Carima, got {type(model).__name__}")
        i_min = check_finite("i_min", i_min)
        self.model = model
        self.params = LinearPlantParameters(
            dt=model.dt,
            i_max=check_range("i_max", i_max, i_min, lo_open=True),
            i_min=i_min,
            noise_std=check_range("noise_std", noise_std, 0.0),
            resistance=check_range("resistance", resistance, 0.0),
        )
        self.seed = None if seed is None else check_int("seed", seed, 0)
        self.u0 = check_range("u0", u0, i_min, self.params.i_max)
        self.y0 = check_finite("y0", y0)
        self.reset()

    def reset(self) -> None:
        """Return to the rest point, restart the noise sequence."""
        self._rng = np.random.default_rng(self.seed)
        self.time = 0.0
        self.clamp_count = 0
        self.guard_trips = 0
        # past deviations: x(t−1) … x(t−na), u(t−1) … u(t−nk−nb+1)
        self._x_past = np.zeros(self.model.na)
        self._u_past = np.zeros(self.model.nk + self.model.nb - 1)
        self._x = 0.0  # deviation at the current time
        self.last = self._sample(self.u0, clamped=False)

    def _sample(self, current: float, *, clamped: bool) -> PlantSample:
        position = self.y0 + self._x
        noise = self._rng.normal(0.0, self.params.noise_std) if self.params.noise_std else 0.0
        r = self.params.resistance
        return PlantSample(
            time=self.time,
            current=current,
            position=position,
            measured=position + noise,
            temperature=math.nan,
            martensite=math.nan,
            stress=math.nan,
            resistance=r,
            power=current * current * r,
            guard_tripped=False,
            clamped=clamped,
        )

    def step(self, current: float, dt: float | None = None) -> float:
        """Hold ``current`` (A) for one sample; return the measured position (mm).

        Raises
        ------
        ValueError
            Non-finite current, or ``dt`` different from the model's sample time.

        Parameters
        ----------
        current : float, A
            The command (clamped to ``[i_min, i_max]``; ``last.clamped`` says so).
        dt : float, s, optional
            Must be the model's sample time if given.

        Returns
        -------
        float, mm
            The measured position at the end of the sample (with noise).
        """
        u = check_finite("current", current)
        if dt is not None and abs(check_finite("dt", dt) - self.params.dt) > 1e-12:
            raise InputError(
                f"dt={dt:g}: a LinearPlant only steps by its model's dt={self.params.dt:g}"
            )
        p = self.params
        u_applied = min(max(u, p.i_min), p.i_max)
        clamped = u_applied != u
        self.clamp_count += int(clamped)
        # x(t+1) = −Σ a_i x(t+1−i) + Σ b_j u(t+1−nk−j), all in deviation from the rest point
        m = self.model
        u_hist = np.concatenate([[u_applied - self.u0], self._u_past])  # u(t), u(t−1), …
        x_hist = np.concatenate([[self._x], self._x_past])[: m.na]  # x(t), x(t−1), …
        x_next = float(-np.dot(m.a[1:], x_hist) + np.dot(m.b, u_hist[m.nk - 1 : m.nk - 1 + m.nb]))
        if m.na:
            self._x_past = x_hist
        self._u_past = u_hist[:-1]
        self._x = x_next
        self.time += p.dt
        self.last = self._sample(u_applied, clamped=clamped)
        return float(self.last.measured)


# ============================================================================ result
_SIGNALS = (
    ("time", "s"),
    ("reference", "mm"),
    ("measured", "mm"),
    ("position", "mm"),
    ("command", "A"),
    ("current", "A"),
    ("temperature", "C"),
    ("martensite", "1"),
    ("power", "W"),
)


@dataclass
class SimResult:
    """A closed-loop run, sample ``k`` at ``time[k] = k dt``.

    Attributes
    ----------
    time : ndarray, shape (n,), s
    reference : ndarray, shape (n,), mm
        ``r(t_k)``.
    measured : ndarray, shape (n,), mm
        ``y_k``, the measurement the controller saw at ``t_k``.
    position : ndarray, shape (n,), mm
        True contraction at ``t_k``.
    command : ndarray, shape (n,), A
        Controller output (before the supervisor; its output is the diagnostic
        ``supervised_command``).
    current : ndarray, shape (n,), A
        Current as applied by the plant over ``[t_k, t_k + dt)``.
    temperature : ndarray, shape (n,), °C
        Wire temperature at ``t_k`` (NaN for a plant without one).
    martensite : ndarray, shape (n,)
        Martensite fraction at ``t_k`` (NaN for a plant without one).
    power : ndarray, shape (n,), W
        Electrical power reported by the plant for the interval starting at ``t_k``.
    diagnostics : dict[str, ndarray]
        One array of shape (n,) per key of ``controller.info`` (NaN where a key was missing),
        and, for a controller with a ``theta`` (GPC: its model's θ, the adaptive one's
        estimate after the sample's update), one ``theta_<name>`` array per parameter
        (``theta_a1 …``, ``theta_b0 …``; see :meth:`theta`).
    metadata : dict
        ``dt``, ``n_steps``, ``controller``, ``plant``, ``plant_params``, ``seed``,
        ``reference`` (type and fields), ``metric_window`` ([t0, t1] s), ``versions``,
        ``wall_time_s`` and any user metadata.
    events : list of dict
        The safety event log of the run (what tripped, when, what was done): one
        ``{"time", "kind", "detail", "action"}`` per event of the supervisor passed to
        :func:`simulate_closed_loop`, or of a supervised controller (``controller.supervisor``,
        e.g. :func:`smampc.safety.wrap`); empty without one.
    """

    time: FloatArray
    reference: FloatArray
    measured: FloatArray
    position: FloatArray
    command: FloatArray
    current: FloatArray
    temperature: FloatArray
    martensite: FloatArray
    power: FloatArray
    diagnostics: dict[str, FloatArray] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)

    @property
    def dt(self) -> float:
        """Sample time (s)."""
        if "dt" in self.metadata:
            return float(self.metadata["dt"])
        if self.time.size < 2:
            raise InputError("SimResult.dt: no 'dt' in metadata and fewer than 2 samples")
        return float(self.time[1] - self.time[0])

    @property
    def error(self) -> FloatArray:
        """Tracking error ``r − y`` (mm) on the measured signal."""
        return self.reference - self.measured

    # ------------------------------------------------------------------ export
    def to_csv(self, path: str | Path) -> None:
        """Write the signals (one row per sample; units in the header) and diagnostics.

        Parameters
        ----------
        path : str or Path
            The file to write.
        """
        cols = [(f"{name}_{unit}", getattr(self, name)) for name, unit in _SIGNALS]
        cols += [(f"diag_{k}", v) for k, v in self.diagnostics.items()]
        with Path(path).open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([c for c, _ in cols])
            for row in zip(*(v for _, v in cols), strict=True):
                w.writerow([repr(float(x)) for x in row])

    def to_json(self, path: str | Path) -> None:
        """Write everything as strict JSON.

        Non-finite numbers follow the toolbox's one rule (``smampc._lib.provenance``): ``null``,
        which alone means NaN, and for ±∞ a sibling ``<key>_nonfinite`` entry (``"inf"``,
        ``"-inf"``, or ``{"inf": [indices], "-inf": [indices]}`` for an array).

        Parameters
        ----------
        path : str or Path
            The file to write.
        """
        doc = {
            "signals": {name: getattr(self, name) for name, _ in _SIGNALS},
            "units": dict(_SIGNALS),
            "diagnostics": dict(self.diagnostics),
            "metadata": self.metadata,
            "events": self.events,
        }
        Path(path).write_text(json.dumps(to_json_safe(doc), indent=1, allow_nan=False))

    @classmethod
    def from_json(cls, path: str | Path) -> SimResult:
        """Read a file written by :meth:`to_json` (signals: ``null`` → NaN; ±∞ restored).

        In ``metadata`` a NaN comes back as None (``null``); ±∞ are restored.

        Parameters
        ----------
        path : str or Path
            A file written by :meth:`to_json`.

        Returns
        -------
        SimResult
        """
        doc = from_json_safe(json.loads(Path(path).read_text()))
        sig = {name: _decode(doc["signals"][name]) for name, _ in _SIGNALS}
        diag = {k: _decode(v) for k, v in doc.get("diagnostics", {}).items()}
        return cls(
            **sig,
            diagnostics=diag,
            metadata=doc.get("metadata", {}),
            events=list(doc.get("events", [])),
        )

    # ------------------------------------------------------------------ data frames & files
    def theta(self) -> tuple[list[str], FloatArray]:
        """The controller's parameter estimate θ(t) logged by the harness.

        Returns
        -------
        names : list of str
            ``a1 … a_na, b0 … b_(nb−1)`` (or ``theta_0 …`` for a controller without a model).
        values : ndarray, shape (n, len(names))
            θ at every sample (empty second axis when the controller exposes no ``theta``).
        """
        keys = [k for k in self.diagnostics if k.startswith(THETA_PREFIX)]
        vals = (np.column_stack([self.diagnostics[k] for k in keys]) if keys
                else np.zeros((self.time.size, 0)))
        return [k[len(THETA_PREFIX):] for k in keys], vals

    def columns(self) -> dict[str, FloatArray]:
        """Every per-sample array by column name (``name_unit`` and ``diag_<key>``).

        The columns of :meth:`to_csv`, :meth:`to_pandas`, :meth:`to_mat` and
        :meth:`to_hdf5`; θ is in the ``diag_theta_<name>`` columns.

        Returns
        -------
        dict[str, ndarray]
            Each of shape (n,).
        """
        cols = {f"{name}_{unit}": np.asarray(getattr(self, name), dtype=float)
                for name, unit in _SIGNALS}
        cols.update({f"diag_{k}": np.asarray(v, dtype=float) for k, v in self.diagnostics.items()})
        return cols

    def to_pandas(self) -> Any:
        """The signals and diagnostics as a ``pandas.DataFrame`` indexed by time (s).

        Needs pandas (``pip install 'smampc[data]'``); the frame's ``attrs`` holds the
        metadata.

        Returns
        -------
        pandas.DataFrame
            One column per entry of :meth:`columns` but the time.

        Raises
        ------
        ImportError
            Without pandas, with a one-line message naming the extra.
        """
        pd = _optional("pandas", "data")
        cols = self.columns()
        index = pd.Index(cols.pop("time_s"), name="time_s")
        frame = pd.DataFrame(cols, index=index)
        frame.attrs.update(to_json_safe({"metadata": self.metadata}))
        return frame

    def to_mat(self, path: str | Path) -> None:
        """Write a MATLAB ``.mat`` file (``scipy.io.savemat``, format 5).

        One column vector per entry of :meth:`columns` (diagnostic keys are made valid
        MATLAB names), ``theta`` as an (n, na + nb) matrix with ``theta_names``, and
        ``metadata_json``: the metadata as JSON text (the module's non-finite rule).

        Parameters
        ----------
        path : str or Path
            The file to write.
        """
        from scipy.io import savemat

        data: dict[str, Any] = {_mat_name(k): v.reshape(-1, 1) for k, v in self.columns().items()}
        names, theta = self.theta()
        data["theta"] = theta
        data["theta_names"] = np.array(names, dtype=object)
        data["metadata_json"] = json.dumps(to_json_safe(self.metadata), allow_nan=False)
        savemat(str(path), data, do_compression=True)

    def to_hdf5(self, path: str | Path) -> None:
        """Write an HDF5 file: one dataset per entry of :meth:`columns`, units as attributes.

        Needs h5py (``pip install 'smampc[data]'``). The file's ``metadata`` attribute holds
        the metadata as JSON text (the module's non-finite rule); ``events`` likewise.

        Raises
        ------
        ImportError
            Without h5py, with a one-line message naming the extra.

        Parameters
        ----------
        path : str or Path
            The file to write.
        """
        h5py = _optional("h5py", "data")
        units = dict(_SIGNALS)
        with h5py.File(str(path), "w") as fh:
            for key, values in self.columns().items():
                ds = fh.create_dataset(key, data=values)
                name = key.rsplit("_", 1)[0]
                if name in units:
                    ds.attrs["unit"] = units[name]
            fh.attrs["metadata"] = json.dumps(to_json_safe(self.metadata), allow_nan=False)
            fh.attrs["events"] = json.dumps(to_json_safe(self.events), allow_nan=False)

    def plot(self, *, signals: Sequence[str] | None = None, title: str | None = None,
             fig: Any = None) -> Any:
        """Plot the run: one panel per signal, metric window shaded.

        See :func:`smampc.experiments.plotting.plot_result` (this method calls it).

        Parameters
        ----------
        signals : sequence of str, optional
            Panels, from ``"tracking"``, ``"error"``, ``"current"``, ``"temperature"``,
            ``"theta"``; default: all that the run has data for.
        title : str, optional
            Figure title.
        fig : matplotlib.figure.Figure, optional
            Draw into this figure (cleared first).

        Returns
        -------
        matplotlib.figure.Figure
        """
        from smampc.experiments.plotting import plot_result

        return plot_result(self, signals=signals, title=title, fig=fig)


#: Prefix of the diagnostics that hold θ (see :meth:`SimResult.theta`).
THETA_PREFIX = "theta_"


def _optional(module: str, extra: str) -> Any:
    """Import an optional dependency or raise ImportError naming the extra."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingExtraError(
            f"{module} is needed for this; install it with: pip install 'smampc[{extra}]'"
        ) from None


def _mat_name(key: str) -> str:
    out = "".join(ch if ch.isalnum() or ch == "_" else "_" for ch in key)
    return out if out[:1].isalpha() else "x" + out


def _decode(v: list[float | None]) -> FloatArray:
    return np.array([math.nan if x is None else x for x in v], dtype=float)


# ============================================================================ harness
def _params_dict(params: Any) -> dict[str, Any]:
    if dataclasses.is_dataclass(params) and not isinstance(params, type):
        return {f.name: getattr(params, f.name) for f in dataclasses.fields(params)}
    return {k: v for k, v in vars(params).items() if not k.startswith("_")}


class _Progress:
    """A tqdm bar if tqdm is installed, else a stderr counter updated every 5 %."""

    def __init__(self, n: int, label: str) -> None:
        self.n = n
        self.label = label
        self.bar: Any = None
        self.next_pct = 0
        try:
            from tqdm import tqdm

            self.bar = tqdm(total=n, desc=label, file=sys.stderr, leave=False)
        except ImportError:
            self.bar = None

    def update(self, k: int) -> None:
        if self.bar is not None:
            self.bar.update(1)
            return
        pct = (100 * (k + 1)) // max(self.n, 1)
        if pct >= self.next_pct:
            sys.stderr.write(f"\r{self.label}: {k + 1}/{self.n} ({pct:3d} %)")
            sys.stderr.flush()
            self.next_pct = pct + 5

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        else:
            sys.stderr.write("\n")


def simulate_closed_loop(
    controller: Controller,
    plant: Plant,
    reference: Reference | Callable[[FloatArray], FloatArray],
    *,
    duration: float | None = None,
    n_steps: int | None = None,
    supervisor: Callable[[float, float, float], float] | None = None,
    track_applied: bool = True,
    reset: bool = True,
    progress: bool = False,
    metric_window: tuple[float, float] | None = None,
    **metadata: Any,
) -> SimResult:
    """Run ``controller`` against ``plant`` following ``reference`` (see the module docstring).

    The stages: the run length (:func:`_run_length`), the start (:func:`_start`: reset and
    the first sample), the samples (:func:`_run_samples`, steps 1–5 of the module docstring,
    logged by a :class:`_Log`), and the record (:func:`_metadata`, :func:`_event_log`).

    Parameters
    ----------
    controller : Controller
        ``reset()``, ``step(y, w_future) -> u`` (A), ``horizon``, optional ``info``.
    plant : Plant
        ``reset()``, ``step(u) -> y``, ``last``, ``params`` (``dt``, ``i_max``).
    reference : Reference or callable
        ``r(t)`` in mm, vectorised over a time array.
    duration : float, optional
        Run length in s (``n_steps = round(duration/dt)``). Give exactly one of ``duration``
        and ``n_steps``.
    n_steps : int, optional
        Number of samples.
    supervisor : callable, optional
        ``condition(u, y, t) -> u`` applied to every command before the plant (e.g. a
        ``smampc.safety.Supervisor``); its ``reset()``, if it has one, is called with the
        others.
    track_applied : bool
        If the current the plant applied differs from the controller's command (by more than
        a relative 1e-9: the plant may report the interval's mean current with rounding) and
        the controller has a ``track(u)`` method (e.g. :class:`smampc.pid.Pid`), call it, so
        that its anti-windup also acts against the supervisor, the plant's clamp and the
        overheat guard.
    reset : bool
        Reset controller, plant and supervisor first (default True).
    progress : bool
        Show progress on stderr (tqdm if installed).
    metric_window : (float, float), optional
        Metric window stored in the metadata; default ``reference.window()``.
    **metadata
        Extra entries for ``SimResult.metadata`` (e.g. ``experiment="step"``). ``seed`` is
        taken from ``plant.seed`` when the plant has one; pass ``seed=...`` otherwise.

    Returns
    -------
    SimResult

    Raises
    ------
    ValueError
        Neither or both of ``duration`` and ``n_steps``, or an invalid value of either, of
        ``plant.params.dt``, ``controller.horizon`` or ``metric_window[0]``.
    """
    dt, n = _run_length(plant, duration, n_steps)
    horizon = check_int("controller.horizon", getattr(controller, "horizon", 0), 0)
    sample = _start(controller, plant, supervisor, reset)
    log = _Log(n, dt, horizon, reference, _theta_names(controller))
    tracker = getattr(controller, "track", None) if track_applied else None
    bar = _Progress(n, type(controller).__name__) if progress else None
    wall0 = _time.perf_counter()
    _run_samples(controller, plant, reference, supervisor, tracker, sample, log, bar)
    wall = _time.perf_counter() - wall0
    if bar is not None:
        bar.close()
    meta = _metadata(controller, plant, reference, metric_window, dt, n, horizon, wall)
    meta.update(metadata)
    events = _event_log(supervisor, controller)
    return SimResult(**log.sig, diagnostics=log.diagnostics(), metadata=meta, events=events)


def _run_length(plant: Plant, duration: float | None, n_steps: int | None) -> tuple[float, int]:
    """The sample time (s) and the number of samples (≥ 1) from exactly one of the two."""
    dt = check_range("plant.params.dt", plant.params.dt, 0.0, lo_open=True)
    if (duration is None) == (n_steps is None):
        raise SettingsError(f"duration={duration!r}, n_steps={n_steps!r}: give exactly one")
    if n_steps is None:
        dur = check_range("duration", duration, 0.0, lo_open=True)
        n = round(dur / dt)
    else:
        n = check_int("n_steps", n_steps, 1)
    return dt, max(n, 1)


def _start(controller: Any, plant: Plant, supervisor: Any, reset: bool) -> Any:
    """Reset controller, plant and supervisor (if asked); the plant's sample at t = 0.

    A plant without an initial sample (``last`` None) is taken through one zero-current
    interval first (a pre-roll).
    """
    if reset:
        controller.reset()
        plant.reset()
        sup_reset = getattr(supervisor, "reset", None)
        if callable(sup_reset):  # e.g. smampc.safety.Supervisor
            sup_reset()
    sample = plant.last
    if sample is None:  # plant without an initial sample: one zero-current pre-roll interval
        plant.step(0.0)
        sample = plant.last
    return sample


class _Log:
    """The per-sample record of a run: the signals, the diagnostics and θ (NaN-filled)."""

    def __init__(self, n: int, dt: float, horizon: int, reference: Any,
                 theta_names: list[str]) -> None:
        self.n = n
        self.sig = {name: np.full(n, np.nan) for name, _ in _SIGNALS}
        self.sig["time"] = dt * np.arange(n, dtype=float)
        self.sig["reference"] = np.asarray(reference(self.sig["time"]), dtype=float)
        #: preview times relative to t_k (s): the controller's ``w_future`` covers them
        self.offsets = dt * np.arange(horizon + 1)
        self.diag: dict[str, FloatArray] = {}
        self.theta_names = theta_names
        self.theta_log = np.full((n, len(theta_names)), np.nan)

    def measurement(self, k: int, sample: Any) -> float:
        """Step 1: log the sample the controller sees at ``t_k``; its ``measured`` (mm)."""
        y = float(sample.measured)
        self.sig["measured"][k] = y
        self.sig["position"][k] = float(sample.position)
        self.sig["temperature"][k] = float(getattr(sample, "temperature", math.nan))
        self.sig["martensite"][k] = float(getattr(sample, "martensite", math.nan))
        return y

    def column(self, key: str) -> FloatArray:
        """The diagnostic ``key`` (created NaN-filled at its first value)."""
        arr = self.diag.get(key)
        if arr is None:
            arr = self.diag[key] = np.full(self.n, np.nan)
        return arr

    def controller_state(self, k: int, controller: Any) -> None:
        """Log the controller's ``info`` and its θ after sample ``k``."""
        info = getattr(controller, "info", None)
        if info:
            for key, val in info.items():
                self.column(key)[k] = float(val)
        if self.theta_names:
            th = np.asarray(getattr(controller, "theta", ()), dtype=float).ravel()
            m = min(th.size, len(self.theta_names))
            self.theta_log[k, :m] = th[:m]

    def applied(self, k: int, sample: Any) -> float:
        """Step 5: log what the plant applied over ``[t_k, t_k + dt)``; the current (A)."""
        applied = float(sample.current)
        self.sig["current"][k] = applied
        self.sig["power"][k] = float(getattr(sample, "power", math.nan))
        return applied

    def diagnostics(self) -> dict[str, FloatArray]:
        """The diagnostics, θ as ``theta_<name>`` columns last."""
        for j, name in enumerate(self.theta_names):
            self.diag[THETA_PREFIX + name] = self.theta_log[:, j]
        return self.diag


def _run_samples(
    controller: Any,
    plant: Plant,
    reference: Any,
    supervisor: Any,
    tracker: Any,
    sample: Any,
    log: _Log,
    bar: _Progress | None,
) -> None:
    """The samples ``k = 0 … n − 1``, in the order of the module docstring's steps 1–5."""
    t = log.sig["time"]
    for k in range(log.n):
        y = log.measurement(k, sample)
        w_future = np.asarray(reference(t[k] + log.offsets), dtype=float)
        u_ctrl = float(controller.step(y, w_future))
        log.sig["command"][k] = u_ctrl
        u = u_ctrl
        if supervisor is not None:
            u = float(supervisor(u_ctrl, y, float(t[k])))
            log.column("supervised_command")[k] = u
        log.controller_state(k, controller)
        plant.step(u)
        sample = plant.last
        applied = log.applied(k, sample)
        if (
            tracker is not None
            and math.isfinite(applied)
            and abs(applied - u_ctrl) > 1e-9 * max(1.0, abs(u_ctrl))
        ):
            tracker(applied)
        if bar is not None:
            bar.update(k)


def _metadata(
    controller: Any,
    plant: Plant,
    reference: Any,
    metric_window: tuple[float, float] | None,
    dt: float,
    n: int,
    horizon: int,
    wall: float,
) -> dict[str, Any]:
    """The run's metadata (see :class:`SimResult`), before the user's entries."""
    if metric_window is None:
        win = reference.window() if isinstance(reference, Reference) else (0.0, math.inf)
    else:
        win = (check_finite("metric_window[0]", metric_window[0]), float(metric_window[1]))
    return {
        "dt": dt,
        "n_steps": n,
        "controller": type(controller).__name__,
        "controller_horizon": horizon,
        "plant": type(plant).__name__,
        "plant_params": _params_dict(plant.params),
        "seed": getattr(plant, "seed", None),
        "reference": reference.to_dict()
        if isinstance(reference, Reference)
        else {"type": getattr(reference, "__name__", type(reference).__name__)},
        "metric_window": [win[0], win[1]],
        "i_max": float(plant.params.i_max),
        "versions": versions(),
        "wall_time_s": wall,
    }


def _theta_names(controller: Any) -> list[str]:
    """Names of the controller's θ (``a1 …, b0 …`` from its model), empty if it has none."""
    try:
        theta = getattr(controller, "theta", None)
    except (AttributeError, ValueError):
        return []
    if theta is None:
        return []
    try:
        n = int(np.asarray(theta, dtype=float).size)
    except (TypeError, ValueError):
        return []
    model = getattr(controller, "model", None)
    if isinstance(model, Carima) and model.na + model.nb == n:
        return [f"a{i + 1}" for i in range(model.na)] + [f"b{i}" for i in range(model.nb)]
    return [str(i) for i in range(n)]


def _event_log(supervisor: Any, controller: Any) -> list[dict[str, Any]]:
    """The safety events of the run's supervisor (or supervised controller) as plain dicts."""
    source = supervisor if supervisor is not None else getattr(controller, "supervisor", None)
    events = getattr(source, "events", None) if source is not None else None
    if not events:
        return []
    out = []
    for ev in events:
        kind = getattr(ev, "kind", "")
        out.append(
            {
                "time": float(getattr(ev, "time", math.nan)),
                "kind": getattr(kind, "name", str(kind)),
                "detail": str(getattr(ev, "detail", "")),
                "action": str(getattr(ev, "action", "")),
            }
        )
    return out
