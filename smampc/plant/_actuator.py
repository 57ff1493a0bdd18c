"""The simulated SMA wire actuator: ``SmaActuator``, ``PlantSample``, ``PlantTrajectory``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.validation import check_array, check_finite, check_int, check_range
from smampc.plant import _integrator as integ
from smampc.plant._parameters import SmaParameters
from smampc.plant.physics import REVERSAL_FIELDS, ReversalMemory

__all__ = ["PlantSample", "PlantTrajectory", "SmaActuator"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class PlantSample:
    """The wire after one :meth:`SmaActuator.step` (or at reset); one sample of any plant.

    Attributes
    ----------
    time : float
        Simulation time at the end of the step, s.
    current : float
        Current actually applied, averaged over the step (after clamping, PWM and the
        guard), A.
    position : float
        True contraction (within the hard stops), mm.
    measured : float
        Potentiometer reading, mm.
    temperature : float
        Wire temperature, °C.
    martensite : float
        Martensite fraction ξ, –.
    stress : float
        Wire stress, Pa.
    resistance : float
        Wire resistance, Ω.
    power : float
        Mean electrical (Joule) power over the step, W.
    guard_tripped : bool
        The overheat guard held the current off during (part of) the step.
    clamped : bool
        The command was outside the drive's range and was clamped.
    memory : ReversalMemory or None
        The hysteresis memory (direction and stored reversal points, newest first, as plain
        floats; only the first ``int(memory.depth)`` points are in use). Part of the wire's
        state, with ``temperature`` and ``martensite``. None for a plant without one (the
        linear stand-in ``smampc.sim.LinearPlant``, whose ``temperature``, ``martensite`` and
        ``stress`` are NaN).
    """

    time: float
    current: float
    position: float
    measured: float
    temperature: float
    martensite: float
    stress: float
    resistance: float
    power: float
    guard_tripped: bool
    clamped: bool
    memory: ReversalMemory | None = None


def _memory_of(z: FloatArray, depth: int) -> ReversalMemory:
    """The memory held in integrator state ``z`` (plain floats)."""
    return ReversalMemory.from_flat([float(v) for v in z[integ.I_MEMORY:]], depth)


@dataclass(frozen=True, eq=False)
class PlantTrajectory:
    """A zero-order-hold run of the wire (:meth:`SmaActuator.simulate`).

    State arrays have ``n + 1`` samples (the state before the first interval first), input
    arrays ``n`` samples (one per hold interval).

    Attributes
    ----------
    time : ndarray, shape (n + 1,)
        s.
    command : ndarray, shape (n,)
        Command as requested (A, or V with the voltage drive).
    current : ndarray, shape (n,)
        Mean current actually applied in each interval (after clamping, PWM, guard), A.
    power : ndarray, shape (n,)
        Mean Joule power in each interval, W.
    position, measured : ndarray, shape (n + 1,)
        True contraction and sensor reading, mm.
    temperature : ndarray, shape (n + 1,)
        °C.
    martensite : ndarray, shape (n + 1,)
        –.
    stress : ndarray, shape (n + 1,)
        Pa.
    resistance : ndarray, shape (n + 1,)
        Ω.
    energy_joule, energy_loss : ndarray, shape (n + 1,)
        Joule energy delivered and heat lost to the surroundings since the start of the
        trajectory, J.
    clamped : ndarray of bool, shape (n,)
        Command clamped into the drive range in that interval.
    guard_tripped : ndarray of bool, shape (n,)
        The overheat guard held the current off during (part of) that interval.
    guard_trips : int
        Number of guard trips (off-switchings) in the trajectory.
    clamp_count : int
        Number of clamped commands.
    direction : ndarray, shape (n + 1,)
        Hysteresis direction (+1 heating branch, −1 cooling branch).
    memory_depth : ndarray of int, shape (n + 1,)
        Reversal points stored.
    reversals : ndarray, shape (n + 1, memory_depth, 4)
        The stored reversal points (θ_A °C, θ_M °C, ξ, scale of the branch started there),
        newest first; slots at and beyond ``memory_depth[k]`` are unused (zero).
    """

    time: FloatArray
    command: FloatArray
    current: FloatArray
    power: FloatArray
    position: FloatArray
    measured: FloatArray
    temperature: FloatArray
    martensite: FloatArray
    stress: FloatArray
    resistance: FloatArray
    energy_joule: FloatArray
    energy_loss: FloatArray
    clamped: BoolArray
    guard_tripped: BoolArray
    guard_trips: int
    clamp_count: int
    direction: FloatArray
    memory_depth: NDArray[np.int_]
    reversals: FloatArray

    @property
    def n(self) -> int:
        """Number of hold intervals."""
        return int(self.command.shape[0])


class SmaActuator:
    """The simulated SMA wire rig: drive, wire, load and potentiometer.

    Parameters
    ----------
    params : SmaParameters, optional
        The rig; defaults to ``SmaParameters()`` (Flexinol 0.010" LT under 8 N).
    seed : int, optional
        Seed of the sensor-noise generator (``numpy.random.default_rng``), an integer ≥ 0
        or None (fresh entropy). The same seed gives bit-identical runs; :meth:`reset`
        restarts the noise sequence.

    Attributes
    ----------
    last : PlantSample
        The wire after the latest step (or at reset).
    time : float
        Simulation time, s.
    guard_trips : int
        Overheat-guard trips since reset.
    clamp_count : int
        Clamped commands since reset.

    Notes
    -----
    *Drive.* The command (A, or V with ``drive="voltage"``, then I = V/R(ξ)) is checked for
    finiteness (``ValueError`` otherwise), clamped into ``[0, i_max]`` (``[0, v_max]``) with the
    clamp recorded, optionally rounded to the PWM resolution, and held for ``dt``.

    *Overheat guard.* Sampled at every RK4 step inside the interval (every
    ``dt / n_substeps`` ≤ ``max_substep`` s): when ``T ≥ t_cutoff`` the drive output is
    switched off (one trip); it is re-enabled once the wire has cooled to
    ``t_cutoff − guard_hysteresis`` (10 K by default), so the wire cycles between the two
    temperatures under a continuous over-command instead of chattering at the cut-off.

    *Integration.* Fixed-step RK4 (see :mod:`smampc.plant._integrator`) in a CasADi function;
    a ``dt`` longer than ``params.dt`` is split into equal parts no longer than ``params.dt``.

    *Sensor.* ``y = q round((x + n + offset)/q)`` limited to the ADC's codes
    ``[0, 2^bits − 1]``, ``q = span / 2^bits``, ``n ~ N(0, σ_n²)``.
    """

    def __init__(self, params: SmaParameters | None = None, *, seed: int | None = None) -> None:
        self.params = SmaParameters() if params is None else params
        if not isinstance(self.params, SmaParameters):
            raise TypeError(f"params={params!r} must be SmaParameters")
        self._seed = None if seed is None else check_int("seed", seed, 0)
        self._f = integ.interval_function(self.params)
        self._pv = integ.parameter_vector(self.params)
        p = self.params
        self._u_max = p.i_max if p.drive == "current" else p.v_max
        self._levels = 2**p.pwm_bits - 1 if p.pwm_bits > 0 else 0
        self._q = p.sensor_span / 2**p.sensor_bits
        self._code_max = 2**p.sensor_bits - 1
        # zero-copy evaluation of the interval function (CasADi FunctionBuffer): the
        # arrays below are bound once; a step writes the inputs and reads the outputs
        self._nz = integ.n_state(self.params.memory_depth)
        self._in_z = np.zeros(self._nz)
        self._in_u = np.zeros(1)
        self._in_dt = np.zeros(1)
        self._out_z = np.zeros(self._nz)
        self._out_y = np.zeros(3)
        # cast: the bundled stubs ask for a size argument that the binding refuses
        self._buf, self._eval = cast(Any, self._f).buffer()
        for i, arr in enumerate((self._in_z, self._in_u, self._in_dt, self._pv)):
            self._buf.set_arg(i, memoryview(cast(Any, arr)))
        self._buf.set_res(0, memoryview(cast(Any, self._out_z)))
        self._buf.set_res(1, memoryview(cast(Any, self._out_y)))
        self.reset()

    # ------------------------------------------------------------------ lifecycle
    def reset(self) -> None:
        """Back to the initial state (``initial_temperature``, ``initial_martensite``, no
        stored reversal, on the heating branch)."""
        self._rng = np.random.default_rng(self._seed)
        self._z = integ.initial_state(self.params)
        self.time = 0.0
        self.guard_trips = 0
        self.clamp_count = 0
        x, sigma, r = self._outputs_now()
        self.last = PlantSample(
            time=0.0, current=0.0, position=1e3 * x, measured=self._measure(x),
            temperature=float(self._z[0]), martensite=float(self._z[1]), stress=sigma,
            resistance=r, power=0.0, guard_tripped=False, clamped=False,
            memory=_memory_of(self._z, self.params.memory_depth),
        )

    def _outputs_now(self) -> tuple[float, float, float]:
        y = self._f(self._z, 0.0, 0.0, self._pv)[1].full().ravel()
        return float(y[0]), float(y[1]), float(y[2])

    # ------------------------------------------------------------------ drive and sensor
    def _condition(self, command: float) -> tuple[float, bool]:
        if command < 0.0:
            u, clamped = 0.0, True
        elif command > self._u_max:
            u, clamped = self._u_max, True
        else:
            u, clamped = command, False
        if self._levels:
            u = round(u / self._u_max * self._levels) / self._levels * self._u_max
        return u, clamped

    def _measure(self, x: float) -> float:
        p = self.params
        noise = p.sensor_noise * self._rng.standard_normal()
        code = round((x + noise + p.sensor_offset) / self._q)
        code = min(max(code, 0), self._code_max)
        return 1e3 * code * self._q

    def _measure_many(self, x: FloatArray) -> FloatArray:
        p = self.params
        noise = p.sensor_noise * self._rng.standard_normal(x.shape[0])
        code = np.clip(np.round((x + noise + p.sensor_offset) / self._q), 0, self._code_max)
        return 1e3 * code * self._q

    def _check_dt(self, dt: float | None) -> float:
        if dt is None:
            return self.params.dt
        return check_range("dt", dt, 0.0, 3600.0, lo_open=True)

    # ------------------------------------------------------------------ stepping
    def step(self, current: float, dt: float | None = None) -> float:
        """Hold ``current`` for ``dt`` seconds and return the measured position (mm).

        Parameters
        ----------
        current : float
            Commanded current, A (volts with the voltage drive). Outside the drive range it
            is clamped (recorded in ``last.clamped`` and ``clamp_count``).
        dt : float, optional
            Hold time, s (> 0); default ``params.dt``.

        Raises
        ------
        ValueError
            If ``current`` or ``dt`` is not finite (or ``dt ≤ 0``).
        """
        cmd = check_finite("current", current)
        h = self._check_dt(dt)
        u, clamped = self._condition(cmd)
        if clamped:
            self.clamp_count += 1
        z0 = self._z
        parts = max(1, math.ceil(h / self.params.dt - 1e-9))
        self._in_u[0] = u
        self._in_dt[0] = h / parts
        self._in_z[:] = z0
        for k in range(parts):
            if k:
                self._in_z[:] = self._out_z
            self._eval()
        z = self._out_z.copy()
        yv = self._out_y
        self._z = z
        self.time += h
        trips = round(z[6]) - round(z0[6])
        self.guard_trips += trips
        x = float(yv[0])
        measured = self._measure(x)
        self.last = PlantSample(
            time=self.time,
            current=float((z[5] - z0[5]) / h),
            position=1e3 * x,
            measured=measured,
            temperature=float(z[0]),
            martensite=float(z[1]),
            stress=float(yv[1]),
            resistance=float(yv[2]),
            power=float((z[3] - z0[3]) / h),
            guard_tripped=bool(trips > 0 or z[7] > z0[7] or z[2] > 0.5),
            clamped=clamped,
            memory=_memory_of(z, self.params.memory_depth),
        )
        return measured

    def simulate(self, current: ArrayLike, dt: float | None = None) -> PlantTrajectory:
        """Run a zero-order-hold command sequence from the current state.

        The actuator's state advances (as if :meth:`step` had been called for each value,
        with the same numbers and the same noise draws).

        Parameters
        ----------
        current : array_like, shape (n,)
            Commands, A (V with the voltage drive), each held for ``dt``.
        dt : float, optional
            Hold time per value, s; default ``params.dt``. Must not exceed ``params.dt``.

        Returns
        -------
        PlantTrajectory

        Raises
        ------
        ValueError
            Non-finite commands or ``dt``, an empty sequence, or ``dt > params.dt``.
        """
        cmd = check_array("current", current, min_len=1)
        h = self._check_dt(dt)
        if h > self.params.dt * (1 + 1e-12):
            raise ValueError(f"dt={h:g} is outside the allowed range (0, {self.params.dt:g}] "
                             "for simulate (use step for longer holds)")
        n = cmd.shape[0]
        u = np.clip(cmd, 0.0, self._u_max)
        clamped = (cmd < 0.0) | (cmd > self._u_max)
        if self._levels:
            u = np.round(u / self._u_max * self._levels) / self._levels * self._u_max
        z0 = self._z.copy()
        zs_run, ys = integ.run_trajectory(self.params, z0, u, h, self._pv)
        zs = np.hstack([z0.reshape(-1, 1), zs_run])
        x = np.concatenate([[self.last.position * 1e-3], ys[0]])
        measured = np.concatenate([[self.last.measured], self._measure_many(ys[0])])
        trips_cum = np.round(zs[6])
        d_trips = np.diff(trips_cum)
        guard = (d_trips > 0) | (np.diff(zs[7]) > 0) | (zs[2, 1:] > 0.5)
        current_mean = np.diff(zs[5]) / h
        power = np.diff(zs[3]) / h
        times = np.cumsum(np.concatenate([[self.time], np.full(n, h)]))
        stress = np.concatenate([[self.last.stress], ys[1]])
        resistance = np.concatenate([[self.last.resistance], ys[2]])
        traj = PlantTrajectory(
            time=times,
            command=cmd,
            current=current_mean,
            power=power,
            position=1e3 * x,
            measured=measured,
            temperature=zs[0].copy(),
            martensite=zs[1].copy(),
            stress=stress,
            resistance=resistance,
            energy_joule=zs[3] - zs[3, 0],
            energy_loss=zs[4] - zs[4, 0],
            clamped=clamped,
            guard_tripped=guard,
            guard_trips=int(trips_cum[-1] - trips_cum[0]),
            clamp_count=int(np.count_nonzero(clamped)),
            direction=zs[integ.I_MEMORY].copy(),
            memory_depth=np.round(zs[integ.I_MEMORY + 1]).astype(int),
            reversals=zs[integ.I_MEMORY + 2:].T.reshape(n + 1, self.params.memory_depth,
                                                        len(REVERSAL_FIELDS)),
        )
        self._z = zs[:, -1].copy()
        self.time = float(times[-1])
        self.guard_trips += traj.guard_trips
        self.clamp_count += traj.clamp_count
        self.last = PlantSample(
            time=self.time, current=float(current_mean[-1]), position=float(traj.position[-1]),
            measured=float(measured[-1]), temperature=float(zs[0, -1]),
            martensite=float(zs[1, -1]), stress=float(stress[-1]),
            resistance=float(resistance[-1]), power=float(power[-1]),
            guard_tripped=bool(guard[-1]), clamped=bool(clamped[-1]),
            memory=_memory_of(self._z, self.params.memory_depth),
        )
        return traj

    # ------------------------------------------------------------------ introspection
    @property
    def state(self) -> FloatArray:
        """Copy of ``[T (°C), ξ]``."""
        return self._z[:2].copy()

    @property
    def memory(self) -> ReversalMemory:
        """The hysteresis memory (direction and reversal stack), as plain floats."""
        return _memory_of(self._z, self.params.memory_depth)

    @property
    def energy_joule(self) -> float:
        """Joule energy delivered since reset, J."""
        return float(self._z[3])

    @property
    def energy_loss(self) -> float:
        """Heat lost to the surroundings since reset, J."""
        return float(self._z[4])

    @property
    def guard_latched(self) -> bool:
        """Whether the overheat guard currently holds the drive off."""
        return bool(self._z[2] > 0.5)
