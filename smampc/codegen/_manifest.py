"""The manifest: what the generated C needs to know about a step Function besides its graph.

A manifest names the slices of the flat state ``x``, the run-time parameters ``p`` and the
diagnostics ``diag`` of the step Function

    ``smampc_step(x[NX], y, w[NW], p[NP]) -> (u, x_next[NX], diag[ND])``

and carries the initial state ``x0`` and the default parameters ``p0``. It is the single
description the C header, the defaults table and the Python loader are generated from
(acados's pipeline: description → CasADi functions → manifest → templates → build → load).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from smampc._lib.validation import check_array, check_int

__all__ = ["Manifest", "Slice"]

_IDENT = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
PRECISIONS = ("double", "float")


@dataclass(frozen=True)
class Slice:
    """A named contiguous part of a flat vector (``x``, ``p`` or ``diag``).

    Parameters
    ----------
    name : str
        C identifier (letters, digits, ``_``; starts with a letter). It becomes the
        ``SMAMPC_<VECTOR>_<NAME>_OFFSET`` / ``_SIZE`` macros of the header, upper-cased.
    offset : int
        First element, ≥ 0.
    size : int
        Number of elements, ≥ 1.
    """

    name: str
    offset: int
    size: int

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _IDENT.match(self.name):
            raise ValueError(
                f"name={self.name!r} must be a C identifier matching [A-Za-z][A-Za-z0-9_]*"
            )
        check_int("offset", self.offset, 0)
        check_int("size", self.size, 1)

    @property
    def stop(self) -> int:
        """One past the last element."""
        return self.offset + self.size

    def to_dict(self) -> dict[str, Any]:
        """The JSON form of the slice.

        Returns
        -------
        dict
            ``{"name": str, "offset": int, "size": int}``.
        """
        return {"name": self.name, "offset": self.offset, "size": self.size}


def _slices(vector: str, raw: Any, length: int) -> tuple[Slice, ...]:
    """Validate a list of slices of a vector of ``length`` elements (disjoint, in bounds)."""
    if not isinstance(raw, Sequence) or isinstance(raw, (str, bytes)):
        raise TypeError(f"manifest[{vector!r}] must be a list of slices, got {raw!r}")
    out: list[Slice] = []
    for item in raw:
        if isinstance(item, Slice):
            out.append(item)
        elif isinstance(item, Mapping):
            try:
                out.append(Slice(str(item["name"]), item["offset"], item["size"]))
            except KeyError as exc:
                raise ValueError(
                    f"manifest[{vector!r}] entry {item!r} lacks key {exc.args[0]!r}"
                ) from exc
        else:
            raise TypeError(f"manifest[{vector!r}] entry {item!r} must be a mapping")
    names = [s.name.lower() for s in out]
    if len(set(names)) != len(names):
        raise ValueError(f"manifest[{vector!r}] has duplicate slice names {names}")
    taken = np.zeros(length, dtype=bool)
    for s in out:
        if s.stop > length:
            raise ValueError(
                f"manifest[{vector!r}] slice {s.name!r} [{s.offset}, {s.stop}) is outside "
                f"the allowed range [0, {length}) of {vector}"
            )
        if taken[s.offset : s.stop].any():
            raise ValueError(f"manifest[{vector!r}] slice {s.name!r} overlaps another slice")
        taken[s.offset : s.stop] = True
    return tuple(out)


@dataclass(frozen=True, eq=False)
class Manifest:
    """Validated description of a step Function's vectors.

    Parameters
    ----------
    nx, nw, np\\_, nd : int
        Sizes of ``x``, ``w``, ``p`` and ``diag`` (``np_`` avoids shadowing numpy's ``np``).
    x, p, diag : tuple of Slice
        Named, disjoint slices of those vectors (they need not cover every element).
    x0 : ndarray, shape (nx,)
        Initial controller state written by ``smampc_init``.
    p0 : ndarray, shape ``(np_,)``
        Default run-time parameters (``smampc_config_default``).
    precision : {"double", "float"}
        C floating type of the generated code.
    smampc_version : str
        Version of the package that produced the step Function.
    extra : dict
        Any further JSON-serialisable keys of the source dict, kept verbatim.
    """

    nx: int
    nw: int
    np_: int
    nd: int
    x: tuple[Slice, ...]
    p: tuple[Slice, ...]
    diag: tuple[Slice, ...]
    x0: np.ndarray
    p0: np.ndarray
    precision: str = "double"
    smampc_version: str = ""
    extra: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        for name, value, lo in (("nx", self.nx, 1), ("nw", self.nw, 0), ("np", self.np_, 0),
                                ("nd", self.nd, 0)):
            check_int(name, value, lo)
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision={self.precision!r} must be one of {PRECISIONS}")
        x0 = check_array("x0", self.x0)
        p0 = check_array("p0", self.p0)
        if x0.shape != (self.nx,):
            raise ValueError(f"x0 has {x0.shape[0]} values; NX = {self.nx} expected")
        if p0.shape != (self.np_,):
            raise ValueError(f"p0 has {p0.shape[0]} values; NP = {self.np_} expected")
        x0.setflags(write=False)
        p0.setflags(write=False)
        object.__setattr__(self, "x0", x0)
        object.__setattr__(self, "p0", p0)
        object.__setattr__(self, "x", _slices("x", self.x, self.nx))
        object.__setattr__(self, "p", _slices("p", self.p, self.np_))
        object.__setattr__(self, "diag", _slices("diag", self.diag, self.nd))
        if self.extra is not None:
            json.dumps(dict(self.extra), allow_nan=False)  # must serialise

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dict(
        cls, data: Mapping[str, Any], *, nx: int, np_: int, nd: int, nw: int | None = None
    ) -> Manifest:
        """Build from the JSON-style dict of the contract, sizes taken from the Function.

        Parameters
        ----------
        data : mapping
            ``{"x": [...], "p": [...], "diag": [...], "NW": int, "x0": [...], "p0": [...],
            "precision": ..., "smampc_version": ...}``; other keys are kept in ``extra``.
        nx, np_, nd : int
            Sizes of ``x``, ``p``, ``diag`` of the step Function (the manifest must agree).
        nw : int, optional
            Size of ``w`` of the step Function; ``data["NW"]``, when given, must agree.

        Returns
        -------
        Manifest
            The validated manifest.

        Raises
        ------
        ValueError
            If ``NW`` is missing or disagrees, or a slice, ``x0`` or ``p0`` is invalid.
        """
        known = {"x", "p", "diag", "NW", "x0", "p0", "precision", "smampc_version"}
        if "NW" in data:
            nw_data = check_int("NW", data["NW"], 0)
            if nw is not None and nw_data != nw:
                raise ValueError(f"NW={nw_data} in the manifest; the step Function has w[{nw}]")
            nw = nw_data
        if nw is None:
            raise ValueError("NW is missing from the manifest and not given")
        extra = {k: v for k, v in data.items() if k not in known}
        return cls(
            nx=nx,
            nw=nw,
            np_=np_,
            nd=nd,
            x=tuple(data.get("x", ())),
            p=tuple(data.get("p", ())),
            diag=tuple(data.get("diag", ())),
            x0=np.asarray(data.get("x0", np.zeros(nx)), dtype=float),
            p0=np.asarray(data.get("p0", np.zeros(np_)), dtype=float),
            precision=str(data.get("precision", "double")),
            smampc_version=str(data.get("smampc_version", "")),
            extra=extra or None,
        )

    def with_precision(self, precision: str) -> Manifest:
        """A copy with another C floating type.

        Parameters
        ----------
        precision : {"double", "float"}
            The C floating type of the build.

        Returns
        -------
        Manifest
            The same manifest with ``precision`` replaced (validated again).
        """
        return Manifest(self.nx, self.nw, self.np_, self.nd, self.x, self.p, self.diag,
                        self.x0, self.p0, precision, self.smampc_version, self.extra)

    # ------------------------------------------------------------------ output
    def to_dict(self) -> dict[str, Any]:
        """The contract's JSON form.

        Returns
        -------
        dict
            Sizes (``NX``, ``NW``, ``NP``, ``ND``), slices, ``x0``, ``p0``, precision,
            version and the ``extra`` entries.
        """
        out: dict[str, Any] = {
            "NX": self.nx,
            "NW": self.nw,
            "NP": self.np_,
            "ND": self.nd,
            "x": [s.to_dict() for s in self.x],
            "p": [s.to_dict() for s in self.p],
            "diag": [s.to_dict() for s in self.diag],
            "x0": [float(v) for v in self.x0],
            "p0": [float(v) for v in self.p0],
            "precision": self.precision,
            "smampc_version": self.smampc_version,
        }
        if self.extra:
            out.update(dict(self.extra))
        return out

    def to_json(self) -> str:
        """Canonical JSON: same in, same bytes.

        Returns
        -------
        str
            :meth:`to_dict` with sorted keys, ``repr`` floats and a final newline.
        """
        return json.dumps(self.to_dict(), sort_keys=True, indent=1, allow_nan=False) + "\n"

    def slice_of(self, vector: str, name: str) -> slice:
        """The Python ``slice`` of a named slice.

        Parameters
        ----------
        vector : {"x", "p", "diag"}
            Which vector.
        name : str
            The slice's name in the manifest.

        Returns
        -------
        slice
            ``slice(offset, offset + size)``.

        Raises
        ------
        ValueError
            If ``vector`` is not one of the three.
        KeyError
            If ``vector`` has no slice ``name``.
        """
        table = {"x": self.x, "p": self.p, "diag": self.diag}
        if vector not in table:
            raise ValueError(f"vector={vector!r} must be one of 'x', 'p', 'diag'")
        for s in table[vector]:
            if s.name == name:
                return slice(s.offset, s.stop)
        names = [s.name for s in table[vector]]
        raise KeyError(f"no slice {name!r} in {vector}; known: {names}")


def c_literal(value: float, precision: str) -> str:
    """A C literal that parses back to exactly ``value`` in the given precision.

    In a float build, values beyond the single-precision range saturate to ``±FLT_MAX``.

    Parameters
    ----------
    value : float
        A finite value.
    precision : {"double", "float"}
        The build's C floating type.

    Returns
    -------
    str
        ``repr`` of the double, or of the float with an ``f`` suffix.

    Raises
    ------
    ValueError
        If ``value`` is not finite.
    """
    if not math.isfinite(value):
        raise ValueError(f"value={value!r} must be finite to be written as a C literal")
    if precision == "float":
        # a finite double beyond single range (e.g. 1e300 as "no limit") saturates to
        # ±FLT_MAX, so it stays finite and keeps its meaning in a float build
        big = float(np.finfo(np.float32).max)
        return f"{float(np.float32(min(max(value, -big), big)))!r}f"
    return repr(float(value))


def limit_to_real(value: float, precision: str, direction: int) -> float:
    """``value`` in the build's precision, rounded toward the safe side of a limit.

    ``direction`` −1 gives the largest float ≤ ``value`` (an upper limit such as u_max:
    0.85 becomes 0.84999996, not 0.8500000238 A), +1 the smallest float ≥ it (a lower limit);
    a double build keeps ``value``. Values beyond the single range saturate to ±FLT_MAX.

    Parameters
    ----------
    value : float
        The limit (A, mm, …) as a double.
    precision : {"double", "float"}
        The build's C floating type.
    direction : {-1, 1}
        −1 for an upper limit (round down), +1 for a lower limit (round up).

    Returns
    -------
    float
        The limit as the build will hold it (exactly representable in ``precision``).
    """
    if precision != "float" or not math.isfinite(value):
        return float(value)
    big = float(np.finfo(np.float32).max)
    v = min(max(value, -big), big)
    f = np.float32(v)
    if direction < 0 and float(f) > v:
        f = np.nextafter(f, np.float32(-np.inf))
    elif direction > 0 and float(f) < v:
        f = np.nextafter(f, np.float32(np.inf))
    return float(f)


def limit_literal(value: float, precision: str, direction: int) -> str:
    """:func:`c_literal` of :func:`limit_to_real` (a limit rounded toward its safe side).

    Parameters
    ----------
    value : float
        The limit as a double.
    precision : {"double", "float"}
        The build's C floating type.
    direction : {-1, 1}
        −1 for an upper limit, +1 for a lower limit.

    Returns
    -------
    str
        The C literal.
    """
    return c_literal(limit_to_real(value, precision, direction), precision)
