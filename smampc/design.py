"""Design once, deploy that design: one TOML description of an adaptive GPC controller.

A *design* is what a user settles in a notebook — the rig's limits and sample time, the model
orders, the GPC tuning, the estimator's safety nets, the thermal model — plus, optionally, the
model the controller starts from. :func:`save_design` writes it as TOML, :func:`load_design`
reads it back into the same frozen, validated dataclasses, and every tool takes the file:
``smampc codegen --config FILE`` generates exactly that controller as C,
:meth:`Design.make_controller` builds the same controller in Python, so the generated C and the
notebook's controller are one design (tested to the bit).

File format
-----------
One table per settings object, named after the Python attribute::

    [controller]            # AdaptiveGpcSettings: na, nb, delay, n1, n2, nu, move_weight, dt,
    na = 5                  # forgetting, p0, u_min, u_max (A), du_max (A/s), y_min, y_max (mm), …
    move_weight = 0.25
    [controller.nets]       # SafetyNets (nested dataclasses are nested tables)
    dead_zone = 0.01
    [controller.nets.trace_bound]
    t_max = 30.0
    [controller.thermal]    # ThermalModel
    h_scale = 0.8
    [model]                 # optional start-up model (CARIMA, ascending powers of q⁻¹)
    a = [1.0, -0.9]
    b = [0.05]
    delay = 3
    dt = 0.1

Keys left out take their defaults. ``inf`` and ``-inf`` are TOML floats. A settings field that
may be ``None`` and is ``None`` is written as the string ``"none"`` (TOML has no null). Units
are those of the dataclasses: currents in A, positions in mm, temperatures in °C, times in s
(the limits are plain numbers: an actuator with other units uses its own consistently).
Unknown keys are refused with an error naming the table and key.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import os
import sys
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from smampc.adaptive import (
    AdaptiveGpc,
    AdaptiveGpcSettings,
    build_step_function,
    default_start_model,
    model_check,
)
from smampc.exceptions import DesignError, SettingsError, SettingsTypeError
from smampc.model import Carima, check_structure

__all__ = ["Design", "DesignError", "load_design", "save_design"]

_NONE = "none"


@dataclass(frozen=True)
class Design:
    """An adaptive GPC design: its settings and the model it starts from.

    Parameters
    ----------
    controller : AdaptiveGpcSettings
        Tuning, limits and protection (paper defaults).
    model : Carima or None
        Start-up model; ``None``: :func:`smampc.adaptive.default_start_model` of the settings.

    Raises
    ------
    SettingsTypeError
        ``controller`` or ``model`` of the wrong type.
    SettingsError
        ``model``'s orders are not the settings', or it fails the model check.
    """

    controller: AdaptiveGpcSettings = dataclasses.field(default_factory=AdaptiveGpcSettings)
    model: Carima | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.controller, AdaptiveGpcSettings):
            raise SettingsTypeError(f"controller must be AdaptiveGpcSettings, got "
                                    f"{type(self.controller).__name__}")
        if self.model is not None and not isinstance(self.model, Carima):
            raise SettingsTypeError(f"model must be a Carima or None, got "
                                    f"{type(self.model).__name__}")
        if self.model is not None:
            m, c = self.model, self.controller
            check_structure("model", m, na=c.na, nb=c.nb, delay=c.delay,
                            wanted="the controller asks for")
            ok, reason = model_check(m, c)
            if not ok:
                raise SettingsError(f"model fails the controller's model check: {reason}")

    @property
    def start_model(self) -> Carima:
        """The model the controller starts from (``model`` or the settings' default)."""
        return default_start_model(self.controller) if self.model is None else self.model

    def make_controller(self) -> AdaptiveGpc:
        """A fresh controller of this design.

        Returns
        -------
        AdaptiveGpc
            Started from :attr:`start_model` with the design's settings.
        """
        return AdaptiveGpc(self.start_model, self.controller)

    def step_function(self) -> tuple[Any, dict[str, Any]]:
        """The design's step as a CasADi Function and manifest (what ``codegen`` compiles).

        Returns
        -------
        step : casadi.Function
            One sample of the adaptive controller (:func:`smampc.adaptive.build_step_function`).
        manifest : Manifest
            Its state, parameter and diagnostic layout and initial state.
        """
        return build_step_function(self.controller, self.start_model)

    def experiment_inputs(self, identification: Any = None) -> tuple[Any, Any, Any]:
        """The simulated rig, identification settings and controller settings of this design,
        for the experiments (``smampc reproduce --config``, ``smampc robustness --config``).

        The rig's sample time and current limit become the design's (``controller.dt``,
        ``controller.u_max``); the identification fits the design's orders and dead time;
        the adaptive GPC runs with the design's settings. The start-up model of the design is
        not used there: each experiment starts from the model identified on its rig.

        Parameters
        ----------
        identification : IdentificationSettings, optional
            The identification to adapt (default ``IdentificationSettings()``).

        Returns
        -------
        params : SmaParameters
            The rig (``smampc.plant``), with ``dt`` and ``i_max`` of the design.
        identification : IdentificationSettings
            With the design's ``na``, ``nb`` and ``delay``.
        gpc_settings : AdaptiveGpcSettings
            ``controller`` itself.
        """
        from smampc.experiments.identify import IdentificationSettings
        from smampc.plant import SmaParameters

        c = self.controller
        ident = IdentificationSettings() if identification is None else identification
        ident = dataclasses.replace(ident, na=c.na, nb=c.nb, delay=c.delay)
        params = dataclasses.replace(SmaParameters(), dt=c.dt, i_max=c.u_max)
        return params, ident, c

    def to_toml(self) -> str:
        """This design as TOML text (see the module docstring).

        Returns
        -------
        str
            The ``[controller]`` table and, with a model, the ``[model]`` table.
        """
        doc: dict[str, Any] = {"controller": _to_table(self.controller)}
        if self.model is not None:
            m = self.model
            doc["model"] = {"a": [float(v) for v in m.a], "b": [float(v) for v in m.b],
                            "delay": int(m.delay), "dt": float(m.dt)}
        return _dump(doc)


def save_design(design: Design, path: str | os.PathLike[str]) -> Path:
    """Write ``design`` to ``path`` as TOML (UTF-8).

    Parameters
    ----------
    design : Design
        The design.
    path : path
        The file (overwritten).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    SettingsTypeError
        ``design`` is not a :class:`Design`.
    """
    if not isinstance(design, Design):
        raise SettingsTypeError(f"design must be a Design, got {type(design).__name__}")
    out = Path(path)
    out.write_text(design.to_toml(), encoding="utf-8")
    return out


def load_design(path: str | os.PathLike[str]) -> Design:
    """Read a design written by :func:`save_design` (or by hand).

    Parameters
    ----------
    path : path
        The TOML file.

    Returns
    -------
    Design

    Raises
    ------
    DesignError
        The file is missing or not TOML, holds an unknown table or key, or a value the
        settings refuse (the message names the key and repeats the settings' own message).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise DesignError(f"design file {str(p)!r} cannot be read: {exc.strerror}") from exc
    return loads_design(text, source=str(p))


def loads_design(text: str, *, source: str = "<string>") -> Design:
    """:func:`load_design` from TOML text.

    Parameters
    ----------
    text : str
        The TOML text.
    source : str
        Where it came from, for the messages.

    Returns
    -------
    Design

    Raises
    ------
    DesignError
        Not TOML, an unknown table or key, or a value the settings refuse.
    """
    toml = _toml_module()
    try:
        doc = toml.loads(text)
    except toml.TOMLDecodeError as exc:
        raise DesignError(f"{source}: not valid TOML: {exc}") from exc
    unknown = set(doc) - {"controller", "model"}
    if unknown:
        raise DesignError(f"{source}: unknown table(s) {sorted(unknown)}; allowed: "
                          "['controller', 'model']")
    settings = _from_table(AdaptiveGpcSettings, doc.get("controller", {}), "controller", source)
    model = None
    if "model" in doc:
        m = dict(doc["model"])
        extra = set(m) - {"a", "b", "delay", "dt"}
        if extra:
            raise DesignError(f"{source}: [model] has unknown key(s) {sorted(extra)}; allowed: "
                              "a, b, delay, dt")
        try:
            model = Carima(np.asarray(m["a"], dtype=float), np.asarray(m["b"], dtype=float),
                           delay=int(m.get("delay", settings.delay)),
                           dt=float(m.get("dt", settings.dt)))
        except KeyError as exc:
            raise DesignError(f"{source}: [model] needs {exc.args[0]!r}") from exc
        except (TypeError, ValueError) as exc:
            raise DesignError(f"{source}: [model]: {exc}") from exc
    try:
        return Design(settings, model)
    except (TypeError, ValueError) as exc:
        raise DesignError(f"{source}: {exc}") from exc


# ----------------------------------------------------------------------------- conversion
def _toml_module() -> Any:
    if sys.version_info >= (3, 11):
        import tomllib

        return tomllib
    try:  # pragma: no cover - Python 3.10
        import tomli  # type: ignore[import-not-found]

        return tomli
    except ImportError as exc:  # pragma: no cover
        raise DesignError("reading a design file on Python 3.10 needs 'tomli' "
                          "(pip install tomli)") from exc


def _to_table(obj: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        out[f.name] = _to_value(value)
    return out


def _to_value(value: Any) -> Any:
    if value is None:
        return _NONE
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _to_table(value)
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, bool | str):
        return value
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return float(value)
    if isinstance(value, tuple | list | np.ndarray):
        return [_to_value(v) for v in value]
    raise TypeError(f"cannot write {type(value).__name__} to a design file")


def _strip_optional(tp: Any) -> tuple[Any, bool]:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        optional = len(args) < len(typing.get_args(tp))
        return (args[0] if len(args) == 1 else tp), optional
    return tp, False


def _from_table(cls: Any, table: Mapping[str, Any], where: str, source: str) -> Any:
    if not isinstance(table, Mapping):
        raise DesignError(f"{source}: [{where}] must be a table")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = set(table) - names
    if unknown:
        raise DesignError(f"{source}: [{where}] has unknown key(s) {sorted(unknown)}; "
                          f"allowed: {sorted(names)}")
    kwargs: dict[str, Any] = {}
    for key, raw in table.items():
        tp, optional = _strip_optional(hints[key])
        if raw == _NONE:
            if not optional:
                raise DesignError(f"{source}: {where}.{key} cannot be {_NONE!r}")
            kwargs[key] = None
        elif dataclasses.is_dataclass(tp) and isinstance(tp, type):
            kwargs[key] = _from_table(tp, raw, f"{where}.{key}", source)
        elif isinstance(raw, list):
            kwargs[key] = tuple(raw)
        elif tp is float and isinstance(raw, int) and not isinstance(raw, bool):
            kwargs[key] = float(raw)
        else:
            kwargs[key] = raw
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise DesignError(f"{source}: [{where}]: {exc}") from exc


def _toml_scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_scalar(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} as a TOML value")


def _dump(doc: Mapping[str, Any], prefix: str = "") -> str:
    lines: list[str] = []
    scalars = {k: v for k, v in doc.items() if not isinstance(v, Mapping)}
    tables = {k: v for k, v in doc.items() if isinstance(v, Mapping)}
    if prefix and (scalars or not tables):
        lines.append(f"[{prefix}]")
    for k, v in scalars.items():
        lines.append(f"{k} = {_toml_scalar(v)}")
    text = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables.items():
        name = f"{prefix}.{k}" if prefix else k
        text += ("\n" if text else "") + _dump(v, name)
    return text
