"""Load a compiled controller with ctypes and drive it like the Python controller."""

from __future__ import annotations

import ctypes
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.validation import check_array
from smampc.codegen._manifest import Manifest, limit_to_real
from smampc.exceptions import ControllerStatusError

__all__ = ["EVENT_KINDS", "CompiledController", "ControllerStatusError"]

#: ``smampc_event_kind`` codes of smampc.h → the names :meth:`CompiledController.events` uses
EVENT_KINDS = {
    1: "measurement_rejected",
    2: "fault_latched",
    3: "fault_cleared",
    4: "model_rejected",
    5: "qp_fallback",
    6: "command_limited",
    7: "nonfinite",
    8: "core_error",
}

_STATUS = {
    0: "SMAMPC_OK",
    1: "SMAMPC_E_NULL",
    2: "SMAMPC_E_CONFIG",
    3: "SMAMPC_E_NONFINITE",
    4: "SMAMPC_E_CORE",
    5: "SMAMPC_E_RANGE",
    6: "SMAMPC_E_STATE",
    7: "SMAMPC_E_CHECKSUM",
}


def _load_manifest(path: Path) -> Manifest:
    data = json.loads(path.read_text())
    return Manifest.from_dict(data, nx=int(data["NX"]), np_=int(data["NP"]),
                              nd=int(data["ND"]), nw=int(data["NW"]))


