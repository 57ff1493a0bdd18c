"""Optional dependencies ("extras"): one clear message naming the extra when one is missing."""

from __future__ import annotations

import importlib
from collections.abc import Sequence

from smampc.exceptions import MissingExtraError

__all__ = ["MissingExtraError", "require_extra"]


def require_extra(extra: str, modules: Sequence[str], *, purpose: str) -> None:
    """Import ``modules`` or raise :class:`MissingExtraError` naming ``extra``.

    Parameters
    ----------
    extra : str
        The pyproject extra that provides the modules (``pip install "smampc[extra]"``).
    modules : sequence of str
        Top-level modules to import.
    purpose : str
        What needs them, for the message (e.g. ``"the robustness study"``).

    Raises
    ------
    MissingExtraError
        The first module that cannot be imported, in one line: what needs it, the extra and
        the pip command.
    """
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise MissingExtraError(
                f"{purpose} needs the optional extra {extra!r} (module {name!r} is not "
                f"installed: {exc}); install it with: pip install \"smampc[{extra}]\""
            ) from exc
