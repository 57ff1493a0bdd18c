"""A compiled backend for the Python controller: the step graph as a CPython extension module.

:class:`smampc.AdaptiveGpc` evaluates its CasADi step graph every sample. CasADi's virtual
machine and its Python bindings cost ≈ 100–250 µs per call for the adaptive step; the same
graph as C costs ≈ 0.5 µs, and the ctypes binding of the generated library
(:class:`~smampc.codegen.CompiledController`) adds ≈ 6 µs per call. This module compiles the
graph *as it stands at run time* into a small CPython extension module:

* the step's C is :func:`smampc.codegen._emit.emit_sx_c` of the very Function Python would
  call (the typed single-assignment C the generated project compiles; every operation the same
  IEEE operation in the same order as CasADi's virtual machine, so the results are the same to
  the bit);
* a hand-written ``METH_FASTCALL`` entry point (the C API, no ctypes, no numpy C API) takes the
  state, measurement, preview and parameters as float64 buffers and writes the next state and
  the diagnostics into caller-provided arrays;
* it is compiled with the host's C compiler at ``-O2`` with ``-ffp-contract=off`` and never
  ``-ffast-math`` (no fused multiply–add, no reassociation: bit-identical to CasADi);
* the shared object is cached in the user's cache directory (:func:`cache_dir`; never inside
  the package or the working directory) under the SHA-256 of the serialized Function, the
  emitter's and this module's sources, the Python ABI and the compiler, so a changed graph is
  rebuilt and an unchanged one is loaded in milliseconds.

:class:`StepBackend` is what the controller calls: it starts on CasADi and moves to the
compiled module when one can be had (see :data:`COMPILE_AFTER_STEPS`); both give the same
numbers to the bit, so the switch is invisible in the results. The environment variable
``SMAMPC_BACKEND`` selects ``auto`` (default), ``casadi`` (never compile) or ``compiled``
(compile at construction and fail loudly if that is impossible).
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import os
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from smampc.codegen import _emit
from smampc.codegen._build import CompileError, find_compiler

__all__ = [
    "BACKENDS",
    "COMPILE_AFTER_STEPS",
    "CompiledStep",
    "StepBackend",
    "cache_dir",
    "compile_step",
    "native_available",
]

#: values of ``SMAMPC_BACKEND`` (and of :class:`StepBackend`'s ``mode``)
BACKENDS = ("auto", "casadi", "compiled")
#: in ``auto`` mode a graph without a cached module is compiled once this many steps of it
#: (counted over every controller of this process with the same graph) ran on CasADi: a build
#: costs ≈ 1–2 s of CPU, ≈ 10⁴ CasADi steps, so short runs (most unit tests, a single short
#: experiment) never pay it and a long run pays at most ≈ 20 % more than if it had known its
#: length in advance. A cached module is used from the first step.
COMPILE_AFTER_STEPS = 2000
#: optimisation and the floating-point contract of the build (bit-identical to CasADi)
_CFLAGS = ("-std=c99", "-O2", "-fPIC", "-ffp-contract=off", "-fno-fast-math",
           "-fno-semantic-interposition", "-w")
#: bump when the glue below changes in a way the digest of this file would not show
_FORMAT = "1"

_GLUE = r"""
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>
typedef double casadi_real;

@CORE@

#define NX @NX@
#define NW @NW@
#define NP @NP@
#define ND @ND@

static int get_buf(PyObject *o, Py_buffer *b, Py_ssize_t n, int writable, const char *what) {
  const char *f;
  if (PyObject_GetBuffer(o, b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT |
                                   (writable ? PyBUF_WRITABLE : 0)) != 0)
    return -1;
  f = b->format;
  if (f != NULL && (f[0] == '@' || f[0] == '=' || (PY_LITTLE_ENDIAN && f[0] == '<'))) ++f;
  if (b->itemsize != 8 || f == NULL || strcmp(f, "d") != 0 || b->len != n * 8) {
    PyBuffer_Release(b);
    PyErr_Format(PyExc_ValueError, "%s must be a C-contiguous float64 buffer of %zd values",
                 what, n);
    return -1;
  }
  return 0;
}

