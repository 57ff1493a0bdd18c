"""Safety supervisor between any controller and the drive.

One :class:`Supervisor` sits between a controller and the current drive of the SMA wire and
holds a few guarantees whatever the numerics upstream return:

* **sensor validation** (:meth:`Supervisor.check_measurement`): non-finite samples, ADC rails,
  readings outside a guard band, implausible rates, a stuck wiper while current flows, and a
  broken clock are rejected (the caller skips its estimator update for a rejected sample);
  ``disconnect_limit`` (≤ 3) consecutive disconnects or ``reject_limit`` consecutive
  rejections latch a FAULT; :meth:`Supervisor.rearm` is the only way out, and only once the
  sensor has been healthy for ``rearm_samples`` samples;
* **command conditioning** (:meth:`Supervisor.condition`) on every step: the result is always
  finite and within ``[0, u_max]``, increases are slew-limited, a thermal estimate derates and
  trips the current with an enforced cool-down, and the current is 0 while a FAULT is latched;
* a **freshness watchdog** (:meth:`Supervisor.command_at`, :meth:`Supervisor.expire`): no
  command older than ``max_age`` is held;
* a **mode state machine** NORMAL → FALLBACK (the caller reports the primary controller's
  health, with hysteresis on the way back) → FAULT, and the last applied command for bumpless
  transfer (:attr:`Supervisor.last_command`, to feed a PID's ``track``);
* an **event log** of :class:`SafetyEvent` and :class:`SafetyCounters`.

:func:`~smampc.safety.wrap` (:mod:`smampc.safety.supervised`) turns any controller
(``reset()``, ``step(y, w_future) -> u``, ``horizon``) into a supervised one with the same
protocol.

The per-step logic uses scalar floats and ``math`` only, with few branches, so that it can be
mirrored one-to-one in CasADi and C. One sample, in order::

    check = sup.check_measurement(y, t)     # skip the estimator update if not check.valid
    u = sup.condition(u_request, t)         # the current to apply until the next sample

The rules, one method each, by the failure they answer:

===================================================  =====================================
failure                                              rule
===================================================  =====================================
broken clock (non-finite or non-increasing time)     ``_clock_rule``, ``_thermal_rule``
NaN, ±Inf, ADC rails, outside the band, spikes       ``_sample_rule``
stuck value while current flows                      ``_stuck_rule``
position implausible for the heat put in             ``_plausibility_rule``
k consecutive / intermittent rejections              ``_record_sample``, ``_latch_rule``
wire overheating: estimate, trip and cool-down       ``_thermal_rule``, ``_trip_rule``
non-finite request                                   ``_request_rule``
clamp to [0, u_max], slew on increases, derating     ``_limit_rule``
stale command                                        :meth:`Supervisor.expire`
===================================================  =====================================

The slew rule
-------------
Let ``u_prev`` be the last applied command (0 after a watchdog expiry or a reset) and ``dt`` the
time since it was applied (0 when the clock is invalid). Then every result satisfies
``0 <= u <= u_max`` and ``u <= u_prev + slew · dt``. Decreases are never rate-limited, whatever
their origin (controller, derating, trip, fault, watchdog): less current can only cool the wire,
and protection must act at once — safety over smoothness.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace
from typing import Any

from smampc._lib.validation import check_range
from smampc.exceptions import SettingsTypeError
from smampc.safety.cooling import (
    CoolingBounds,
    CoolingEstimator,
    band_clamp,
    restart_hold,
)
from smampc.safety.protection import (
    Rule,
    exp_neg,
    plausibility_step,
    start_excess,
    start_temperature,
    trip_next,
)
from smampc.safety.settings import (
    SupervisorSettings,
)
from smampc.safety.types import (
    _REASON_COUNTER,
    EventKind,
    MeasurementCheck,
    Mode,
    Reason,
    SafetyCounters,
    SafetyEvent,
    _as_float,
)

__all__ = ["Supervisor"]


class Supervisor:
    """Sensor validation, command conditioning, thermal protection, watchdog and fallback.

    Parameters
    ----------
    settings : SupervisorSettings, optional
        Defaults to :meth:`SupervisorSettings.sma_default`.

    Notes
    -----
    State (all scalars, as in the C mirror): the mode; the measurement checker's last time,
    last accepted sample, consecutive-reject, consecutive-disconnect, healthy and stuck
    counters; the last applied command and its time; the time of the last finite request; the
    wire temperature estimate and the time it is integrated to; the trip latch; the primary
    health counters.

    The temperature estimate integrates the applied current exactly for piecewise-constant
    current (:meth:`ThermalModel.step`). The current applied at a call of :meth:`condition` is
    assumed held until the next call, unless :meth:`expire` (or :meth:`command_at`) zeroed it
    earlier — so a drive that does not honour the watchdog is still accounted for
    conservatively. The current limit is the smallest of the linear derating
    ``u_max · clip((t_trip − T)/(t_trip − t_derate), 0, 1)`` and the look-ahead bound
    :meth:`ThermalModel.max_current` over ``max_age`` (the longest a command can be held), so
    the estimate reaches ``t_trip`` only if a command is held longer than ``max_age`` or the
    clock jumps; the trip then cuts the current until the estimate is down to ``t_reenable``.

    With ``settings.cooling`` the thermal rules follow the online cooling estimate
    (:mod:`smampc.safety.cooling`, the rule the adaptive step graph runs): every accepted
    sample with a good clock and no latched FAULT feeds it (the current applied since the
    previous sample, the position), any other sample ends its in-band segment; the model in
    use is its worst case (the conservative prior until in-band data prove more), see
    :attr:`cooling`.
    """

    def __init__(self, settings: SupervisorSettings | None = None) -> None:
        if settings is None:
            settings = SupervisorSettings.sma_default()
        if not isinstance(settings, SupervisorSettings):
            raise SettingsTypeError(f"settings={settings!r} must be a SupervisorSettings instance")
        self._settings = settings
        self._events: deque[SafetyEvent] = deque(maxlen=settings.max_events)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(
        self,
        *,
        t: float | None = None,
        temperature: float | None = None,
        age: float = 0.0,
        history: tuple[float, float] | None = None,
    ) -> None:
        """Forget everything: NORMAL mode, wire estimate from the worst case unless told.

        Parameters
        ----------
        t : float, s, optional
            Time base: the drive is taken to have been at zero current since ``t``, so the
            first :meth:`condition` after it has a slew budget ``slew · (t1 − t)``. Without it
            the first command is 0 (no elapsed time to ramp over).
        temperature : float, °C, optional
            A measured or persisted wire temperature (e.g. from
            :func:`smampc.safety.decode_temperature_record`), ``age`` s old: the estimate
            starts there, cooled over the age at zero current.
        age : float, s
            Age of ``temperature`` (default 0).
        history : (current A, duration s), optional
            The command the drive has applied up to ``t`` (e.g. a known hold current,
            ``duration = inf``): the estimate starts at the worst case advanced over it, and
            the last command is that current (slew from there).

        Notes
        -----
        Without ``temperature`` or ``history`` the estimate starts at the worst case, the trip
        temperature (:func:`smampc.safety.start_temperature`): the wire may be as hot as the
        protection ever allowed (a restart right after a run at maximum demand), so the trip
        latch holds the current at 0 until the estimate has cooled to ``t_reenable``
        (≈ 1.4 s for the default model).
        """
        lim = self._settings.cooling
        self._cool = None if lim is None else CoolingEstimator(lim)
        self._t_cool = math.nan
        temp = start_temperature(self._model(), temperature=temperature, age=age,
                                 history=history)
        self._mode = Mode.NORMAL
        self._fault_reason = Reason.OK
        # measurement checker
        self._has_meas = False
        self._t_meas = 0.0
        self._has_ok = False
        self._y_ok = 0.0
        self._t_ok = 0.0
        self._n_reject = 0
        self._n_disconnect = 0
        self._n_healthy = 0
        # rejected (True) / accepted of the last window_samples samples (intermittent sensor)
        self._recent: deque[bool] = deque(maxlen=max(self._settings.sensor.window_samples, 1))
        self._has_stuck_ref = False
        self._stuck_ref = 0.0
        self._stuck_count = 0
        # plausibility rules (seconds, shared with the adaptive step graph)
        # the worst-case start's part of the estimate (K; start_excess), at _t_excess s
        self._excess = start_excess(self._model(), temperature=temperature, history=history)
        self._t_excess = math.nan if t is None else float(t)
        self._plaus: tuple[Any, Any, Any, Any] = (0.0, 0.0, math.nan, temp - self._excess)
        self._t_plaus = math.nan
        # command conditioning
        self._u = 0.0 if history is None else min(
            max(float(history[0]), 0.0), self._settings.command.u_max)
        self._has_t_cmd = t is not None
        self._t_cmd = 0.0 if t is None else check_range("t", t)
        self._has_req = False
        self._t_req = 0.0
        self._bad_run = False
        self._clock_run = False
        # thermal
        self._temp = temp
        self._t_thermal = self._t_cmd
        self._tripped = False  # a hot start trips (and logs it) at the first condition()
        self._derating = False
        # fallback
        self._n_fail = 0
        self._n_ok = 0
        self._t_now = self._t_cmd
        self._counters = SafetyCounters()
        self._events.clear()

    def _model(self) -> Any:
        """The thermal model in use: the cooling estimate's, else ``settings.thermal``."""
        return self._settings.thermal if self._cool is None else self._cool.model()

    @property
    def cooling(self) -> CoolingBounds | None:
        """The cooling estimate's bounds (``None`` without ``settings.cooling``)."""
        return None if self._cool is None else self._cool.bounds

    @property
    def settings(self) -> SupervisorSettings:
        """The settings (frozen)."""
        return self._settings

    @property
    def mode(self) -> Mode:
        """Current mode (NORMAL, FALLBACK or FAULT)."""
        return self._mode

    @property
    def fault_latched(self) -> bool:
        """Whether a sensor FAULT is latched."""
        return self._mode is Mode.FAULT

    @property
    def fault_reason(self) -> Reason:
        """Reason of the sample that latched the last FAULT (``Reason.OK`` if none)."""
        return self._fault_reason

    @property
    def tripped(self) -> bool:
        """Whether the thermal trip is active (cool-down in progress)."""
        return self._tripped

    @property
    def temperature(self) -> float:
        """Wire temperature estimate (°C) at :attr:`temperature_time`."""
        return self._temp

    @property
    def temperature_time(self) -> float:
        """Time (s) up to which the temperature estimate is integrated."""
        return self._t_thermal

    @property
    def last_command(self) -> float:
        """Last applied command (A), for bumpless transfer (a fallback's ``track``)."""
        return self._u

    @property
    def events(self) -> list[SafetyEvent]:
        """The event log, oldest first (at most ``settings.max_events`` entries)."""
        return list(self._events)

    @property
    def counters(self) -> SafetyCounters:
        """A copy of the counters."""
        return replace(self._counters)

    def _log(self, kind: EventKind, detail: str, action: str) -> None:
        if len(self._events) == self._events.maxlen:
            self._counters.events_dropped += 1
        self._events.append(SafetyEvent(self._t_now, kind, detail, action))

    # ------------------------------------------------------------ measurement
    def check_measurement(self, y: float, t: float) -> MeasurementCheck:
        """Validate one position sample.

        The rules of the reliability specification's "bad samples" row, in order (each a
        method below): the clock (:meth:`_clock_rule`), the sample on its own and against the
        last accepted one — non-finite, rail, guard band, rate (:meth:`_sample_rule`) — a
        stuck wiper while current flows (:meth:`_stuck_rule`), the plausibility of the
        position against the heat put in (:meth:`_plausibility_rule`); then the bookkeeping
        of accepted and rejected samples (:meth:`_record_sample`) and the FAULT latch
        (:meth:`_latch_rule`). The first rule that fails names the :class:`Reason` (the
        enum's order of precedence).

        Parameters
        ----------
        y : float, mm
            Measured position.
        t : float, s
            Sample time (must increase from sample to sample).

        Returns
        -------
        MeasurementCheck
            ``valid`` is False for a rejected sample: the caller must not use it (no estimator
            update, hold the command). ``fault`` is True while a FAULT is latched.
        """
        self._counters.measurements += 1
        yf = _as_float(y)
        tf = _as_float(t)
        time_ok = self._clock_rule(tf)
        reason = self._sample_rule(yf, tf, time_ok)
        clean = reason is Reason.OK
        stuck = clean and self._stuck_rule(yf)
        rule = self._plausibility_rule(yf, tf, clean) if time_ok else Rule.OK
        implausible = rule != Rule.OK
        if stuck:
            reason = Reason.STUCK
        elif clean and implausible:
            reason = Reason(int(Reason.HOT_AT_BOTTOM) + int(rule) - int(Rule.HOT_AT_BOTTOM))
        self._record_sample(reason, yf, tf, time_ok)
        latch = self._latch_rule(reason, implausible)
        if self._cool is not None and time_ok:  # frozen whenever a rule doubts the sample
            dt_c = tf - self._t_cool if math.isfinite(self._t_cool) else 0.0
            th = self._model()
            self._cool.update(self._u, yf, dt_c, trusted=reason is Reason.OK
                              and self._mode is not Mode.FAULT and dt_c > 0.0)
            self._t_cool = tf
            if self._cool.state[5] > 0.5:  # a trusted in-band position pins the temperature
                temp_now = th.step(self._temp, self._u, max(tf - self._t_thermal, 0.0))
                t_c, self._excess = band_clamp(self._cool.limits, self._cool.state, temp_now,
                                               self._excess)
                self._temp = float(t_c)
                self._t_thermal = max(self._t_thermal, tf)
                self._t_excess = tf
        return MeasurementCheck(reason is Reason.OK, reason, self._mode is Mode.FAULT, latch)

    def _clock_rule(self, tf: float) -> bool:
        """Rule "broken clock": a sample time must be finite and after the previous sample's.

        Advances the supervisor's notion of now (the time of logged events) on a good time.
        """
        time_ok = math.isfinite(tf) and (not self._has_meas or tf > self._t_meas)
        if time_ok:
            self._t_now = max(self._t_now, tf)
        return time_ok

    def _sample_rule(self, yf: float, tf: float, time_ok: bool) -> Reason:
        """Rules "NaN, ±Inf, ADC rails, guard band, spikes": the sample on its own.

        In order of precedence: non-finite (a disconnect), at or beyond an ADC rail (a
        disconnect), the clock (:meth:`_clock_rule`'s verdict), outside the guard band
        ``[y_min, y_max]``, faster than ``max_rate`` since the last accepted sample (plus
        ``rate_allowance``). Reads no state but the last accepted sample.
        """
        sl = self._settings.sensor
        if not math.isfinite(yf):
            return Reason.NON_FINITE
        if yf <= sl.rail_low or yf >= sl.rail_high:
            return Reason.RAIL
        if not time_ok:
            return Reason.TIME
        if yf < sl.y_min or yf > sl.y_max:
            return Reason.GUARD_BAND
        bound = sl.max_rate * (tf - self._t_ok) + sl.rate_allowance
        if self._has_ok and abs(yf - self._y_ok) > bound:
            return Reason.RATE
        return Reason.OK

    def _stuck_rule(self, yf: float) -> bool:
        """Rule "stuck value": ``stuck_samples`` samples within ``stuck_epsilon`` of the run's
        first value while the applied current exceeds ``stuck_current``.

        Runs on samples that passed :meth:`_sample_rule` only; a sample outside the run, or
        taken at low current, starts a new run.
        """
        sl = self._settings.sensor
        same = self._has_stuck_ref and abs(yf - self._stuck_ref) <= sl.stuck_epsilon
        if same and self._u > sl.stuck_current:
            self._stuck_count += 1
        else:
            self._has_stuck_ref = True
            self._stuck_ref = yf
            self._stuck_count = 1
        return sl.stuck_samples > 0 and self._stuck_count >= sl.stuck_samples

    def _plausibility_rule(self, yf: float, tf: float, clean: bool) -> Any:
        """Rule "position against the heat put in" (shared with the adaptive step graph).

        :func:`~smampc.safety.protection.plausibility_step` on the wire estimate at this
        sample (advanced with the current applied since the last command); ``clean`` says
        whether the sample passed :meth:`_sample_rule`. Runs on samples with a good clock
        only. Returns the rule code (``Rule.OK`` = 0 if none fired).
        """
        dt_p = tf - self._t_plaus if math.isfinite(self._t_plaus) else 0.0
        th = self._model()
        temp_now = th.step(self._temp, self._u, max(tf - self._t_thermal, 0.0))
        # the rules judge the heat put in, not the worst-case start (start_excess): the
        # excess decays as the estimate does
        if not math.isfinite(self._t_excess):
            self._t_excess = tf
        self._excess *= exp_neg(max(tf - self._t_excess, 0.0) * th.inv_tau)
        self._t_excess = tf
        self._plaus, rule = plausibility_step(
            self._settings.plausibility, self._plaus, yf, clean, temp_now - self._excess,
            self._u, dt_p)
        self._t_plaus = tf
        return rule

    def _record_sample(self, reason: Reason, yf: float, tf: float, time_ok: bool) -> None:
        """Bookkeeping: "a rejected sample changes no estimator state".

        An accepted sample becomes the reference of the rate rule and resets the rejection
        runs; a rejected one extends them (disconnects separately), is counted by reason and
        logged at the start of a run. The window of the intermittent-sensor rule records both.
        """
        c = self._counters
        if reason is Reason.OK:
            self._n_reject = 0
            self._n_disconnect = 0
            self._n_healthy += 1
            self._has_ok = True
            self._y_ok = yf
            self._t_ok = tf
        else:
            if self._n_reject == 0:
                self._log(
                    EventKind.SENSOR_REJECT,
                    f"y={yf!r} mm at t={tf!r} s rejected: {reason.name}",
                    "sample not to be used; command held",
                )
            self._n_reject += 1
            disconnect = reason in (Reason.NON_FINITE, Reason.RAIL)
            self._n_disconnect = self._n_disconnect + 1 if disconnect else 0
            self._n_healthy = 0
            c.rejected += 1
            name = _REASON_COUNTER[reason]
            setattr(c, name, getattr(c, name) + 1)
        if time_ok:
            self._has_meas = True
            self._t_meas = tf
        self._recent.append(reason is not Reason.OK)

    def _latch_rule(self, reason: Reason, implausible: bool) -> bool:
        """Rule "k consecutive rejections latch a fault that cuts current until re-armed".

        A FAULT latches on ``disconnect_limit`` consecutive disconnects (≤ 3: within 3
        samples of a disconnect), ``reject_limit`` consecutive rejections, ``window_rejects``
        rejections among the last ``window_samples`` (an intermittent sensor), or an
        implausible position (:meth:`_plausibility_rule`). Returns whether this sample
        latched it.
        """
        sl = self._settings.sensor
        intermittent = (sl.window_samples > 0 and len(self._recent) == sl.window_samples
                        and sum(self._recent) >= sl.window_rejects)
        latch = self._mode is not Mode.FAULT and (
            self._n_disconnect >= sl.disconnect_limit or self._n_reject >= sl.reject_limit
            or intermittent or implausible
        )
        if latch:
            self._mode = Mode.FAULT
            self._fault_reason = reason
            self._counters.faults += 1
            self._log(
                EventKind.FAULT_LATCHED,
                f"{self._n_reject} consecutive rejected samples "
                f"({self._n_disconnect} disconnects), {sum(self._recent)} of the last "
                f"{len(self._recent)}, last: {reason.name}",
                "FAULT latched: zero current until rearm()",
            )
        return latch

    def rearm(self) -> bool:
        """Leave a latched FAULT, if the sensor has been healthy for ``rearm_samples`` samples.

        Returns
        -------
        bool
            True if re-armed (mode NORMAL); False if no FAULT was latched or the sensor is not
            healthy yet (logged as ``REARM_REFUSED``).
        """
        if self._mode is not Mode.FAULT:
            return False
        need = self._settings.sensor.rearm_samples
        if self._n_healthy < need:
            self._counters.rearms_refused += 1
            self._log(
                EventKind.REARM_REFUSED,
                f"only {self._n_healthy} of {need} consecutive healthy samples",
                "FAULT stays latched",
            )
            return False
        self._mode = Mode.NORMAL
        self._n_reject = 0
        self._n_disconnect = 0
        self._recent.clear()
        self._n_fail = 0
        self._n_ok = 0
        self._counters.rearms += 1
        self._log(
            EventKind.REARMED,
            f"{self._n_healthy} consecutive healthy samples",
            "mode NORMAL; current enabled (slew-limited from 0)",
        )
        return True

    # --------------------------------------------------------------- fallback
    def report_primary_health(self, ok: bool, reason: str = "", *, t: float | None = None) -> Mode:
        """Report whether the primary controller produced a usable command this sample.

        ``failures_to_fallback`` consecutive unhealthy reports switch NORMAL → FALLBACK;
        ``recovery_samples`` consecutive healthy reports switch back. A latched FAULT is not
        affected.

        Parameters
        ----------
        ok : bool
            Primary healthy (model check passed, QP solved with a finite result, …).
        reason : str
            Why not, for the event log.
        t : float, s, optional
            Time of the report (default: the last time seen).

        Returns
        -------
        Mode
            The mode after the report: use the fallback controller while it is FALLBACK.
        """
        if t is not None and math.isfinite(_as_float(t)):
            self._t_now = max(self._t_now, float(t))
        fb = self._settings.fallback
        if bool(ok):
            self._n_fail = 0
            self._n_ok += 1
            if self._mode is Mode.FALLBACK and self._n_ok >= fb.recovery_samples:
                self._mode = Mode.NORMAL
                self._log(
                    EventKind.FALLBACK_LEFT,
                    f"primary healthy for {self._n_ok} samples",
                    "mode NORMAL: primary controller back in charge",
                )
        else:
            self._n_ok = 0
            self._n_fail += 1
            self._counters.primary_failures += 1
            if self._mode is Mode.NORMAL and self._n_fail >= fb.failures_to_fallback:
                self._mode = Mode.FALLBACK
                self._counters.fallbacks += 1
                self._log(
                    EventKind.FALLBACK_ENTERED,
                    f"primary unhealthy: {reason}" if reason else "primary unhealthy",
                    "mode FALLBACK: fallback controller in charge (bumpless)",
                )
        return self._mode

    # ---------------------------------------------------------------- command
    def condition(self, u_request: float, t: float) -> float:
        """Turn a requested current into a safe one, to be applied until the next sample.

        The stages, each a rule of the reliability specification (the wire-overheating,
        bad-request and clock rows): advance the thermal estimate to ``t`` with the current
        actually applied (:meth:`_thermal_rule`), the trip latch with enforced cool-down and
        the derating band (:meth:`_trip_rule`), the request — finite, or the last command held
        while fresh — clipped to ``[u_min, u_max]`` (:meth:`_request_rule`), then the limits:
        slew on increases, the thermal cap, zero while tripped or faulted
        (:meth:`_limit_rule`).

        Parameters
        ----------
        u_request : float, A
            What the controller asks for; any value (NaN, ±Inf, huge, negative) is accepted.
            A non-finite request holds the last applied command as long as the last finite
            request is at most ``max_age`` old, and gives 0 after that.
        t : float, s
            Time at which the result is applied. A non-finite time or one not after the
            previous command's is a clock fault: no slew budget (the result is at most the last
            command), and the temperature estimate is raised as if the last command had been
            held for ``max_age``.

        Returns
        -------
        float, A
            Finite, in ``[0, u_max]``, at most ``last_command + slew · dt``, at most the
            thermal limits, 0 while tripped or while a FAULT is latched.
        """
        self._counters.commands += 1
        tf = _as_float(t)
        time_ok = math.isfinite(tf) and (not self._has_t_cmd or tf > self._t_cmd)
        dt = self._thermal_rule(tf, time_ok)
        self._trip_rule()
        request = self._request_rule(u_request, tf, time_ok)
        u = self._limit_rule(request, dt)
        self._u = u
        if time_ok:
            self._has_t_cmd = True
            self._t_cmd = tf
        return u

    def _thermal_rule(self, tf: float, time_ok: bool) -> float:
        """Rule "lumped thermal estimate": advance it to ``tf`` with the current applied.

        With a good clock the estimate follows :meth:`ThermalModel.step` over the time since
        it was last integrated; a clock fault (non-finite time, or not after the previous
        command's) raises it as if the last command had been held for ``max_age`` and is
        logged at the start of a run. Returns the slew budget's elapsed time (s): the time
        since the last command, 0 for the first command without a time base or a clock fault.
        """
        th = self._model()
        if time_ok:
            dt = tf - self._t_cmd if self._has_t_cmd else 0.0
            if self._has_t_cmd:
                self._temp = th.step(self._temp, self._u, max(tf - self._t_thermal, 0.0))
            self._t_thermal = tf
            self._t_now = max(self._t_now, tf)
            self._clock_run = False
            return dt
        max_age = self._settings.watchdog.max_age
        self._temp = max(self._temp, th.step(self._temp, self._u, max_age))
        self._counters.clock_faults += 1
        if not self._clock_run:
            self._log(
                EventKind.CLOCK,
                f"command time t={tf!r} s is not after {self._t_cmd!r} s",
                "no increase; temperature estimate raised by a max_age hold",
            )
        self._clock_run = True
        return 0.0

    def _trip_rule(self) -> None:
        """Rule "cut-off with enforced cool-down": trip at ``t_trip``, re-enable at
        ``t_reenable`` (:func:`~smampc.safety.protection.trip_next`); log the derating band.
        """
        th = self._model()
        tripped = bool(trip_next(th, self._temp, self._tripped))
        if self._cool is not None and not tripped:  # the restart rule (cooling.restart_hold)
            gap = self._t_thermal - self._t_excess if math.isfinite(self._t_excess) else 0.0
            excess = self._excess * exp_neg(max(gap, 0.0) * th.inv_tau)
            tripped = bool(restart_hold(self._cool.limits, excess))
        if tripped and not self._tripped:
            self._tripped = True
            self._counters.trips += 1
            self._log(
                EventKind.THERMAL_TRIP,
                f"wire estimate {self._temp:.2f} °C >= t_trip {th.t_trip:g} °C",
                f"zero current until the estimate is <= {th.t_reenable:g} °C",
            )
        elif self._tripped and not tripped:
            self._tripped = False
            self._log(
                EventKind.THERMAL_REENABLE,
                f"wire estimate {self._temp:.2f} °C <= t_reenable {th.t_reenable:g} °C",
                "current enabled (slew-limited from 0)",
            )
        in_band = self._temp >= th.t_derate
        if in_band and not self._derating:
            self._log(
                EventKind.DERATING,
                f"wire estimate {self._temp:.2f} °C >= t_derate {th.t_derate:g} °C",
                "current limit reduced linearly toward 0 at t_trip",
            )
        self._derating = in_band

    def _request_rule(self, u_request: float, tf: float, time_ok: bool) -> float:
        """Rule "bad requests": a finite request, or the last command while it is fresh.

        A non-finite request holds the last applied command while the last finite request is
        at most ``max_age`` old, and gives 0 after that (logged at the start of a run). The
        result is clipped to ``[u_min, u_max]`` (A).
        """
        cmd = self._settings.command
        c = self._counters
        r = _as_float(u_request)
        if math.isfinite(r):
            if time_ok:
                self._has_req = True
                self._t_req = tf
            self._bad_run = False
        else:
            c.bad_requests += 1
            max_age = self._settings.watchdog.max_age
            fresh = time_ok and self._has_req and tf - self._t_req <= max_age
            if not self._bad_run:
                self._log(
                    EventKind.BAD_REQUEST,
                    f"non-finite request {r!r} A",
                    "holding the last command while fresh (max_age), then 0",
                )
            self._bad_run = True
            r = self._u if fresh else 0.0
        r_clip = min(max(r, cmd.u_min), cmd.u_max)
        if r_clip != r:
            c.clipped += 1
        return r_clip

    def _limit_rule(self, request: float, dt: float) -> float:
        """Rule "hard clamp 0 … I_max, slew limit, derating": the current to apply (A).

        ``min(request, u_prev + slew · dt, thermal cap)`` (the cap: linear derating and the
        look-ahead bound over ``max_age``, :meth:`ThermalModel.current_cap`), at least 0, and
        0 while tripped or while a FAULT is latched. Decreases are never rate-limited.
        """
        cmd = self._settings.command
        c = self._counters
        slew_cap = self._u + cmd.slew * dt
        thermal_cap = self._model().current_cap(
            self._temp, cmd.u_max, self._settings.watchdog.max_age)
        enabled = not self._tripped and self._mode is not Mode.FAULT
        u = min(request, slew_cap, thermal_cap)
        u = max(u, 0.0) if enabled else 0.0
        if slew_cap < request and slew_cap <= thermal_cap:
            c.slew_limited += 1
        if thermal_cap < request and thermal_cap < slew_cap:
            c.derated += 1
        c.tripped_samples += self._tripped
        c.fault_samples += self._mode is Mode.FAULT
        return u

    def __call__(self, u_request: float, y: float, t: float) -> float:
        """Post-filter form ``supervisor(u, y, t) -> u`` (the hook of ``simulate_closed_loop``).

        Checks ``y`` and conditions ``u_request``; for a rejected sample (or a latched FAULT)
        the request is replaced by the last applied command (held, then conditioned). The
        controller has already seen ``y`` here; :func:`wrap` keeps rejected samples away from
        it and is preferred.

        Parameters
        ----------
        u_request : float, A
            The controller's command (any value).
        y : float, mm
            The measurement of this sample.
        t : float, s
            The sample time.

        Returns
        -------
        float, A
            The conditioned command (:meth:`condition`).
        """
        check = self.check_measurement(y, t)
        return self.condition(u_request if check.usable else self._u, t)

    # --------------------------------------------------------------- watchdog
    def expire(self, t: float) -> bool:
        """Zero the held command if it is older than ``max_age`` at time ``t``.

        The temperature estimate is integrated with the old command up to the moment it
        expired, and with 0 from then on. A non-finite ``t`` or one before the command's time
        cannot prove freshness and expires the command.

        Parameters
        ----------
        t : float, s
            The drive's time now.

        Returns
        -------
        bool
            True if a non-zero command expired now.
        """
        max_age = self._settings.watchdog.max_age
        tf = _as_float(t)
        fresh = math.isfinite(tf) and self._has_t_cmd and 0.0 <= tf - self._t_cmd <= max_age
        if fresh or self._u == 0.0:
            return False
        th = self._model()
        t_end = self._t_cmd + max_age
        self._temp = th.step(self._temp, self._u, max(t_end - self._t_thermal, 0.0))
        self._t_thermal = max(self._t_thermal, t_end)
        self._counters.watchdog_expiries += 1
        self._log(
            EventKind.WATCHDOG_EXPIRED,
            f"command {self._u:.4g} A from t={self._t_cmd:g} s is older than {max_age:g} s "
            f"at t={tf!r} s",
            "command set to 0",
        )
        self._u = 0.0
        return True

    def command_at(self, t: float) -> float:
        """The command the drive should apply at time ``t`` (A): the last one, or 0 if stale.

        For the drive's (faster) loop in real-time use; calls :meth:`expire`.

        Parameters
        ----------
        t : float, s
            The drive's time now.

        Returns
        -------
        float, A
            The command to apply.
        """
        self.expire(t)
        return self._u
