"""Build and run the libFuzzer harness (``templates/fuzz/fuzz_step.c``) on a generated step.

The harness (copied into every generated directory as ``examples/fuzz/fuzz_step.c``) drives
sequences of measurements, reference changes and run-time parameter changes from the fuzzer's
bytes and aborts on any invariant failure (command non-finite or outside ``[u_min, u_max]``,
status not OK, a non-finite state, ``D ≤ 0``). Build it with clang's
``-fsanitize=fuzzer,address,undefined``.
"""

from __future__ import annotations

import os
import re
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from smampc._lib.validation import check_int, check_range
from smampc.codegen._build import STRICT_FLAGS, CompileError, find_compiler
from smampc.codegen._generate import EXAMPLES_DIR, library_dir, templates_dir

__all__ = ["FUZZ_FLAGS", "FuzzResult", "build_fuzzer", "run_fuzzer"]

#: sanitizers of the fuzz build
FUZZ_FLAGS: tuple[str, ...] = (
    "-g",
    "-fsanitize=fuzzer,address,undefined,float-divide-by-zero",
    "-fno-sanitize-recover=all",
)


@dataclass(frozen=True)
class FuzzResult:
    """Outcome of :func:`run_fuzzer`.

    Attributes
    ----------
    runs : int
        Inputs executed (libFuzzer's "Done N runs").
    crashed : bool
        A crash, sanitizer report or invariant failure (non-zero exit).
    seconds : float
        Wall-clock time of the run, s.
    returncode : int
        libFuzzer's exit status.
    log : str
        libFuzzer's stderr.
    """

    runs: int
    crashed: bool
    seconds: float
    returncode: int
    log: str


def build_fuzzer(
    source_dir: str | os.PathLike[str],
    build_dir: str | os.PathLike[str],
    *,
    compiler: str = "clang",
    opt: str = "-O2",
    extra_flags: Sequence[str] = (),
) -> Path:
    """Compile ``examples/fuzz/fuzz_step.c`` of a generated directory with libFuzzer and ASan/UBSan.

    Parameters
    ----------
    source_dir : path
        A directory written by :func:`~smampc.codegen.generate`.
    build_dir : path
        Output directory of the executable (created).
    compiler : str
        A compiler with libFuzzer (``-fsanitize=fuzzer``); default ``clang``.
    opt : str
        Optimisation flag.
    extra_flags : sequence of str
        Added to the compile line after :data:`FUZZ_FLAGS`.

    Returns
    -------
    Path
        The fuzzer executable.

    Raises
    ------
    CompileError
        If the compile fails (e.g. no libFuzzer runtime: Debian ``libclang-rt-14-dev``).
    """
    src = Path(source_dir).resolve()
    lib = library_dir(src)
    harness = src / EXAMPLES_DIR / "fuzz" / "fuzz_step.c"
    if not harness.is_file():  # a flat copy of the library: the package's harness
        harness = templates_dir() / "fuzz" / "fuzz_step.c"
    out = Path(build_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    cc = find_compiler(compiler)
    exe = out / "fuzz_step"
    cmd = [cc, *STRICT_FLAGS, opt, *FUZZ_FLAGS, *extra_flags, f"-I{lib}",
           str(harness), str(lib / "smampc.c"), "-lm", "-o", str(exe)]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise CompileError(cmd, proc.stderr + proc.stdout)
    return exe


def run_fuzzer(
    exe: str | os.PathLike[str],
    *,
    runs: int = 1_000_000,
    max_len: int = 48,
    seed: int = 1,
    timeout: float = 300.0,
    corpus_dir: str | os.PathLike[str] | None = None,
) -> FuzzResult:
    """Run the fuzzer for ``runs`` inputs (``-runs``, ``-max_len``, ``-seed``).

    Parameters
    ----------
    exe : path
        From :func:`build_fuzzer`.
    runs : int
        Number of inputs, ≥ 1.
    max_len : int
        Longest input in bytes (3 per sample, more for raw doubles), ≥ 4.
    seed : int
        libFuzzer's random seed (≥ 1; fixed for reproducibility).
    timeout : float
        Wall-clock limit for the whole run, s.
    corpus_dir : path, optional
        A corpus directory (created); crash artifacts go next to it.

    Returns
    -------
    FuzzResult
        Runs done, whether it crashed (non-zero exit), the time taken and libFuzzer's log.

    Raises
    ------
    ValueError
        If ``runs``, ``max_len``, ``seed`` or ``timeout`` is out of range.
    subprocess.TimeoutExpired
        If the run exceeds ``timeout``.
    """
    runs = check_int("runs", runs, 1)
    max_len = check_int("max_len", max_len, 4)
    seed = check_int("seed", seed, 1)
    timeout = check_range("timeout", timeout, 0.0, lo_open=True)
    exe_path = Path(exe).resolve()
    cmd = [str(exe_path), f"-runs={runs}", f"-max_len={max_len}", f"-seed={seed}",
           "-print_final_stats=1", f"-artifact_prefix={exe_path.parent}{os.sep}"]
    if corpus_dir is not None:
        Path(corpus_dir).mkdir(parents=True, exist_ok=True)
        cmd.append(str(corpus_dir))
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1", UBSAN_OPTIONS="print_stacktrace=1")
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=timeout,
                          env=env, stdin=subprocess.DEVNULL)
    seconds = time.perf_counter() - t0
    done = re.search(r"Done (\d+) runs", proc.stderr)
    n = int(done.group(1)) if done else 0
    return FuzzResult(n, proc.returncode != 0, seconds, proc.returncode, proc.stderr)
