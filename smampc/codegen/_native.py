"""A compiled backend for the Python controller: the step graph as a CPython extension module.

:class:`smampc.AdaptiveGpc` evaluates its CasADi step graph every sample. A call through
CasADi's virtual machine and its Python bindings costs far more than the same graph as C, and
the ctypes binding of the generated library (:class:`~smampc.codegen.CompiledController`) adds
a per-call overhead of its own (the README gives the measured times). This module compiles the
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

from smampc._lib.cache import compiler_id, user_cache_dir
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
#: costs the CPU time of several thousand CasADi steps, so short runs (most unit tests, a
#: single short experiment) never pay it and a long run pays only a fraction more than if it
#: had known its length in advance. A cached module is used from the first step.
COMPILE_AFTER_STEPS = 2000
#: optimisation and the floating-point contract of the build (bit-identical to CasADi)
_CFLAGS = ("-std=c99", "-O2", "-fPIC", "-ffp-contract=off", "-fno-fast-math",
           "-fno-semantic-interposition", "-w")
#: bump when the glue below changes in a way the digest of this file would not show
_FORMAT = "2"

_GLUE = r"""
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>
typedef double casadi_real;

@CORE@

#define N_IN @N_IN@
#define N_OUT @N_OUT@
static const Py_ssize_t nnz_in[N_IN + 1] = {@NNZ_IN@};
static const Py_ssize_t nnz_out[N_OUT + 1] = {@NNZ_OUT@};
static casadi_real zero_buf[1];

static int get_buf(PyObject *o, Py_buffer *b, Py_ssize_t n, int writable, int index) {
  const char *f;
  if (PyObject_GetBuffer(o, b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT |
                                   (writable ? PyBUF_WRITABLE : 0)) != 0)
    return -1;
  f = b->format;
  if (f != NULL && (f[0] == '@' || f[0] == '=' || (PY_LITTLE_ENDIAN && f[0] == '<'))) ++f;
  if (b->itemsize != 8 || f == NULL || strcmp(f, "d") != 0 || b->len != n * 8) {
    PyBuffer_Release(b);
    PyErr_Format(PyExc_ValueError,
                 "%s %d must be a C-contiguous float64 buffer of %zd values",
                 writable ? "output" : "input", writable ? index - N_IN : index, n);
    return -1;
  }
  return 0;
}

static int overlap(const Py_buffer *a, const Py_buffer *b) {
  const char *p = (const char *)a->buf, *q = (const char *)b->buf;
  return a->len > 0 && b->len > 0 && p < q + b->len && q < p + a->len;
}

/* call(in_0 … in_{N_IN-1}, out_0 … out_{N_OUT-1}): the Function's outputs for the inputs,
 * written into the output buffers (which must not overlap each other or the inputs). A
 * scalar input may be a float; every other argument is a float64 buffer of its exact size. */