class CompiledController:
    """The generated C controller, loaded from ``libsmampc.so`` with ctypes.

    It has the ``reset()`` / ``step(y, w_future) -> u`` protocol of the Python controllers, so
    the closed-loop harness can run it in place of :class:`~smampc.AdaptiveGpc`. The C state
    lives in a buffer owned by this object; :attr:`x`, :attr:`diag` and :attr:`p` copy it out.

    Parameters
    ----------
    library : path
        The shared library built by :func:`~smampc.codegen.build_host`.
    manifest : Manifest or path, optional
        Its manifest (default: ``smampc_manifest.json`` next to the library, else in
        ``source_dir``).
    source_dir : path, optional
        The generated directory (where ``smampc_manifest.json`` is).
    p : array_like, shape (NP,), optional
        Run-time parameters (default: the manifest's ``p0``).
    x0 : array_like, shape (NX,), optional
        Initial state (default: the manifest's ``x0``).
    start_history : (current A, duration s), optional
        What :meth:`reset` declares after ``smampc_init`` (``smampc_set_history``), as
        :meth:`smampc.adaptive.AdaptiveGpc.reset`'s ``history``: e.g. ``(0.0, inf)``, a wire
        that has been unpowered (the cold boot the caller vouches for). Default ``None``:
        ``smampc_init``'s worst-case start.

    Raises
    ------
    ValueError
        If the library's sizes disagree with the manifest, or ``p``/``x0`` are invalid.
    """

    def __init__(
        self,
        library: str | os.PathLike[str],
        manifest: Manifest | str | os.PathLike[str] | None = None,
        *,
        source_dir: str | os.PathLike[str] | None = None,
        p: ArrayLike | None = None,
        x0: ArrayLike | None = None,
        start_history: tuple[float, float] | None = None,
    ) -> None:
        self.start_history = start_history
        lib_path = Path(library).resolve()
        if isinstance(manifest, Manifest):
            m = manifest
        else:
            if manifest is None:
                cands = [lib_path.parent / "smampc_manifest.json"]
                if source_dir is not None:
                    cands.insert(0, Path(source_dir) / "smampc_manifest.json")
                found = [c for c in cands if c.is_file()]
                if not found:
                    raise ValueError(f"no smampc_manifest.json in {[str(c) for c in cands]}")
                manifest = found[0]
            m = _load_manifest(Path(manifest))
        self.manifest = m
        self.library_path = lib_path
        self._lib = ctypes.CDLL(str(lib_path))
        self._bind()
        real_size = self._lib.smampc_real_size()
        self._real: Any = ctypes.c_double if real_size == 8 else ctypes.c_float
        self.dtype = np.float64 if real_size == 8 else np.float32
        expected = 8 if m.precision == "double" else 4
        if real_size != expected:
            raise ValueError(
                f"library has {real_size}-byte reals; the manifest says {m.precision!r}"
            )
        self._event_t = type("smampc_event", (ctypes.Structure,), {
            "_fields_": [("step", ctypes.c_ulong), ("kind", ctypes.c_int),
                         ("value", self._real)]})
        if ctypes.sizeof(self._event_t) != self._lib.smampc_event_size():
            raise ValueError("smampc_event layout differs between the library and ctypes")
        self.event_log_size = int(self._lib.smampc_event_log_size())
        sizes = [ctypes.c_int() for _ in range(4)]
        self._lib.smampc_sizes(*(ctypes.byref(s) for s in sizes))
        got = tuple(s.value for s in sizes)
        if got != (m.nx, m.nw, m.np_, m.nd):
            raise ValueError(f"library sizes (NX, NW, NP, ND) = {got}; manifest has "
                             f"{(m.nx, m.nw, m.np_, m.nd)}")
        # 8-byte aligned buffers owned by Python
        self._state = (ctypes.c_double * (self._lib.smampc_state_size() // 8 + 1))()
        self._state_addr = ctypes.addressof(self._state)
        self._config = (ctypes.c_double * (self._lib.smampc_config_size() // 8 + 1))()
        self._w = np.zeros(max(m.nw, 1))
        self._p = m.p0.copy() if p is None else self._checked("p", p, m.np_)
        self._x0 = m.x0.copy() if x0 is None else self._checked("x0", x0, m.nx)
        self.reset()

    # ------------------------------------------------------------------ ctypes plumbing
    def _bind(self) -> None:
        lib = self._lib
        vp = ctypes.c_void_p
        lib.smampc_state_size.restype = ctypes.c_size_t
        lib.smampc_config_size.restype = ctypes.c_size_t
        lib.smampc_real_size.restype = ctypes.c_int
        lib.smampc_sizes.restype = ctypes.c_int
        lib.smampc_config_default.argtypes = [vp]
        lib.smampc_config_default.restype = None
        lib.smampc_init.argtypes = [vp, vp]
        lib.smampc_init.restype = ctypes.c_int
        lib.smampc_step.argtypes = [vp, ctypes.c_double, vp]
        lib.smampc_step.restype = ctypes.c_double
        lib.smampc_step_dt.argtypes = [vp, ctypes.c_double, vp, ctypes.c_double]
        lib.smampc_step_dt.restype = ctypes.c_double
        lib.smampc_set_temperature.argtypes = [vp, ctypes.c_double, ctypes.c_double]
        lib.smampc_set_temperature.restype = ctypes.c_int
        lib.smampc_set_history.argtypes = [vp, ctypes.c_double, ctypes.c_double]
        lib.smampc_set_history.restype = ctypes.c_int
        lib.smampc_thermal_save.argtypes = [vp, ctypes.c_double, vp]
        lib.smampc_thermal_save.restype = ctypes.c_int
        lib.smampc_thermal_restore.argtypes = [vp, vp, ctypes.c_double, ctypes.c_double]
        lib.smampc_thermal_restore.restype = ctypes.c_int
        for name in ("smampc_x", "smampc_diag", "smampc_p"):
            getattr(lib, name).argtypes = [vp]
            getattr(lib, name).restype = vp
        lib.smampc_set_x.argtypes = [vp, vp]
        lib.smampc_set_x.restype = ctypes.c_int
        lib.smampc_check_x.argtypes = [vp, vp]
        lib.smampc_check_x.restype = ctypes.c_int
        lib.smampc_restore_x.argtypes = [vp, vp, ctypes.c_uint32]
        lib.smampc_restore_x.restype = ctypes.c_int
        lib.smampc_x_crc32.argtypes = [vp]
        lib.smampc_x_crc32.restype = ctypes.c_uint32
        lib.smampc_set_p.argtypes = [vp, vp]
        lib.smampc_set_p.restype = ctypes.c_int
        lib.smampc_status.argtypes = [vp]
        lib.smampc_status.restype = ctypes.c_int
        lib.smampc_rearm.argtypes = [vp]
        lib.smampc_rearm.restype = ctypes.c_int
        lib.smampc_event_count.argtypes = [vp]
        lib.smampc_event_count.restype = ctypes.c_ulong
        lib.smampc_event_get.argtypes = [vp, ctypes.c_ulong, vp]
        lib.smampc_event_get.restype = ctypes.c_int
        lib.smampc_event_log_size.restype = ctypes.c_int
        lib.smampc_event_size.restype = ctypes.c_size_t
        self._step_fn = lib.smampc_step

    @staticmethod
    def _checked(name: str, value: ArrayLike, n: int) -> NDArray[np.float64]:
        arr = check_array(name, value)
        if arr.shape != (n,):
            raise ValueError(f"{name} has {arr.shape[0]} values; {n} expected")
        return arr

    def _to_real(self, v: float) -> float:
        """``v`` for the build's type: in a float build a finite value beyond the single range
        (e.g. 1e300 as "no limit") saturates to ±FLT_MAX instead of overflowing to ±inf."""
        v = float(v)
        if self.dtype == np.float32 and math.isfinite(v):
            big = float(np.finfo(np.float32).max)
            v = min(max(v, -big), big)
        return v

    def _limit(self, i: int, v: float) -> float:
        """Parameter ``i`` for the build's type; in a float build the current limits round
        toward their safe side (u_max down, u_min up: :func:`limit_to_real`), so a command
        clamped in float never exceeds the limit given in double."""
        name = next((sl.name for sl in self.manifest.p if sl.offset == i and sl.size == 1), "")
        if name in ("u_max", "u_min"):
            return limit_to_real(float(v), self.manifest.precision, -1 if name == "u_max" else 1)
        return self._to_real(v)

    def _read(self, fn: Any, n: int) -> NDArray[Any]:
        ptr = fn(ctypes.addressof(self._state))
        arr = (self._real * n).from_address(ptr)
        return np.array(arr, dtype=self.dtype)

    # ------------------------------------------------------------------ protocol
    def reset(self, *, history: tuple[float, float] | None = None) -> None:
        """Re-initialise the C state from ``p`` and ``x0`` (``smampc_init``).

        Parameters
        ----------
        history : (current A, duration s), optional
            Declared after ``smampc_init`` with ``smampc_set_history`` (default: the
            constructor's ``start_history``; both ``None``: the worst-case start).

        Raises
        ------
        ControllerStatusError
            If ``smampc_init`` rejects the configuration, or ``smampc_set_history`` the
            history.
        """
        m = self.manifest
        cfg = ctypes.addressof(self._config)
        real_arr = self._real * (max(m.np_, 1) + m.nx)
        view = real_arr.from_address(cfg)
        pad = max(m.np_, 1)
        for i, v in enumerate(self._p):
            view[i] = self._limit(i, v)
        for i, v in enumerate(self._x0):
            view[pad + i] = self._to_real(v)
        rc = self._lib.smampc_init(ctypes.addressof(self._state), cfg)
        if rc != 0:
            raise ControllerStatusError(f"smampc_init returned {_STATUS.get(rc, rc)}")
        # a new buffer: the last preview may be the caller's own array (step keeps a reference)
        self._w = np.zeros(max(m.nw, 1))
        start = self.start_history if history is None else history
        if start is not None:
            self.set_history(*start)

    def step(self, y: float, w_future: ArrayLike | None = None, dt: float | None = None
             ) -> float:
        """One sample: measured position ``y`` (mm; any float, NaN included) → command (A).

        ``dt`` (s), the measured elapsed time since the previous sample, calls
        ``smampc_step_dt``; ``None`` calls ``smampc_step`` (the nominal period).

        Parameters
        ----------
        y : float
            Measurement in mm. Not validated here: rejecting bad samples is the C's job.
        w_future : array_like, shape (NW,), optional
            Reference preview in mm as the step Function expects it (the harness passes
            ``r(t) … r(t + NW − 1)``); None reuses the previous preview.
        dt : float, optional
            s; the measured time since the previous sample (``smampc_step_dt``); None: the
            nominal period (``smampc_step``).

        Returns
        -------
        float
            The command, A, within the limits of the parameters in use (0 A after a latched
            fault).

        Raises
        ------
        ValueError
            If ``w_future`` does not have shape (NW,).
        """
        ptr: int | None = None
        if w_future is not None:
            w = w_future
            if not (isinstance(w, np.ndarray) and w.dtype == np.float64
                    and w.flags.c_contiguous):
                w = np.ascontiguousarray(w_future, dtype=np.float64)
            if w.shape != (self.manifest.nw,):
                raise ValueError(f"w_future has shape {w.shape}; ({self.manifest.nw},) expected")
            self._w = w  # keeps the buffer alive during the call
            ptr = w.ctypes.data
        if dt is not None:
            return float(self._lib.smampc_step_dt(self._state_addr, float(y), ptr, float(dt)))
        return float(self._step_fn(self._state_addr, float(y), ptr))

    def set_temperature(self, temperature: float, age: float = 0.0) -> None:
        """``smampc_set_temperature``: start the thermal estimate from a known temperature.

        Parameters
        ----------
        temperature : float
            The wire's temperature, °C.
        age : float
            s; how long ago it was known.

        Raises
        ------
        ControllerStatusError
            If the C refuses it (``SMAMPC_E_CONFIG``): a temperature outside
            (−273.15, 1000) °C, a negative or NaN age, or no thermal estimate in the build.
        """
        rc = self._lib.smampc_set_temperature(self._state_addr, float(temperature), float(age))
        if rc != 0:
            raise ControllerStatusError(f"smampc_set_temperature returned {_STATUS.get(rc, rc)}")

    def set_history(self, current: float, duration: float) -> None:
        """``smampc_set_history``: start the thermal estimate from the command history.

        Parameters
        ----------
        current : float
            A, held for ``duration``; in [0, SMAMPC_U_DRIVE_MAX].
        duration : float
            s, up to now (``inf``: the steady state); ``(0.0, off_s)`` is a cold boot after
            at least ``off_s`` s with the drive off.

        Raises
        ------
        ControllerStatusError
            If the C refuses it (``SMAMPC_E_CONFIG``): a current out of range, a negative or
            NaN duration, or no thermal estimate in the build.

        See Also
        --------
        smampc.adaptive.AdaptiveGpc.reset : ``history=(current, duration)``, the same start.
        """
        rc = self._lib.smampc_set_history(self._state_addr, float(current), float(duration))
        if rc != 0:
            raise ControllerStatusError(f"smampc_set_history returned {_STATUS.get(rc, rc)}")

    def thermal_save(self, now: float) -> bytes:
        """``smampc_thermal_save``: the thermal estimate as a record to persist.

        Parameters
        ----------
        now : float
            s; the time the record is valid at (the caller's clock).

        Returns
        -------
        bytes
            The 28-byte record (see smampc.h).

        Raises
        ------
        ControllerStatusError
            If the build has no thermal estimate.
        """
        buf = (ctypes.c_ubyte * 28)()
        rc = self._lib.smampc_thermal_save(self._state_addr, float(now), ctypes.addressof(buf))
        if rc != 0:
            raise ControllerStatusError(f"smampc_thermal_save returned {_STATUS.get(rc, rc)}")
        return bytes(buf)

    def thermal_restore(self, record: bytes, now: float, max_age: float) -> bool:
        """``smampc_thermal_restore``: the thermal estimate from a persisted record.

        Parameters
        ----------
        record : bytes
            A 28-byte record from :meth:`thermal_save`.
        now : float
            s; the present time on the clock the record was saved with.
        max_age : float
            s; an older record is refused.

        Returns
        -------
        bool
            True when restored; False when the record is refused (wrong length, magic,
            version or CRC-32, a temperature out of range, older than ``max_age`` or from
            the future; the estimate is unchanged then).
        """
        if len(record) != 28:
            return False
        buf = (ctypes.c_ubyte * 28).from_buffer_copy(record)
        rc = self._lib.smampc_thermal_restore(self._state_addr, ctypes.addressof(buf),
                                              float(now), float(max_age))
        return rc == 0

    @property
    def horizon(self) -> int:
        """Preview samples beyond t (``NW − 1``), the harness's ``Controller.horizon``."""
        return max(self.manifest.nw - 1, 0)

    @property
    def info(self) -> dict[str, float]:
        """Scalar diagnostics of the last step by manifest name (the harness logs them)."""
        d = self.diag
        return {s.name: float(d[s.offset]) for s in self.manifest.diag if s.size == 1}

    # ------------------------------------------------------------------ state access
    @property
    def x(self) -> NDArray[Any]:
        """Copy of the C state x, shape (NX,), in the build's precision."""
        return self._read(self._lib.smampc_x, self.manifest.nx)

    def set_x(self, x: ArrayLike) -> None:
        """Overwrite the C state (``smampc_set_x``).

        Parameters
        ----------
        x : array_like, shape (NX,)
            The state, finite and inside the physical ranges.

        Raises
        ------
        ValueError
            If ``x`` is not finite or has the wrong length.
        ControllerStatusError
            If ``smampc_set_x`` refuses it (``SMAMPC_E_STATE``, naming the entry).
        """
        arr = np.ascontiguousarray(self._checked("x", x, self.manifest.nx), dtype=self.dtype)
        rc = self._lib.smampc_set_x(ctypes.addressof(self._state), arr.ctypes.data)
        if rc != 0:
            raise ControllerStatusError(
                f"smampc_set_x returned {_STATUS.get(rc, rc)}{self._which(arr)}")

    def _which(self, arr: NDArray[Any]) -> str:
        """``" for x[name][i]=value"`` of the first entry ``smampc_check_x`` refuses."""
        i = int(self._lib.smampc_check_x(ctypes.addressof(self._state), arr.ctypes.data))
        for sl in self.manifest.x:
            if sl.offset <= i < sl.offset + sl.size:
                return f" for x[{sl.name!r}][{i - sl.offset}]={float(arr[i])!r}"
        return ""

    def x_crc32(self, x: ArrayLike | None = None) -> int:
        """``smampc_x_crc32``: the checksum of a state record.

        Parameters
        ----------
        x : array_like, shape (NX,), optional
            A state; default: the current one.

        Returns
        -------
        int
            Its CRC-32 (as :meth:`restore_x` checks it).
        """
        arr = self.x if x is None else np.ascontiguousarray(
            self._checked("x", x, self.manifest.nx), dtype=self.dtype)
        return int(self._lib.smampc_x_crc32(arr.ctypes.data))

    def restore_x(self, x: ArrayLike, crc: int) -> None:
        """State restored from non-volatile memory (``smampc_restore_x``).

        Parameters
        ----------
        x : array_like, shape (NX,)
            The saved state.
        crc : int
            Its CRC-32 (:meth:`x_crc32` at the time it was saved).

        Raises
        ------
        ValueError
            If ``x`` is not finite or has the wrong length.
        ControllerStatusError
            If the checksum does not match (``SMAMPC_E_CHECKSUM``) or the state is refused as
            by :meth:`set_x`.
        """
        arr = np.ascontiguousarray(self._checked("x", x, self.manifest.nx), dtype=self.dtype)
        rc = self._lib.smampc_restore_x(ctypes.addressof(self._state), arr.ctypes.data,
                                        int(crc) & 0xFFFFFFFF)
        if rc != 0:
            raise ControllerStatusError(f"smampc_restore_x returned {_STATUS.get(rc, rc)}")

    def set_p(self, p: ArrayLike) -> None:
        """Replace the run-time parameters now and for later :meth:`reset` calls.

        Parameters
        ----------
        p : array_like, shape (NP,)
            The parameters in the manifest's layout (limits in A, mm, s).

        Raises
        ------
        ValueError
            If ``p`` is not finite or has the wrong length.
        ControllerStatusError
            If ``smampc_set_p`` rejects it: inconsistent limits (it needs
            0 ≤ u_min < u_max, du_max > 0, y_min < y_max where the manifest has them).
        """
        arr = self._checked("p", p, self.manifest.np_)
        buf = np.ascontiguousarray([self._limit(i, v) for i, v in enumerate(arr)],
                                   dtype=self.dtype)
        rc = self._lib.smampc_set_p(ctypes.addressof(self._state), buf.ctypes.data)
        if rc != 0:
            named = ", ".join(f"{sl.name}={float(arr[sl.offset])!r}"
                              for sl in self.manifest.p if sl.size == 1)
            raise ControllerStatusError(
                f"smampc_set_p returned {_STATUS.get(rc, rc)} for {named}: it needs "
                "0 <= u_min < u_max, du_max > 0, y_min < y_max and dt > 0"
            )
        self._p = arr

    @property
    def diag(self) -> NDArray[Any]:
        """Copy of the last step's diagnostics, shape (ND,)."""
        return self._read(self._lib.smampc_diag, self.manifest.nd)

    @property
    def p(self) -> NDArray[Any]:
        """Copy of the run-time parameters in use, shape (NP,)."""
        return self._read(self._lib.smampc_p, self.manifest.np_)

    @property
    def status(self) -> int:
        """``smampc_status``: 0 (SMAMPC_OK) or an SMAMPC_E_* code of the last call."""
        return int(self._lib.smampc_status(ctypes.addressof(self._state)))

    # ------------------------------------------------------------------ event log
    def rearm(self) -> None:
        """Clear a latched sensor fault (``smampc_rearm``; :meth:`AdaptiveGpc.rearm`).

        Raises
        ------
        ControllerStatusError
            If the build's state has no fault flag.
        """
        rc = self._lib.smampc_rearm(self._state_addr)
        if rc != 0:
            raise ControllerStatusError(f"smampc_rearm returned {_STATUS.get(rc, rc)}")

    @property
    def event_count(self) -> int:
        """Events recorded since the last :meth:`reset` (``smampc_event_count``), including
        those the ring (:attr:`event_log_size` entries) no longer retains."""
        return int(self._lib.smampc_event_count(self._state_addr))

    def events(self) -> list[tuple[int, str, float]]:
        """The retained events of the C log, oldest first (``smampc_event_get``).

        Returns
        -------
        list of (step, kind, value)
            ``step``: 0-based index of the committed sample the event belongs to; ``kind``: a
            name of :data:`EVENT_KINDS`; ``value``: the kind's value (y in mm for rejections
            and latches, u_request in A for a limited command, the DC gain in mm/A for a
            rejected model, the fallback level for ``qp_fallback``; see smampc.h).
        """
        kept = min(self.event_count, self.event_log_size)
        ev = self._event_t()
        out: list[tuple[int, str, float]] = []
        for i in range(kept):
            rc = self._lib.smampc_event_get(self._state_addr, i, ctypes.byref(ev))
            if rc != 0:
                raise ControllerStatusError(f"smampc_event_get returned {_STATUS.get(rc, rc)}")
            out.append((int(ev.step), EVENT_KINDS.get(int(ev.kind), str(ev.kind)),
                        float(ev.value)))
        return out

    def get(self, vector: str, name: str) -> NDArray[Any]:
        """A named slice of the state, the parameters or the diagnostics.

        Parameters
        ----------
        vector : {"x", "p", "diag"}
            Which vector.
        name : str
            A slice name of that vector in the manifest.

        Returns
        -------
        ndarray
            A copy of the slice's values.

        Raises
        ------
        ValueError
            If ``vector`` is not one of the three.
        KeyError
            If the manifest has no such slice.
        """
        sl = self.manifest.slice_of(vector, name)
        return {"x": self.x, "p": self.p, "diag": self.diag}[vector][sl]

    def __repr__(self) -> str:
        m = self.manifest
        return (f"CompiledController({str(self.library_path)!r}, {m.precision}, NX={m.nx}, "
                f"NW={m.nw}, NP={m.np_}, ND={m.nd})")

