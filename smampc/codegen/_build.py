"""Compile a generated controller on the host (gcc or clang) into a build directory.

The generated library (``lib/``) is one translation unit (``smampc.c`` includes the core it
selects), so a build is one compiler call per artifact. Builds are strict by default: C99,
``-Wall -Wextra -Werror -pedantic``. ``-ffast-math`` is refused by the header itself (``#error``).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from smampc.exceptions import CompileError

__all__ = ["STRICT_FLAGS", "BuildResult", "CompileError", "build_host", "find_compiler"]

#: The warning set every generated file must pass.
STRICT_FLAGS: tuple[str, ...] = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")


def find_compiler(name: str | None = None) -> str:
    """Path of a C compiler: ``name``, else ``$CC``, else ``cc``/``gcc``/``clang``.

    Parameters
    ----------
    name : str, optional
        A compiler name or path to look up (``shutil.which``); default: the search order.

    Returns
    -------
    str
        The compiler's absolute path.

    Raises
    ------
    RuntimeError
        If none is found.
    """
    candidates = [name] if name else [os.environ.get("CC", ""), "cc", "gcc", "clang"]
    for c in candidates:
        if c:
            path = shutil.which(c)
            if path:
                return path
    raise RuntimeError(f"no C compiler found (tried {[c for c in candidates if c]})")


def _run(cmd: Sequence[str], cwd: Path | None = None) -> None:
    proc = subprocess.run(list(cmd), cwd=cwd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise CompileError(cmd, proc.stderr + proc.stdout)


@dataclass(frozen=True)
class BuildResult:
    """Artifacts of :func:`build_host`.

    Attributes
    ----------
    build_dir : Path
        Where the artifacts are.
    shared_library : Path
        ``libsmampc.so`` (load it with :class:`~smampc.codegen.CompiledController`).
    executables : dict of str to Path
        Name → path of the programs built (``replay`` and any ``extra_programs``).
    compiler : str
        The compiler used.
    flags : tuple of str
        Compiler flags used for every artifact.
    """

    build_dir: Path
    shared_library: Path
    executables: dict[str, Path] = field(default_factory=dict)
    compiler: str = ""
    flags: tuple[str, ...] = ()


def build_host(
    source_dir: str | os.PathLike[str],
    build_dir: str | os.PathLike[str],
    *,
    compiler: str | None = None,
    opt: str = "-O2",
    extra_flags: Sequence[str] = (),
    strict: bool = True,
    replay: bool = True,
    extra_programs: dict[str, Sequence[str | os.PathLike[str]]] | None = None,
) -> BuildResult:
    """Compile the generated controller in ``source_dir`` into ``build_dir``.

    Parameters
    ----------
    source_dir : path
        A directory written by :func:`~smampc.codegen.generate`.
    build_dir : path
        Output directory for ``libsmampc.so`` and the programs (created).
    compiler : str, optional
        ``gcc``, ``clang`` or a path; default :func:`find_compiler`.
    opt : str
        Optimisation flag.
    extra_flags : sequence of str
        Added to every compile and link line (e.g. ``-fsanitize=address,undefined``).
    strict : bool
        Use :data:`STRICT_FLAGS` (``-Werror`` included).
    replay : bool
        Also build the ``replay`` example.
    extra_programs : dict, optional
        ``name → [source files]`` of further programs linked with the controller (the
        library's folder ``lib/`` is on the include path).

    Returns
    -------
    BuildResult
        The shared library, the programs, the compiler and the flags used.

    Raises
    ------
    CompileError
        When a compiler call fails (e.g. under ``-ffast-math``).
    RuntimeError
        If no C compiler is found.
    """
    from smampc.codegen._generate import EXAMPLES_DIR, library_dir, templates_dir

    src = Path(source_dir).resolve()
    lib_dir = library_dir(src)
    out = Path(build_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    cc = find_compiler(compiler)
    flags = (*(STRICT_FLAGS if strict else ("-std=c99",)), opt, *extra_flags)
    lib = out / "libsmampc.so"
    obj = out / "smampc.o"  # compiled once (the generated core is large), linked everywhere
    # -fno-semantic-interposition: CasADi's helpers (casadi_sq, …) have external linkage; in
    # PIC code they would stay PLT calls, each spilling every floating-point register
    pic = ("-fPIC", "-fno-semantic-interposition")
    _run([cc, *flags, *pic, "-c", "-o", str(obj), str(lib_dir / "smampc.c")])
    _run([cc, *flags, *pic, "-shared", "-o", str(lib), str(obj), "-lm"])
    programs: dict[str, list[str | os.PathLike[str]]] = {}
    if replay:
        replay_c = src / EXAMPLES_DIR / "replay" / "replay.c"
        programs["replay"] = [replay_c if replay_c.is_file() else templates_dir() / "replay.c"]
    for name, sources in (extra_programs or {}).items():
        programs[name] = list(sources)
    exes: dict[str, Path] = {}
    for name, sources in programs.items():
        exe = out / name
        cmd = [cc, *flags, f"-I{lib_dir}", "-o", str(exe), *map(str, sources), str(obj), "-lm"]
        _run(cmd)
        exes[name] = exe
    return BuildResult(out, lib, exes, cc, tuple(flags))
