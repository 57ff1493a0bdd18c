"""The user's cache directory for compiled code, and the compiler's identity in a cache key."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

__all__ = ["compiler_id", "user_cache_dir"]


def user_cache_dir() -> Path:
    """smampc's cache directory: ``$SMAMPC_CACHE_DIR``, else the user's cache directory.

    ``$XDG_CACHE_HOME/smampc`` (default ``~/.cache/smampc``) on Linux and other Unixes,
    ``~/Library/Caches/smampc`` on macOS, ``%LOCALAPPDATA%\\smampc`` on Windows. Never the
    package or the working directory; each user of it keeps its files in a subdirectory.

    Returns
    -------
    Path
        The directory (not created here).
    """
    env = os.environ.get("SMAMPC_CACHE_DIR")
    if env:
        return Path(env)
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "smampc"
    if os.name == "nt":
        return Path(os.environ.get("LOCALAPPDATA", str(Path.home()))) / "smampc"
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "smampc"


_COMPILER_ID: dict[str, str] = {}


def compiler_id(cc: str) -> str:
    """``cc`` and the first line of ``cc --version`` (memoised): part of a cache key.

    Parameters
    ----------
    cc : str
        The compiler's name or path.

    Returns
    -------
    str
        ``"cc|version line"`` (``"cc|"`` when the version cannot be read).
    """
    if cc not in _COMPILER_ID:
        try:
            out = subprocess.run([cc, "--version"], capture_output=True, text=True,
                                 check=False, timeout=30).stdout
        except (OSError, subprocess.SubprocessError):
            out = ""
        _COMPILER_ID[cc] = cc + "|" + (out.splitlines()[0] if out else "")
    return _COMPILER_ID[cc]