static int overlap(const Py_buffer *a, const Py_buffer *b) {
  const char *p = (const char *)a->buf, *q = (const char *)b->buf;
  return a->len > 0 && b->len > 0 && p < q + b->len && q < p + a->len;
}

/* step(x, y, w, p, x_next, diag) -> u: the graph's (u, x_next, diag) for (x, y, w, p);
 * x_next and diag are written in place and must not overlap the inputs. */
static PyObject *step(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
  Py_buffer bx, bw, bp, bxn, bd;
  double y, u = 0.0;
  const casadi_real *arg[4];
  casadi_real *res[3];
  (void)self;
  if (nargs != 6) {
    PyErr_SetString(PyExc_TypeError, "step(x, y, w, p, x_next, diag) takes 6 arguments");
    return NULL;
  }
  y = PyFloat_AsDouble(args[1]);
  if (y == -1.0 && PyErr_Occurred()) return NULL;
  if (get_buf(args[0], &bx, NX, 0, "x") != 0) return NULL;
  if (get_buf(args[2], &bw, NW, 0, "w") != 0) goto fail_x;
  if (get_buf(args[3], &bp, NP, 0, "p") != 0) goto fail_w;
  if (get_buf(args[4], &bxn, NX, 1, "x_next") != 0) goto fail_p;
  if (get_buf(args[5], &bd, ND, 1, "diag") != 0) goto fail_xn;
  if (overlap(&bxn, &bd) || overlap(&bxn, &bx) || overlap(&bxn, &bw) || overlap(&bxn, &bp) ||
      overlap(&bd, &bx) || overlap(&bd, &bw) || overlap(&bd, &bp)) {
    PyErr_SetString(PyExc_ValueError, "x_next and diag must not overlap each other or the inputs");
    goto fail_d;
  }
  arg[0] = (const casadi_real *)bx.buf;
  arg[1] = &y;
  arg[2] = (const casadi_real *)bw.buf;
  arg[3] = (const casadi_real *)bp.buf;
  res[0] = &u;
  res[1] = (casadi_real *)bxn.buf;
  res[2] = (casadi_real *)bd.buf;
  core(arg, res);
  PyBuffer_Release(&bd);
  PyBuffer_Release(&bxn);
  PyBuffer_Release(&bp);
  PyBuffer_Release(&bw);
  PyBuffer_Release(&bx);
  return PyFloat_FromDouble(u);
fail_d:
  PyBuffer_Release(&bd);
fail_xn:
  PyBuffer_Release(&bxn);
fail_p:
  PyBuffer_Release(&bp);
fail_w:
  PyBuffer_Release(&bw);
fail_x:
  PyBuffer_Release(&bx);
  return NULL;
}

