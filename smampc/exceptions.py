"""Every error smampc raises on purpose, in one small hierarchy.

Catch :class:`SmampcError` for anything smampc refuses; catch the built-in base (``ValueError``,
``RuntimeError``, …) where existing code already does — every class keeps the built-in type its
situation has always had::

    SmampcError
    ├── SettingsError (ValueError)            an invalid setting: names parameter, value, range
    │   ├── SettingsTypeError (TypeError)     …of the wrong type (a string, None, a bool)
    │   ├── DesignError                       a design file that cannot be read
    │   └── UnsupportedOperation              a CasADi operation the C emitter does not translate
    ├── InputError (ValueError)               data fed at run time or restored that is unusable
    │   └── StateRangeError                   a written state outside its physical range
    ├── IdentificationError (ValueError)      an identified model or fit that must not be used
    │   └── PoorFitError                      a grey-box fit worse than its documented threshold
    ├── ControllerStatusError (RuntimeError)  a controller step reported a non-zero status
    ├── CompileError (RuntimeError)           a compiler or linker call failed
    ├── RigError (RuntimeError)               the rig cannot be used
    │   └── RigTimeout (TimeoutError)         the rig did not answer in time
    ├── SchedulerUnavailableError (ConnectionError)  no Dask scheduler answered
    └── MissingExtraError (ImportError)       an optional dependency is not installed
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = [
    "CompileError",
    "ControllerStatusError",
    "DesignError",
    "IdentificationError",
    "InputError",
    "MissingExtraError",
    "PoorFitError",
    "RigError",
    "RigTimeout",
    "SchedulerUnavailableError",
    "SettingsError",
    "SettingsTypeError",
    "SmampcError",
    "StateRangeError",
    "UnsupportedOperation",
]


class SmampcError(Exception):
    """Base of every error smampc raises on purpose."""


class SettingsError(SmampcError, ValueError):
    """An invalid setting or argument; the message names the parameter, the value received
    and the allowed range."""


class SettingsTypeError(SettingsError, TypeError):
    """A setting of the wrong type (a string, ``None``, a bool, a complex number …)."""


class DesignError(SettingsError):
    """A design file that cannot be read: bad TOML, an unknown key, or an invalid value."""


class UnsupportedOperation(SettingsError):
    """The SX Function uses an operation the C emitter does not translate."""


class InputError(SmampcError, ValueError):
    """Data fed at run time, read from a file or restored, that cannot be used."""


class StateRangeError(InputError):
    """A written state entry is outside its physical range (names field, value and range)."""


class IdentificationError(SmampcError, ValueError):
    """An identified model or fit that must not be used to run a controller."""


class PoorFitError(IdentificationError):
    """A grey-box fit is too poor to run a controller on (see ``LotFit.require``)."""


class ControllerStatusError(SmampcError, RuntimeError):
    """A controller step (the generated C library) reported a non-zero status code."""


class CompileError(SmampcError, RuntimeError):
    """A compiler or linker call failed; ``stderr`` holds its diagnostics.

    Parameters
    ----------
    cmd : sequence of str
        The command that failed.
    stderr : str
        What it wrote to standard error.
    """

    def __init__(self, cmd: Sequence[str], stderr: str) -> None:
        super().__init__(f"command failed: {' '.join(cmd)}\n{stderr}")
        self.cmd = list(cmd)
        self.stderr = stderr


class RigError(SmampcError, RuntimeError):
    """The rig cannot be used: missing or wrong device, protocol violation, closed link."""


class RigTimeout(RigError, TimeoutError):
    """The rig did not answer within its timeout (the current has been cut)."""


class SchedulerUnavailableError(SmampcError, ConnectionError):
    """The Dask scheduler address is malformed, or no scheduler answered there in time."""


class MissingExtraError(SmampcError, ImportError):
    """An optional dependency of smampc is not installed; the message names the extra."""
