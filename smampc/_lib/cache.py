"""Compiled code kept in the user's cache: the directory, the compiler and its identity, a
shared library built once per source (and a compiler timeout that leaves no process)."""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["compiler_id", "find_c_compiler", "load_compiled", "run_compiler", "shared_library",
           "user_cache_dir"]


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


def find_c_compiler() -> str | None:
    """The system C compiler: ``$CC``, else the first of ``cc``, ``gcc``, ``clang`` on the path.

    Returns
    -------
    str or None
        Its name, or None when there is none.
    """
    for name in (os.environ.get("CC", ""), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return name
    return None


def run_compiler(cmd: Sequence[str], *, timeout: float) -> None:
    """Run a compiler command in its own process group; on a timeout kill the whole group.

    ``subprocess.run(timeout=…)`` kills only the driver (``cc``), which leaves its ``cc1``
    running as an orphan — on a generated file too large to compile in time, one that keeps a
    core and gigabytes of memory for as long as it takes.

    Parameters
    ----------
    cmd : sequence of str
        The command.
    timeout : float
        s.

    Raises
    ------
    subprocess.CalledProcessError
        The compiler failed.
    subprocess.TimeoutExpired
        It did not finish within ``timeout`` s (the group has been killed).
    """
    proc = subprocess.Popen(list(cmd), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.communicate()
        raise
    if proc.returncode != 0:
        raise subprocess.CalledProcessError(proc.returncode, list(cmd), out, err)


def shared_library(source: str, *, stem: str, subdir: str, flags: Sequence[str] = ("-O1",),
                   libs: Sequence[str] = (), timeout: float = 300.0,
                   rebuild: bool = False) -> Path | None:
    """``source`` (C) compiled into a shared library kept in the cache, or None.

    The library is ``user_cache_dir()/subdir/stem-KEY.so`` with KEY the SHA-256 of the
    source, the flags, the compiler's version line and the platform; it is compiled in a
    temporary directory (:func:`run_compiler`) and moved into place atomically, so concurrent
    processes see no file or a whole one. A later call with the same source loads it instead
    of compiling again. Without a writable cache the library stays in a temporary directory
    (the caller loads it at once; it stays mapped after the directory is removed).

    Parameters
    ----------
    source : str
        The C source.
    stem : str
        File-name stem.
    subdir : str
        The cache's subdirectory.
    flags, libs : sequence of str
        Compiler flags, and libraries to link (e.g. ``-lm``).
    timeout : float
        s, for the compiler.
    rebuild : bool
        Compile even if the cached file exists (it was found damaged).

    Returns
    -------
    Path or None
        The library, or None without a compiler or when compiling failed or timed out.
    """
    cc = find_c_compiler()
    if cc is None:
        return None
    parts = (source, " ".join(flags), " ".join(libs), compiler_id(cc), sys.platform)
    key = hashlib.sha256("\0".join(parts).encode()).hexdigest()
    cache = user_cache_dir() / subdir
    cached = cache / f"{stem}-{key[:32]}.so"
    if cached.is_file() and not rebuild:
        return cached
    tmp = tempfile.mkdtemp(prefix="smampc_cc_")
    try:
        src = Path(tmp) / f"{stem}.c"
        src.write_text(source)
        lib = Path(tmp) / f"{stem}.so"
        run_compiler([cc, *flags, "-shared", "-fPIC", "-o", str(lib), str(src), *libs],
                     timeout=timeout)
        try:
            cache.mkdir(parents=True, exist_ok=True)
            os.replace(lib, cached)  # atomic: another process sees no file or this one
            return cached
        except OSError:
            keep = Path(tempfile.mkdtemp(prefix="smampc_lib_")) / lib.name
            os.replace(lib, keep)
            return keep
    except (OSError, subprocess.SubprocessError):
        return None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def load_compiled(source: str, names: Sequence[str], *, stem: str, subdir: str,
                  flags: Sequence[str] = ("-O1",), libs: Sequence[str] = (),
                  timeout: float = 300.0) -> list[Any] | None:
    """The CasADi Functions ``names`` of ``source`` compiled by :func:`shared_library` and
    loaded with ``casadi.external``; a cached library that does not load is compiled again.

    Parameters
    ----------
    source : str
        CasADi-generated C defining every function of ``names``.
    names : sequence of str
        The functions to load.
    stem, subdir, flags, libs, timeout
        As for :func:`shared_library`.

    Returns
    -------
    list of casadi.Function or None
        In the order of ``names``; None without a compiler or when compiling failed.
    """
    import casadi as ca

    for rebuild in (False, True):
        lib = shared_library(source, stem=stem, subdir=subdir, flags=flags, libs=libs,
                             timeout=timeout, rebuild=rebuild)
        if lib is None:
            return None
        try:
            return [ca.external(name, str(lib)) for name in names]
        except RuntimeError:
            continue  # a damaged cached file: compile again and replace it
    return None