static PyMethodDef methods[] = {
  {"step", (PyCFunction)(void (*)(void))step, METH_FASTCALL,
   "step(x, y, w, p, x_next, diag) -> u"},
  {NULL, NULL, 0, NULL}
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "@MODULE@", NULL, -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit_@MODULE@(void) {
  PyObject *m = PyModule_Create(&module);
  if (m == NULL) return NULL;
  if (PyModule_AddIntConstant(m, "NX", NX) || PyModule_AddIntConstant(m, "NW", NW) ||
      PyModule_AddIntConstant(m, "NP", NP) || PyModule_AddIntConstant(m, "ND", ND) ||
      PyModule_AddStringConstant(m, "DIGEST", "@DIGEST@")) {
    Py_DECREF(m);
    return NULL;
  }
  return m;
}
"""

_IN_NAMES = ["x", "y", "w", "p"]
_OUT_NAMES = ["u", "x_next", "diag"]


def cache_dir() -> Path:
    """Where compiled steps are kept: ``$SMAMPC_CACHE_DIR``, else the user's cache directory.

    ``$XDG_CACHE_HOME/smampc`` (default ``~/.cache/smampc``) on Linux and other Unixes,
    ``~/Library/Caches/smampc`` on macOS, ``%LOCALAPPDATA%\\smampc`` on Windows; the modules
    are in its ``compiled-steps`` subdirectory. Never the package or the working directory.
    """
    env = os.environ.get("SMAMPC_CACHE_DIR")
    if env:
        base = Path(env)
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches" / "smampc"
    elif os.name == "nt":
        base = Path(os.environ.get("LOCALAPPDATA", str(Path.home()))) / "smampc"
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        base = (Path(xdg) if xdg else Path.home() / ".cache") / "smampc"
    return base / "compiled-steps"


_COMPILER_ID: dict[str, str] = {}


def _compiler_id(cc: str) -> str:
    """``cc --version``'s first line (memoised): part of the cache key."""
    if cc not in _COMPILER_ID:
        try:
            out = subprocess.run([cc, "--version"], capture_output=True, text=True,
                                 check=False, timeout=30).stdout
        except (OSError, subprocess.SubprocessError):
            out = ""
        _COMPILER_ID[cc] = cc + "|" + (out.splitlines()[0] if out else "")
    return _COMPILER_ID[cc]


def _python_include() -> Path | None:
    inc = sysconfig.get_paths().get("include")
    if inc and (Path(inc) / "Python.h").is_file():
        return Path(inc)
    return None


def native_available(compiler: str | None = None) -> bool:
    """True when a compiled step can be built here: a C compiler, ``Python.h``, a POSIX
    platform (Linux, macOS, other Unixes)."""
    if os.name != "posix" or _python_include() is None:
        return False
    try:
        find_compiler(compiler)
    except RuntimeError:
        return False
    return True


def _check_signature(fn: Any) -> tuple[int, int, int, int]:
    if not isinstance(fn, ca.Function) or not fn.is_a("SXFunction"):
        raise TypeError(f"fn must be a casadi SX Function, got {type(fn).__name__}")
    if fn.name_in() != _IN_NAMES or fn.name_out() != _OUT_NAMES:
        raise ValueError(f"fn has inputs {fn.name_in()} and outputs {fn.name_out()}; a step "
                         f"has inputs {_IN_NAMES} and outputs {_OUT_NAMES}")
    for i in range(4):
        if not fn.sparsity_in(i).is_dense() or fn.size2_in(i) != 1:
            raise ValueError(f"step input {_IN_NAMES[i]!r} must be a dense column vector")
    for i in range(3):
        if not fn.sparsity_out(i).is_dense() or fn.size2_out(i) != 1:
            raise ValueError(f"step output {_OUT_NAMES[i]!r} must be a dense column vector")
    if fn.nnz_in(1) != 1 or fn.nnz_out(0) != 1 or fn.nnz_out(1) != fn.nnz_in(0):
        raise ValueError("step input 'y' and output 'u' must be scalars, x_next the size of x")
    return fn.nnz_in(0), fn.nnz_in(2), fn.nnz_in(3), fn.nnz_out(2)


def _digest(fn: Any, cc: str) -> str:
    h = hashlib.sha256()
    parts = [
        _FORMAT,
        str(ca.CasadiMeta.version()),
        sys.version,
        str(sysconfig.get_config_var("EXT_SUFFIX")),
        _compiler_id(cc),
        " ".join(_CFLAGS),
        Path(_emit.__file__).read_text(),
        Path(__file__).read_text(),
        fn.serialize(),
    ]
    for p in parts:
        b = p.encode()
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)
    return h.hexdigest()


