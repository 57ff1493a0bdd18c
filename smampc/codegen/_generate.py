"""Generate the C controller: CasADi's code generator for the step, templates for the API.

The pipeline (acados style): step Function + manifest → one digest → if the digest in the
output directory's stamp is unchanged and every file is intact, nothing is written; otherwise
CasADi emits ``smampc_core.c`` and the templates (package data in ``templates/``) give
``smampc.h``, ``smampc.c``, ``smampc_defaults.h`` — the library, in ``lib/`` — and
``Makefile``, ``CMakeLists.txt`` and the examples (``examples/<name>/``, one ``main`` each).
Every output is a pure function of its inputs (no timestamps, no paths), so generating twice
gives identical bytes.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.resources
import json
import os
import re
import tempfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca

from smampc.codegen import _emit
from smampc.codegen._constrained import ConstrainedStep
from smampc.codegen._manifest import PRECISIONS, Manifest, c_literal, limit_literal

__all__ = [
    "CORE_NAME",
    "EXAMPLES_DIR",
    "LIB_DIR",
    "GenerationResult",
    "check_out_dir",
    "check_step_function",
    "generate",
    "library_dir",
    "templates_dir",
]

#: C name the CasADi step is emitted under (``smampc_step`` is the hand-written API's name).
CORE_NAME = "smampc_core"
#: bump when the generator's output format changes without a template change
_GENERATOR_FORMAT = "3"
#: the stamp: digest, hash of every file of the generation, and every name codegen ever wrote
#: into the directory (the manifest of what it may overwrite)
_STAMP = ".smampc_stamp.json"
_LOCK = ".smampc.lock"
_IN_NAMES = ["x", "y", "w", "p"]
_OUT_NAMES = ["u", "x_next", "diag"]
#: the library's folder in the generated project: every ``.c`` file in it may be compiled (an
#: IDE compiles the folder as a set); the examples live under :data:`EXAMPLES_DIR`
LIB_DIR = "lib"
#: the examples' folder: one subfolder per example program (each has its own ``main``)
EXAMPLES_DIR = "examples"
#: template (path in ``templates/``) → where the generated project has it, copied verbatim
_VERBATIM: dict[str, str] = {
    "smampc.c": f"{LIB_DIR}/smampc.c",
    "replay.c": f"{EXAMPLES_DIR}/replay/replay.c",
    "firmware/hal.h": f"{EXAMPLES_DIR}/firmware/hal.h",
    "firmware/firmware_example.c": f"{EXAMPLES_DIR}/firmware/firmware_example.c",
    "firmware/hal_host.c": f"{EXAMPLES_DIR}/firmware/hal_host.c",
    "stm32/smampc_app.h": f"{EXAMPLES_DIR}/stm32/smampc_app.h",
    "stm32/smampc_app.c": f"{EXAMPLES_DIR}/stm32/smampc_app.c",
    "stm32/README.md": f"{EXAMPLES_DIR}/stm32/README.md",
    "fuzz/fuzz_step.c": f"{EXAMPLES_DIR}/fuzz/fuzz_step.c",
    "bench_main.c": f"{EXAMPLES_DIR}/bench/bench_main.c",
    "README.md": "README.md",
}
_TEMPLATES = ("smampc.h.in", "Makefile.in", "CMakeLists.txt.in")
#: a core file compiled on its own (an IDE compiling every file of lib/) must not be empty
_STANDALONE_TU = ("#else\n/* compiled on its own (an IDE building every file of lib/): "
                  "nothing here; smampc.c\n * #includes this file. ISO C wants a non-empty "
                  "unit. */\n"
                  "typedef int smampc_{name}_is_included_by_smampc_c;\n#endif\n")


def templates_dir() -> Path:
    """The package data directory holding the C templates, the hand-written C and examples.

    The templates are package data of :mod:`smampc.codegen` (``templates/``), found with
    :mod:`importlib.resources`, so an installed wheel generates exactly what a source checkout
    does. The environment variable ``SMAMPC_CODEGEN_DIR`` overrides the location (a modified
    copy of the templates).

    Returns
    -------
    Path
        The directory holding ``smampc.h.in`` and the other templates.

    Raises
    ------
    RuntimeError
        If the directory lacks the templates (a broken installation, or a wrong
        ``SMAMPC_CODEGEN_DIR``).
    """
    env = os.environ.get("SMAMPC_CODEGEN_DIR")
    if env:
        path = Path(env)
    else:
        res = importlib.resources.files("smampc.codegen") / "templates"
        path = Path(str(res))  # a directory of an installed package (wheels are not zipped)
    if not (path / "smampc.h.in").is_file():
        hint = ("SMAMPC_CODEGEN_DIR must name a copy of smampc/codegen/templates" if env
                else "the installation is incomplete: reinstall smampc")
        raise RuntimeError(f"the C templates were not found in {path}; {hint}")
    return path


@dataclass(frozen=True)
class GenerationResult:
    """What :func:`generate` produced.

    Attributes
    ----------
    out_dir : Path
        The output directory.
    files : tuple of Path
        Every file of the generated project (absolute paths), sorted.
    skipped : bool
        True when nothing was written because the digest and all files were unchanged.
    digest : str
        SHA-256 over the serialized Function, the canonical manifest, the precision, the
        templates and the CasADi version.
    manifest : Manifest
        The validated manifest (with the build's precision).
    """

    out_dir: Path
    files: tuple[Path, ...]
    skipped: bool
    digest: str
    manifest: Manifest

    @property
    def lib_dir(self) -> Path:
        """The library's folder (``lib/``): add it to a firmware project as a whole."""
        return self.out_dir / LIB_DIR

    @property
    def header(self) -> Path:
        """Path of ``lib/smampc.h``."""
        return self.lib_dir / "smampc.h"

    @property
    def source(self) -> Path:
        """Path of ``lib/smampc.c`` (the translation unit that holds the controller)."""
        return self.lib_dir / "smampc.c"


def library_dir(source_dir: str | os.PathLike[str]) -> Path:
    """The folder holding ``smampc.c`` and ``smampc.h`` of a generated project.

    Parameters
    ----------
    source_dir : path
        A directory written by :func:`generate` (its ``lib/`` is returned), or a folder that
        holds the library itself (a copy of ``lib/`` in another project: returned as is).

    Returns
    -------
    Path
        The library's folder, resolved.

    Raises
    ------
    FileNotFoundError
        If neither ``source_dir/lib/smampc.c`` nor ``source_dir/smampc.c`` exists.
    """
    src = Path(source_dir).resolve()
    for cand in (src / LIB_DIR, src):
        if (cand / "smampc.c").is_file():
            return cand
    raise FileNotFoundError(f"{src} holds no generated smampc library "
                            f"({LIB_DIR}/smampc.c); run smampc codegen --out {src} first")


def check_step_function(step: Any) -> tuple[int, int, int, int]:
    """Check a step Function against the contract; return ``(NX, NW, NP, ND)``.

    The contract is ``(x[NX], y, w[NW], p[NP]) -> (u, x_next[NX], diag[ND])`` with exactly
    these names, dense column vectors, scalar ``y`` and ``u``.

    Parameters
    ----------
    step : casadi.Function
        The candidate step Function.

    Returns
    -------
    tuple of int
        ``(NX, NW, NP, ND)``: the lengths of ``x``, ``w``, ``p`` and ``diag``.

    Raises
    ------
    TypeError
        If ``step`` is not a ``casadi.Function``.
    ValueError
        If names, shapes or sparsity disagree with the contract.
    """
    if not isinstance(step, ca.Function):
        raise TypeError(f"step must be a casadi.Function, got {type(step).__name__}")
    if step.name_in() != _IN_NAMES or step.name_out() != _OUT_NAMES:
        raise ValueError(
            f"step has inputs {step.name_in()} and outputs {step.name_out()}; the contract is "
            f"inputs {_IN_NAMES} and outputs {_OUT_NAMES}"
        )
    for kind, names, sp in (("input", _IN_NAMES, step.sparsity_in),
                            ("output", _OUT_NAMES, step.sparsity_out)):
        for i, name in enumerate(names):
            s = sp(i)
            if s.size2() != 1 or not s.is_dense():
                raise ValueError(f"step {kind} {name!r} must be a dense column vector, got {s}")
    if step.nnz_in(1) != 1 or step.nnz_out(0) != 1:
        raise ValueError("step input 'y' and output 'u' must be scalars")
    nx = step.nnz_in(0)
    if step.nnz_out(1) != nx:
        raise ValueError(f"x_next has {step.nnz_out(1)} values; x has {nx}")
    return nx, step.nnz_in(2), step.nnz_in(3), step.nnz_out(2)


def _renamed(fn: Any, name: str) -> Any:
    """``fn`` re-created under the C name ``name`` (SX graphs stay SX; others are wrapped)."""
    ins = fn.sx_in() if fn.is_a("SXFunction") else fn.mx_in()
    return ca.Function(name, ins, fn.call(ins), fn.name_in(), fn.name_out())


def _core_functions(step: Any) -> list[Any]:
    """The CasADi Functions emitted into ``smampc_core.c``: ``smampc_core`` for a plain step,
    ``smampc_core_pre`` and ``smampc_core_post`` for a :class:`ConstrainedStep`."""
    if isinstance(step, ConstrainedStep):
        return [_renamed(step.pre, CORE_NAME + "_pre"), _renamed(step.post, CORE_NAME + "_post")]
    return [_renamed(step, CORE_NAME)]


def _casadi_sources(cores: list[Any], precision: str, avoid_stack: bool) -> dict[str, bytes]:
    opts: dict[str, Any] = {
        "with_header": True,
        "casadi_real": precision,
        "casadi_int": "int",
        "with_export": False,
        "verbose": False,
        "indent": 2,
        "avoid_stack": avoid_stack,
    }
    cg = ca.CodeGenerator(f"{CORE_NAME}.c", opts)
    for core in cores:
        cg.add(core)
    with tempfile.TemporaryDirectory(prefix="smampc_cg_") as tmp:
        cg.generate(tmp + os.sep)
        return {name: (Path(tmp) / name).read_bytes() for name in (f"{CORE_NAME}.c",
                                                                   f"{CORE_NAME}.h")}


def _fast_core(core: Any) -> bytes:
    """``smampc_core_fast.c``: the same step as typed, single-assignment C
    (:mod:`smampc.codegen._emit`). The wrapper compiles it instead of CasADi's ``smampc_core.c``
    unless built with ``-DSMAMPC_NO_FAST_CORE`` (the same numbers to the bit). Empty when the
    graph has an operation the emitter does not translate (CasADi's C is used then)."""
    try:
        src = _emit.emit_sx_c(core, CORE_NAME + "_fast", attributes="SMAMPC_CORE_ATTRIBUTES ")
    except _emit.UnsupportedOperation:
        return b""
    return (
        "/* smampc_core_fast.c -- generated by smampc.codegen._emit from the same CasADi Function\n"
        " * as smampc_core.c; #included by smampc.c (needs casadi_real and <math.h>; smampc.c\n"
        " * defines SMAMPC_CORE_ATTRIBUTES: the ISA clones of the core where supported). */\n"
        "#ifndef SMAMPC_CORE_ATTRIBUTES\n#define SMAMPC_CORE_ATTRIBUTES\n#endif\n"
        + src
    ).encode()


def _macro(name: str) -> str:
    return re.sub(r"[^A-Z0-9_]", "_", name.upper())


def _slice_defines(m: Manifest) -> str:
    lines: list[str] = []
    for vector, slices in (("X", m.x), ("P", m.p), ("DIAG", m.diag)):
        for s in slices:
            base = f"SMAMPC_{vector}_{_macro(s.name)}"
            lines.append(f"#define {base}_OFFSET {s.offset}")
            lines.append(f"#define {base}_SIZE {s.size}")
            if vector == "P" and s.size == 1:
                # the parameter's default as the double the manifest holds (a float build
                # stores it rounded toward the safe side, see limit_literal)
                lines.append(f"#define {base}_DEFAULT {float(m.p0[s.offset])!r}")
    return "\n".join(lines) + ("\n" if lines else "")


def _limit_rounding(m: Manifest) -> dict[int, int]:
    """Offsets in p of the current limits and the direction a float build rounds them:
    u_max down, u_min up (so the command, clamped in float, stays inside the double limits)."""
    out: dict[int, int] = {}
    for s in m.p:
        if s.size == 1 and s.name == "u_max":
            out[s.offset] = -1
        elif s.size == 1 and s.name == "u_min":
            out[s.offset] = 1
    return out


def _array(name: str, values: Any, precision: str,
           rounding: Mapping[int, int] | None = None) -> str:
    rnd = rounding or {}
    items = [
        limit_literal(float(v), precision, rnd[i]) if i in rnd else c_literal(float(v), precision)
        for i, v in enumerate(values)
    ] or ["0"]
    body = ",\n".join("  " + ", ".join(items[i : i + 4]) for i in range(0, len(items), 4))
    return f"static const smampc_real {name}[{max(len(values), 1)}] = {{\n{body}\n}};\n"


def _defaults_header(m: Manifest) -> str:
    return (
        "/* smampc_defaults.h -- default parameters p0 and initial state x0 from the manifest.\n"
        " * Generated by smampc; private to smampc.c (included once). Read-only data. */\n"
        "#ifndef SMAMPC_DEFAULTS_H\n#define SMAMPC_DEFAULTS_H\n\n"
        + _array("smampc_default_p", m.p0, m.precision, _limit_rounding(m))
        + "\n"
        + _array("smampc_default_x0", m.x0, m.precision)
        + "\n#endif /* SMAMPC_DEFAULTS_H */\n"
    )


def _range_values(m: Manifest) -> dict[str, str]:
    """The header's physical-range constants: the manifest's ``state_ranges`` (written by
    :func:`smampc.adaptive.build_step_function`), else those of the default settings."""
    ranges = (m.extra or {}).get("state_ranges")
    if ranges is None:
        from smampc.adaptive.controller import AdaptiveGpcSettings
        from smampc.safety.state_ranges import c_range_constants

        ranges = c_range_constants(AdaptiveGpcSettings())
    return {k: repr(float(v)) for k, v in ranges.items()}


def _fill(template: str, values: Mapping[str, str]) -> str:
    out = template
    for key, val in values.items():
        out = out.replace(f"@{key}@", val)
    left = sorted(set(re.findall(r"@([A-Z_]+)@", out)))
    if left:
        raise RuntimeError(f"template placeholders without a value: {left}")
    return out


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _digest(step: Any, manifest: Manifest, tdir: Path, avoid_stack: bool) -> str:
    h = hashlib.sha256()
    parts: list[bytes] = [
        _GENERATOR_FORMAT.encode(),
        str(ca.CasadiMeta.version()).encode(),
        manifest.to_json().encode(),
        str(bool(avoid_stack)).encode(),
        step.serialize().encode(),
    ]
    parts += [(tdir / name).read_bytes() for name in (*_TEMPLATES, *_VERBATIM)]
    parts += [f"{k}->{v}".encode() for k, v in _VERBATIM.items()]  # the layout
    parts.append(Path(_emit.__file__).read_bytes())  # the second emitter's own source
    for p in parts:
        h.update(len(p).to_bytes(8, "little"))
        h.update(p)
    return h.hexdigest()


def _stamp_ok(out: Path, digest: str) -> tuple[bool, list[str]]:
    stamp = out / _STAMP
    try:
        data = json.loads(stamp.read_text())
    except (OSError, ValueError):
        return False, []
    if not isinstance(data, dict) or data.get("digest") != digest:
        return False, []
    files = data.get("files", {})
    if not isinstance(files, dict):
        return False, []
    for name, sha in files.items():
        try:
            if _sha((out / name).read_bytes()) != sha:
                return False, []
        except OSError:
            return False, []
    return True, sorted(files)


def _write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically through a temporary file of a unique name."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _written_before(out: Path) -> set[str]:
    """Names of the files an earlier generation wrote into ``out`` (its stamp's record)."""
    try:
        data = json.loads((out / _STAMP).read_text())
    except (OSError, ValueError):
        return set()
    if not isinstance(data, dict):
        return set()
    names = set(data.get("written", ())) | set(data.get("files", {}))
    return {n for n in names if isinstance(n, str)}


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``out/.smampc.lock`` (POSIX ``flock``; a no-op elsewhere).

    Two generations into one directory (two processes, or two threads) run one after the
    other; the lock file is never deleted (deleting it would let a third process lock a new
    inode while the second still holds the old one).
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows: unique temporaries only
        yield
        return
    with open(out / _LOCK, "a+b") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def check_out_dir(out_dir: str | os.PathLike[str]) -> Path:
    """``out_dir`` as an absolute path, refusing an empty one and one that is a file.

    Parameters
    ----------
    out_dir : path
        The output directory asked for (need not exist).

    Returns
    -------
    Path
        It, resolved.

    Raises
    ------
    ValueError
        If ``out_dir`` is empty (``""`` would mean the current directory) or names an
        existing file that is not a directory.
    """
    raw = os.fspath(out_dir)
    if not str(raw).strip():
        raise ValueError(f"out_dir={raw!r} is empty: name the output directory explicitly "
                         "(e.g. 'build/smampc_c')")
    out = Path(raw).resolve()
    if out.exists() and not out.is_dir():
        raise ValueError(f"out_dir={raw!r} is an existing file, not a directory")
    return out


def generate(
    step: Any,
    manifest: Mapping[str, Any] | Manifest,
    out_dir: str | os.PathLike[str],
    *,
    precision: str = "double",
    avoid_stack: bool = False,
    force: bool = False,
) -> GenerationResult:
    """Generate the C controller for ``step`` into ``out_dir``.

    Parameters
    ----------
    step : casadi.Function or ConstrainedStep
        ``smampc_step(x, y, w, p) -> (u, x_next, diag)`` (see :func:`check_step_function`),
        or the current-limited variant's halves (C active-set QP between them).
    manifest : mapping or Manifest
        Slices of ``x``/``p``/``diag``, ``NW``, ``x0``, ``p0`` (see :class:`Manifest`).
    out_dir : path
        Output directory (created; not empty, not a file). Only the files listed in the
        result, a ``.smampc_stamp.json`` (the record of every file codegen wrote there) and
        a ``.smampc.lock`` are written. An existing file that an earlier generation did not
        write is never overwritten (``FileExistsError``); concurrent generations into one
        directory take turns on the lock, and every file is replaced atomically.
    precision : {"double", "float"}
        C floating type (``casadi_real``) of the build.
    avoid_stack : bool
        CasADi's ``avoid_stack``: keep the core's intermediates in the state's work array
        (``sz_w`` grows) instead of local variables — for targets with a small stack.
    force : bool
        Regenerate even when the stamp says nothing changed.

    Returns
    -------
    GenerationResult
        ``skipped`` is True when the digest (Function serialization, manifest, precision,
        templates, CasADi version) and every file's hash were unchanged.

    Raises
    ------
    ValueError
        ``out_dir`` is empty or an existing file; invalid step or manifest.
    FileExistsError
        ``out_dir`` holds a file of a generated name that smampc did not write there.
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision={precision!r} must be one of {PRECISIONS}")
    if isinstance(step, ConstrainedStep):
        nx, nw, np_, nd = step.sizes()
    else:
        nx, nw, np_, nd = check_step_function(step)
    if isinstance(manifest, Manifest):
        if (manifest.nx, manifest.nw, manifest.np_, manifest.nd) != (nx, nw, np_, nd):
            have = (manifest.nx, manifest.nw, manifest.np_, manifest.nd)
            raise ValueError(
                f"manifest sizes (NX, NW, NP, ND) = {have} disagree with the step "
                f"Function's {(nx, nw, np_, nd)}"
            )
        m = manifest.with_precision(precision)
    else:
        m = Manifest.from_dict(manifest, nx=nx, np_=np_, nd=nd, nw=nw).with_precision(precision)
    out = check_out_dir(out_dir)
    tdir = templates_dir()
    digest = _digest(step, m, tdir, avoid_stack)
    out.mkdir(parents=True, exist_ok=True)
    with _locked(out):
        return _generate_locked(step, m, out, tdir, digest, precision=precision,
                                avoid_stack=avoid_stack, force=force)


def _thermal_defines(th: Any) -> str:
    """The header's thermal-protection constants (``SMAMPC_THERMAL`` 0 when the manifest's
    ``extra`` has no ``thermal`` entry)."""
    if not th:
        return "#define SMAMPC_THERMAL 0"
    return "\n".join([
        "#define SMAMPC_THERMAL 1",
        f"#define SMAMPC_THERMAL_T_AMB {float(th['t_amb'])!r}  /**< model ambient, °C */",
        f"#define SMAMPC_THERMAL_T_TRIP {float(th['t_trip'])!r}  /**< trip, °C */",
        f"#define SMAMPC_THERMAL_INV_TAU {float(th['inv_tau'])!r}  /**< 1/tau, 1/s */",
        f"#define SMAMPC_THERMAL_HEATING_GAIN {float(th['heating_gain'])!r}"
        "  /**< R'/G', K/A^2 */",
    ])


def _core_sources(step: Any, cores: list[Any], precision: str,
                  avoid_stack: bool) -> dict[str, bytes]:
    """Stage 1: the step's C — CasADi's ``smampc_core.c``/``.h`` and, for a plain step without
    ``avoid_stack``, the typed ``smampc_core_fast.c`` (omitted when the emitter declines)."""
    contents = _casadi_sources(cores, precision, avoid_stack)
    if not isinstance(step, ConstrainedStep) and not avoid_stack:
        fast = _fast_core(cores[0])
        if fast:
            contents[f"{CORE_NAME}_fast.c"] = fast
    for name in (f"{CORE_NAME}.c", f"{CORE_NAME}_fast.c"):
        if name in contents:
            contents[name] = _included_only(contents[name], name[:-2])
    return {f"{LIB_DIR}/{name}": data for name, data in contents.items()}


def _included_only(source: bytes, name: str) -> bytes:
    """``source`` (a core that ``smampc.c`` #includes) wrapped so that compiling the file on its
    own gives an empty unit: ``smampc.c`` defines ``SMAMPC_USE_FAST_CORE`` (0 or 1) before it
    includes the one core it selects, so only the selected core's text is ever compiled, and
    an IDE may compile every ``.c`` file of ``lib/`` without duplicate or missing symbols."""
    head = (f"/* {name}.c -- #included by smampc.c (which selects the core: SMAMPC_NO_FAST_CORE);\n"
            " * compiling this file on its own gives an empty unit. */\n"
            "#ifdef SMAMPC_USE_FAST_CORE\n").encode()
    return head + source + _STANDALONE_TU.format(name=name).encode()


def _template_values(step: Any, m: Manifest, cores: list[Any], *, precision: str,
                     fast: bool) -> dict[str, str]:
    """Stage 2: the ``@NAME@`` placeholders of the templates — sizes, precision, slices, the
    variant (plain or current-limited), the trace and thermal constants, the state ranges."""
    from smampc import __version__
    from smampc.adaptive.graph import TRACE_SYNC_RTOL

    constrained = isinstance(step, ConstrainedStep)
    extra = m.extra or {}
    values = {
        "SMAMPC_VERSION": m.smampc_version or __version__,
        "FUNCTION_NAME": " + ".join(str(c.name()) for c in cores),
        "CONSTRAINED": "1" if constrained else "0",
        "NU": str(step.nu if constrained else 1),
        "QP_MAX_ITER": str(step.max_iter if constrained else 1),
        "PRECISION": precision,
        "REAL": precision,
        "IS_DOUBLE": "1" if precision == "double" else "0",
        "NX": str(m.nx),
        "NW": str(m.nw),
        "NP": str(m.np_),
        "ND": str(m.nd),
        "SZ_ARG": str(max(c.sz_arg() for c in cores)),
        "SZ_RES": str(max(c.sz_res() for c in cores)),
        "SZ_IW": str(max(c.sz_iw() for c in cores)),
        "SZ_W": str(max(c.sz_w() for c in cores)),
        "SLICE_DEFINES": _slice_defines(m),
        "FAST_CORE": "1" if fast else "0",
        "TRACE_CARRIED": "1" if extra.get("trace_carried") else "0",
        "TRACE_SYNC_RTOL": repr(TRACE_SYNC_RTOL),
        "THERMAL_DEFINES": _thermal_defines(extra.get("thermal")),
    }
    values.update(_range_values(m))
    return values


def _project_files(tdir: Path, values: Mapping[str, str], m: Manifest) -> dict[str, bytes]:
    """Stage 3: the filled templates, the defaults header, the manifest and the verbatim
    files (hand-written C, examples, README)."""
    contents = {
        f"{LIB_DIR}/smampc.h": _fill((tdir / "smampc.h.in").read_text(), values).encode(),
        "Makefile": _fill((tdir / "Makefile.in").read_text(), values).encode(),
        "CMakeLists.txt": _fill((tdir / "CMakeLists.txt.in").read_text(), values).encode(),
        f"{LIB_DIR}/smampc_defaults.h": _defaults_header(m).encode(),
        "smampc_manifest.json": m.to_json().encode(),
    }
    for name, target in _VERBATIM.items():
        contents[target] = (tdir / name).read_bytes()
    return contents


def _refuse_foreign(out: Path, contents: Mapping[str, bytes], ours: set[str]) -> None:
    """Stage 4: refuse to overwrite a file an earlier generation did not write (unless it
    already holds the very bytes)."""
    foreign = sorted(n for n, data in contents.items()
                     if n not in ours and (out / n).exists()
                     and not ((out / n).is_file() and (out / n).read_bytes() == data))
    if foreign:
        raise FileExistsError(
            f"{out} holds {len(foreign)} file(s) smampc codegen did not write: "
            f"{', '.join(foreign)}; they are left alone (move them away, or choose an empty "
            "or a new output directory)")


def _write_project(out: Path, contents: Mapping[str, bytes], ours: set[str],
                   digest: str) -> None:
    """Stage 5: write every changed file atomically, then the stamp (digest, each file's
    hash, every name codegen ever wrote here)."""
    for name, data in contents.items():
        target = out / name
        if not (target.is_file() and target.read_bytes() == data):
            _write(target, data)
    _remove_stale(out, contents)
    stamp = {"digest": digest, "files": {n: _sha(d) for n, d in sorted(contents.items())},
             "written": sorted(ours | set(contents))}
    _write(out / _STAMP, (json.dumps(stamp, indent=1, sort_keys=True) + "\n").encode())


def _remove_stale(out: Path, contents: Mapping[str, bytes]) -> None:
    """Delete the files the previous generation wrote that this one does not (e.g. a layout
    change), but only those still holding the bytes it wrote (an edited file stays)."""
    try:
        previous = json.loads((out / _STAMP).read_text()).get("files", {})
    except (OSError, ValueError, AttributeError):
        return
    for name, sha in sorted(previous.items()):
        path = out / name
        if name in contents or not isinstance(sha, str) or not path.is_file():
            continue
        if _sha(path.read_bytes()) == sha:
            path.unlink()
            with contextlib.suppress(OSError):  # an emptied folder of the old layout
                path.parent.rmdir()


def _generate_locked(step: Any, m: Manifest, out: Path, tdir: Path, digest: str, *,
                     precision: str, avoid_stack: bool, force: bool) -> GenerationResult:
    """The body of :func:`generate`, run while holding the output directory's lock: skip
    when the stamp matches, else the stages above in order."""
    if not force:
        ok, names = _stamp_ok(out, digest)
        if ok:
            return GenerationResult(out, tuple(out / n for n in names), True, digest, m)
    cores = _core_functions(step)
    contents = _core_sources(step, cores, precision, avoid_stack)
    values = _template_values(step, m, cores, precision=precision,
                              fast=f"{LIB_DIR}/{CORE_NAME}_fast.c" in contents)
    contents.update(_project_files(tdir, values, m))
    ours = _written_before(out)
    _refuse_foreign(out, contents, ours)
    _write_project(out, contents, ours, digest)
    return GenerationResult(out, tuple(sorted(out / n for n in contents)), False, digest, m)