static PyObject *call(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
  Py_buffer buf[N_IN + N_OUT + 1];
  int held[N_IN + N_OUT + 1];
  double scalar[N_IN + 1];
  const casadi_real *arg[N_IN + 1];
  casadi_real *res[N_OUT + 1];
  int i, j, ok = 0;
  (void)self;
  if (nargs != N_IN + N_OUT) {
    PyErr_Format(PyExc_TypeError, "call takes %d inputs and %d outputs (%zd given)", N_IN,
                 N_OUT, nargs);
    return NULL;
  }
  for (i = 0; i < N_IN + N_OUT; ++i) held[i] = 0;
  for (i = 0; i < N_IN; ++i) {
    PyObject *o = args[i];
    if (nnz_in[i] == 1 && (PyFloat_Check(o) || PyLong_Check(o))) {
      scalar[i] = PyFloat_AsDouble(o);
      if (scalar[i] == -1.0 && PyErr_Occurred()) goto done;
      arg[i] = &scalar[i];
      continue;
    }
    if (get_buf(o, &buf[i], nnz_in[i], 0, i) != 0) goto done;
    held[i] = 1;
    arg[i] = nnz_in[i] ? (const casadi_real *)buf[i].buf : zero_buf;
  }
  for (j = 0; j < N_OUT; ++j) {
    i = N_IN + j;
    if (get_buf(args[i], &buf[i], nnz_out[j], 1, i) != 0) goto done;
    held[i] = 1;
    res[j] = nnz_out[j] ? (casadi_real *)buf[i].buf : zero_buf;
  }
  for (j = N_IN; j < N_IN + N_OUT; ++j)
    for (i = 0; i < j; ++i)
      if (held[i] && overlap(&buf[i], &buf[j])) {
        PyErr_SetString(PyExc_ValueError,
                        "output buffers must not overlap each other or the inputs");
        goto done;
      }
  @CORE_NAME@(arg, res);
  ok = 1;
done:
  for (i = 0; i < N_IN + N_OUT; ++i)
    if (held[i]) PyBuffer_Release(&buf[i]);
  if (!ok) return NULL;
  Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
  {"call", (PyCFunction)(void (*)(void))call, METH_FASTCALL,
   "call(inputs..., outputs...) -> None"},
  {NULL, NULL, 0, NULL}
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "@MODULE@", NULL, -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit_@MODULE@(void) {
  PyObject *m = PyModule_Create(&module);
  if (m == NULL) return NULL;
  if (PyModule_AddIntConstant(m, "N_IN", N_IN) || PyModule_AddIntConstant(m, "N_OUT", N_OUT) ||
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
    """Where compiled steps are kept: the ``compiled-steps`` subdirectory of
    :func:`smampc._lib.cache.user_cache_dir` (``$SMAMPC_CACHE_DIR``, else the user's cache
    directory). Never the package or the working directory.

    Returns
    -------
    Path
        The directory (not created here).
    """
    return user_cache_dir() / "compiled-steps"


_compiler_id = compiler_id


def _python_include() -> Path | None:
    inc = sysconfig.get_paths().get("include")
    if inc and (Path(inc) / "Python.h").is_file():
        return Path(inc)
    return None


def native_available(compiler: str | None = None) -> bool:
    """Whether a compiled step can be built here.

    Parameters
    ----------
    compiler : str, optional
        A compiler name or path; default: :func:`~smampc.codegen.find_compiler`'s search.

    Returns
    -------
    bool
        True with a C compiler, ``Python.h`` and a POSIX platform (Linux, macOS, other
        Unixes).
    """
    if os.name != "posix" or _python_include() is None:
        return False
    try:
        find_compiler(compiler)
    except RuntimeError:
        return False
    return True


def _check_signature(fn: Any) -> tuple[list[int], list[int]]:
    """``(nnz of each input, nnz of each output)``; every one a dense column vector."""
    if not isinstance(fn, ca.Function) or not fn.is_a("SXFunction"):
        raise TypeError(f"fn must be a casadi SX Function, got {type(fn).__name__}")
    for kind, n, sp, names in (("input", fn.n_in(), fn.sparsity_in, fn.name_in()),
                               ("output", fn.n_out(), fn.sparsity_out, fn.name_out())):
        for i in range(n):
            s = sp(i)
            if s.nnz() and (s.size2() != 1 or not s.is_dense()):
                raise ValueError(f"{fn.name()} {kind} {names[i]!r} must be a dense column "
                                 f"vector, got {s.size1()}x{s.size2()} with {s.nnz()} nonzeros")
    return ([fn.nnz_in(i) for i in range(fn.n_in())],
            [fn.nnz_out(i) for i in range(fn.n_out())])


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


class CompiledFunction:
    """An SX Function compiled into an extension module; call it like the Function.

    ``f(*inputs) -> [out_0, out_1, …]`` (a single output alone, as CasADi returns it): each a
    new 1-D float64 array, a scalar one a float, holding the same values, to the bit, as
    ``fn(*inputs)``. Inputs are float64
    arrays of their exact sizes (others are converted), a scalar input may be a float.
    Made by :func:`compile_step` (it loads the module and checks its sizes).

    Parameters
    ----------
    module : module
        The loaded extension module (``N_IN``, ``N_OUT``, ``call``).
    path : Path
        The shared object it was loaded from.
    digest : str
        Its cache key.
    nnz_in, nnz_out : list of int
        Sizes of the Function's inputs and outputs.

    Raises
    ------
    ImportError
        If the module's numbers of inputs and outputs differ from the Function's.

    Attributes
    ----------
    path : Path
        The shared object.
    digest : str
        Its cache key.
    nnz_in, nnz_out : tuple of int
        Sizes of the inputs and outputs.
    """

    def __init__(self, module: Any, path: Path, digest: str, nnz_in: list[int],
                 nnz_out: list[int]) -> None:
        if (int(module.N_IN), int(module.N_OUT)) != (len(nnz_in), len(nnz_out)):
            raise ImportError(f"{path}: its numbers of inputs and outputs differ from the "
                              "Function's")
        self._call = module.call
        self.path = path
        self.digest = digest
        self.nnz_in = tuple(nnz_in)
        self.nnz_out = tuple(nnz_out)

    def __call__(self, *inputs: Any) -> Any:
        outs = [np.empty(n) for n in self.nnz_out]
        try:
            self._call(*inputs, *outs)
        except (ValueError, TypeError, BufferError):
            # not float64 / not contiguous (e.g. a list, a float32 array or a strided view):
            # convert and retry once; a wrong size is refused again by the C
            conv = [v if isinstance(v, float) else _f64(v) for v in inputs]
            self._call(*conv, *outs)
        # as CasADi: a scalar output as a scalar (a float), a single output alone
        res = [float(o[0]) if o.shape == (1,) else o for o in outs]
        return res[0] if len(res) == 1 else res


class CompiledStep(CompiledFunction):
    """A step Function ``(x, y, w, p) -> (u, x_next, diag)`` compiled; returns ``u`` as a
    float (the others as new arrays), as :class:`smampc.AdaptiveGpc` uses it."""

    def __call__(self, *inputs: Any) -> Any:
        x, y, w, p = inputs
        u = np.empty(1)
        xn = np.empty(self.nnz_out[1])
        dg = np.empty(self.nnz_out[2])
        try:
            self._call(x, y, w, p, u, xn, dg)
        except (ValueError, TypeError, BufferError):
            self._call(_f64(x), float(y), _f64(w), _f64(p), u, xn, dg)
        return float(u[0]), xn, dg


def _is_step(fn: Any) -> bool:
    return (fn.name_in() == ["x", "y", "w", "p"] and fn.name_out() == ["u", "x_next", "diag"]
            and fn.nnz_in(1) == 1 and fn.nnz_out(0) == 1)


def _f64(v: Any) -> NDArray[np.float64]:
    return np.ascontiguousarray(v, dtype=np.float64).ravel()


_LOADED: dict[str, CompiledFunction] = {}


def _module_name(digest: str) -> str:
    return f"_smampc_fn_{digest[:20]}"


def _load(path: Path, digest: str, fn: Any) -> CompiledFunction:
    name = _module_name(digest)
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    spec = importlib.util.spec_from_file_location(name, str(path), loader=loader)
    if spec is None:
        raise ImportError(f"cannot load {path}")
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    if getattr(mod, "DIGEST", None) != digest:
        raise ImportError(f"{path} is not the module of digest {digest}")
    nnz_in, nnz_out = _check_signature(fn)
    cls = CompiledStep if _is_step(fn) else CompiledFunction
    return cls(mod, path, digest, nnz_in, nnz_out)


def _paths(digest: str, cache: Path) -> Path:
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    return cache / f"{_module_name(digest)}{suffix}"


def compile_step(fn: Any, *, cache: str | os.PathLike[str] | None = None,
                 compiler: str | None = None, load_only: bool = False) -> Any:
    """The SX Function ``fn`` compiled: loaded from the cache, or built and cached.

    Parameters
    ----------
    fn : casadi.Function
        An SX Function with dense column-vector inputs and outputs: a step
        ``(x, y, w, p) -> (u, x_next, diag)`` gives a :class:`CompiledStep`, any other a
        :class:`CompiledFunction`.
    cache : path, optional
        Cache directory (default :func:`cache_dir`).
    compiler : str, optional
        C compiler (default :func:`smampc.codegen.find_compiler`: ``$CC``, cc, gcc, clang).
    load_only : bool
        Only load an already cached module: return None instead of compiling.

    Returns
    -------
    CompiledStep, CompiledFunction or None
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
    nnz_in, nnz_out = _check_signature(fn)
    cc = find_compiler(compiler)
    digest = _digest(fn, cc)
    hit = _LOADED.get(digest)
    if hit is not None:
        return hit
    cdir = Path(cache) if cache is not None else cache_dir()
    target = _paths(digest, cdir)
    if target.is_file():
        try:
            _LOADED[digest] = _load(target, digest, fn)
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
    src = (_GLUE.replace("@CORE@", core).replace("@CORE_NAME@", "core")
           .replace("@N_IN@", str(len(nnz_in))).replace("@N_OUT@", str(len(nnz_out)))
           .replace("@NNZ_IN@", ", ".join(map(str, nnz_in)) or "0")
           .replace("@NNZ_OUT@", ", ".join(map(str, nnz_out)) or "0")
           .replace("@MODULE@", _module_name(digest)).replace("@DIGEST@", digest))
    cdir.mkdir(parents=True, exist_ok=True)
    link = ["-shared"] if sys.platform != "darwin" else ["-bundle", "-undefined",
                                                          "dynamic_lookup"]
    with tempfile.TemporaryDirectory(prefix="build-", dir=cdir) as tmp:
        c_file = Path(tmp) / "fn.c"
        c_file.write_text(src)
        so = Path(tmp) / target.name
        cmd = [cc, *_CFLAGS, f"-I{inc}", *link, "-o", str(so), str(c_file), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise CompileError(cmd, proc.stderr + proc.stdout)
        os.replace(so, target)  # atomic: a concurrent process sees the old file or this one
    _LOADED[digest] = _load(target, digest, fn)
    return _LOADED[digest]


#: CasADi steps taken per graph digest in this process (the ``auto`` mode's counter)
_STEPS_SEEN: dict[str, int] = {}


class StepBackend:
    """An SX Function, evaluated by its compiled module where possible, else by CasADi.

    ``backend(*inputs)`` returns what the Function returns — for a step
    ``(x, y, w, p) -> (u, x_next, diag)`` — as arrays (``u`` a float for a step) from the
    compiled module, as DMs from CasADi: pass them through
    ``np.asarray(·, dtype=float).ravel()`` or ``float``.

    Parameters
    ----------
    fn : casadi.Function
        The graph as it stands (the compiled module is built from it).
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
        self._compiled: Any = None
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
        try:
            if self._digest is None:
                # (checked once per backend: a PATH search every step would cost more than
                # the step)
                if not native_available():
                    self._tried = True
                    return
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

    def __call__(self, *inputs: Any) -> Any:
        if self._compiled is None and not self._tried:
            self._try_compiled()
        if self._compiled is not None:
            return self._compiled(*inputs)
        return self.fn(*inputs)