class CompiledStep:
    """A step Function compiled into an extension module; call it like the Function.

    ``step(x, y, w, p) -> (u, x_next, diag)`` with ``u`` a float and ``x_next``, ``diag`` new
    float64 arrays — the same values, to the bit, as ``fn(x, y, w, p)``.

    Attributes
    ----------
    path : Path
        The shared object.
    digest : str
        Its cache key.
    sizes : tuple of int
        ``(NX, NW, NP, ND)``.
    """

    def __init__(self, module: Any, path: Path, digest: str) -> None:
        self._step = module.step
        self.path = path
        self.digest = digest
        self.sizes = (int(module.NX), int(module.NW), int(module.NP), int(module.ND))
        self._nx, self._nd = self.sizes[0], self.sizes[3]

    def __call__(self, x: Any, y: float, w: Any, p: Any
                 ) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
        xn = np.empty(self._nx)
        dg = np.empty(self._nd)
        try:
            u = self._step(x, y, w, p, xn, dg)
        except (ValueError, TypeError, BufferError):
            # not float64 / not contiguous (e.g. a list, a float32 or a strided view): convert
            # once and retry; a wrong length is still refused by the C
            u = self._step(_f64(x), float(y), _f64(w), _f64(p), xn, dg)
        return u, xn, dg


def _f64(v: Any) -> NDArray[np.float64]:
    return np.ascontiguousarray(v, dtype=np.float64).ravel()


_LOADED: dict[str, CompiledStep] = {}


def _module_name(digest: str) -> str:
    return f"_smampc_step_{digest[:20]}"


def _load(path: Path, digest: str) -> CompiledStep:
    name = _module_name(digest)
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    spec = importlib.util.spec_from_file_location(name, str(path), loader=loader)
    if spec is None:
        raise ImportError(f"cannot load {path}")
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    if getattr(mod, "DIGEST", None) != digest:
        raise ImportError(f"{path} is not the module of digest {digest}")
    return CompiledStep(mod, path, digest)


def _paths(digest: str, cache: Path) -> Path:
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    return cache / f"{_module_name(digest)}{suffix}"


def compile_step(fn: Any, *, cache: str | os.PathLike[str] | None = None,
                 compiler: str | None = None, load_only: bool = False) -> CompiledStep | None:
    """The step Function ``fn`` as a :class:`CompiledStep`: loaded, or built and cached.

    Parameters
    ----------
    fn : casadi.Function
        An SX step ``(x, y, w, p) -> (u, x_next, diag)`` (dense column vectors).
    cache : path, optional
        Cache directory (default :func:`cache_dir`).
    compiler : str, optional
        C compiler (default :func:`smampc.codegen.find_compiler`: ``$CC``, cc, gcc, clang).
    load_only : bool
        Only load an already cached module: return None instead of compiling.

    Returns
    -------
    CompiledStep or None
        None only with ``load_only`` and nothing cached.

    Raises
    ------
    RuntimeError
        If no compiler or no ``Python.h`` is available.
    CompileError
        If the compiler fails.
    smampc.codegen._emit.UnsupportedOperation
        If the graph has an operation the emitter does not translate.
    """
    nx, nw, np_, nd = _check_signature(fn)
    cc = find_compiler(compiler)
    digest = _digest(fn, cc)
    hit = _LOADED.get(digest)
    if hit is not None:
        return hit
    cdir = Path(cache) if cache is not None else cache_dir()
    target = _paths(digest, cdir)
    if target.is_file():
        try:
            _LOADED[digest] = _load(target, digest)
            return _LOADED[digest]
        except ImportError:
            if load_only:
                return None  # a damaged file: rebuilt on the next compiling call
    if load_only:
        return None
    inc = _python_include()
    if inc is None or os.name != "posix":
        raise RuntimeError("no Python.h for this interpreter (install the Python development "
                           "headers, e.g. python3-dev) or not a POSIX platform")
    core = _emit.emit_sx_c(fn, "core")
    src = (_GLUE.replace("@CORE@", core).replace("@NX@", str(nx)).replace("@NW@", str(nw))
           .replace("@NP@", str(np_)).replace("@ND@", str(nd))
           .replace("@MODULE@", _module_name(digest)).replace("@DIGEST@", digest))
    cdir.mkdir(parents=True, exist_ok=True)
    link = ["-shared"] if sys.platform != "darwin" else ["-bundle", "-undefined",
                                                          "dynamic_lookup"]
    with tempfile.TemporaryDirectory(prefix="build-", dir=cdir) as tmp:
        c_file = Path(tmp) / "step.c"
        c_file.write_text(src)
        so = Path(tmp) / target.name
        cmd = [cc, *_CFLAGS, f"-I{inc}", *link, "-o", str(so), str(c_file), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise CompileError(cmd, proc.stderr + proc.stdout)
        os.replace(so, target)  # atomic: a concurrent process sees the old file or this one
    _LOADED[digest] = _load(target, digest)
    return _LOADED[digest]


#: CasADi steps taken per graph digest in this process (the ``auto`` mode's counter)
_STEPS_SEEN: dict[str, int] = {}


class StepBackend:
    """The step Function, evaluated by the compiled module where possible, else by CasADi.

    ``backend(x, y, w, p) -> (u, x_next, diag)`` (``u`` a float or a 1×1 DM, the others
    arrays or DMs: pass them through ``np.asarray(·, dtype=float).ravel()``).

    Parameters
    ----------
    fn : casadi.Function
        The step graph as it stands (the compiled module is built from it).
    mode : {"auto", "casadi", "compiled"}, optional
        Default ``$SMAMPC_BACKEND`` or ``"auto"``. ``auto``: a cached module from the first
        step, otherwise CasADi until the graph has run :data:`COMPILE_AFTER_STEPS` steps in
        this process, then compile (if :func:`native_available`; a failed build stays on
        CasADi for good); ``casadi``: never compile; ``compiled``: compile now, raising if
        impossible.

    Attributes
    ----------
    name : str
        ``"compiled"`` or ``"casadi"``: what the next call uses.
    """

    def __init__(self, fn: Any, mode: str | None = None) -> None:
        mode = os.environ.get("SMAMPC_BACKEND", "auto") if mode is None else mode
        if mode not in BACKENDS:
            raise ValueError(f"backend mode={mode!r} is outside the allowed set {BACKENDS}")
        self.fn = fn
        self.mode = mode
        self._compiled: CompiledStep | None = None
        self._digest: str | None = None
        self._tried = mode == "casadi"
        if mode == "compiled":
            self._compiled = compile_step(fn)
            self._tried = True

    @property
    def name(self) -> str:
        """``"compiled"`` when the compiled module is in use, else ``"casadi"``."""
        return "compiled" if self._compiled is not None else "casadi"

    def _try_compiled(self) -> None:
        # auto mode: load a cached module at once, build one after enough CasADi steps
        if not native_available():
            self._tried = True
            return
        try:
            if self._digest is None:
                self._digest = _digest(self.fn, find_compiler())
                self._compiled = compile_step(self.fn, load_only=True)
                if self._compiled is not None:
                    self._tried = True
                    return
            n = _STEPS_SEEN.get(self._digest, 0) + 1
            _STEPS_SEEN[self._digest] = n
            if n >= COMPILE_AFTER_STEPS:
                self._tried = True
                self._compiled = compile_step(self.fn)
        except (RuntimeError, OSError, ImportError, ValueError):
            # no usable compiler or cache (read-only home, a failed build, an operation the
            # emitter lacks): CasADi is always right
            self._tried = True
            self._compiled = None

    def __call__(self, x: Any, y: float, w: Any, p: Any) -> Any:
        if self._compiled is None and not self._tried:
            self._try_compiled()
        if self._compiled is not None:
            return self._compiled(x, y, w, p)
        return self.fn(x, y, w, p)
