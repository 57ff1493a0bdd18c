"""Files and the command line: what ``smampc`` writes, where, and how it fails.

``codegen`` refuses an empty ``--out`` and never overwrites a file it did not write; two
generations into one directory do not race; ``robustness`` checks its output directory before
the study; ``--connect-timeout`` bounds a server that is not a Dask scheduler; every CLI error
is one line on stderr with exit 2; ``reproduce`` publishes its results atomically and
``metrics.json`` names its run.
"""

from __future__ import annotations

import http.server
import json
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from importlib.metadata import version
from pathlib import Path

import pytest

from smampc import cli
from smampc.codegen import codegen_main, generate, reference_step_function

NW = 5


def _one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def _run_cli(*args: str, cwd: Path | None = None, timeout: float = 120.0
             ) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "smampc", *args], capture_output=True,
                          text=True, timeout=timeout, check=False, cwd=cwd)


@pytest.fixture(scope="module")
def step_and_manifest():
    return reference_step_function(nw=NW)


# ======================================================================== codegen --out
def test_codegen_refuses_an_empty_out_and_writes_nothing(tmp_path: Path) -> None:
    """``--out ""`` used to mean the current directory (it overwrote a README and a Makefile)."""
    (tmp_path / "README.md").write_text("my project\n")
    (tmp_path / "Makefile").write_text("all:\n\techo mine\n")
    before = sorted(p.name for p in tmp_path.iterdir())
    proc = _run_cli("codegen", "--out", "", cwd=tmp_path)
    assert proc.returncode == 2
    assert "empty" in _one_error_line(proc.stderr)
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert (tmp_path / "README.md").read_text() == "my project\n"


def test_codegen_never_overwrites_files_it_did_not_write(step_and_manifest, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    step, man = step_and_manifest
    out = tmp_path / "proj"
    out.mkdir()
    (out / "README.md").write_text("my notes\n")
    (out / "Makefile").write_text("all:\n")
    assert codegen_main(out, step=step, manifest=man) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "README.md" in line and "Makefile" in line and "did not write" in line
    assert (out / "README.md").read_text() == "my notes\n"
    assert (out / "Makefile").read_text() == "all:\n"
    assert not (out / "lib" / "smampc.c").exists()  # refused before writing anything
    with pytest.raises(FileExistsError, match=r"README\.md"):
        generate(step, man, out)
    # its own files it regenerates (a changed manifest, a hand-edited output)
    fresh = tmp_path / "fresh"
    first = generate(step, man, fresh)
    (fresh / "lib" / "smampc.c").write_text("edited")
    again = generate(step, dict(man, p0=[*man["p0"][:-1], 0.03]), fresh)
    assert not again.skipped
    assert (fresh / "lib" / "smampc.c").read_bytes() == (first.source).read_bytes()
    stamp = json.loads((fresh / ".smampc_stamp.json").read_text())
    assert set(stamp["written"]) == {p.name if p.parent == fresh else
                                     str(p.relative_to(fresh)) for p in first.files}


def test_concurrent_codegens_into_one_directory_do_not_race(
    step_and_manifest, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Four threads regenerate one directory at once (two manifests): no error, and the
    directory ends as one complete generation whose stamp matches every file. Every rename
    is slowed by 3 ms, which widens the window in which two writers of one file overlap (with
    a shared temporary name, one writer's rename then finds the temporary gone)."""
    import os

    real_replace = os.replace

    def slow_replace(src: object, dst: object) -> None:
        time.sleep(0.003)
        real_replace(src, dst)  # type: ignore[arg-type]

    monkeypatch.setattr(os, "replace", slow_replace)
    step, man = step_and_manifest
    out = tmp_path / "shared"
    variants = [man, dict(man, p0=[*man["p0"][:-1], 0.03])]
    errors: list[BaseException] = []

    def work(i: int) -> None:
        try:
            for k in range(4):
                generate(step, variants[(i + k) % 2], out, force=True)
        except BaseException as exc:  # reported by the assertion below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert not errors, errors
    assert not list(out.glob("*.tmp")) and not list(out.glob(".*.tmp"))
    last = generate(step, variants[0], out)  # skipped only if the directory is intact
    stamp = json.loads((out / ".smampc_stamp.json").read_text())
    import hashlib

    for name, sha in stamp["files"].items():
        assert hashlib.sha256((out / name).read_bytes()).hexdigest() == sha, name
    assert last.digest == stamp["digest"]


# ===================================================================== robustness --out
def test_robustness_out_that_is_a_file_fails_before_the_study(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import smampc.experiments.robustness as rob

    ran: list[int] = []

    def study(*args: object, **kwargs: object) -> list[dict[str, object]]:
        ran.append(1)
        return []

    monkeypatch.setattr(rob, "run_study", study)
    target = tmp_path / "report.txt"
    target.write_text("not a directory\n")
    rc = cli.main(["robustness", "--n", "1", "--scheduler", "synchronous", "--out",
                   str(target)])
    assert rc == 2
    assert "not a directory" in _one_error_line(capsys.readouterr().err)
    assert ran == []
    assert rob.robustness_main(n=1, out=target, scheduler="synchronous", workers=1,
                               seed=0) == 2
    assert ran == []


# ===================================================================== --connect-timeout
@pytest.fixture
def http_server() -> Iterator[str]:
    """A local HTTP server in a thread: it accepts TCP connections but is no Dask scheduler."""
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, format: str, *args: object) -> None:
            pass

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    th = threading.Thread(target=srv.serve_forever, daemon=True)
    th.start()
    try:
        yield f"tcp://127.0.0.1:{srv.server_address[1]}"
    finally:
        srv.shutdown()
        srv.server_close()


def test_connect_timeout_bounds_a_server_that_is_not_a_dask_scheduler(
    http_server: str, tmp_path: Path
) -> None:
    pytest.importorskip("distributed")
    from smampc.experiments.robustness import SchedulerUnavailableError, _connect

    outcome: list[BaseException | object] = []

    def connect() -> None:
        try:
            outcome.append(_connect(http_server, 2.0))
        except BaseException as exc:
            outcome.append(exc)

    t0 = time.perf_counter()
    th = threading.Thread(target=connect, daemon=True)
    th.start()
    th.join(timeout=60.0)
    wall = time.perf_counter() - t0
    assert not th.is_alive(), "a 2 s connect timeout did not bound an HTTP server (60 s)"
    (exc,) = outcome
    assert isinstance(exc, SchedulerUnavailableError), exc
    assert wall < 30.0  # 2 s + the probe thread's 1 s grace, on a loaded machine
    # the command: one line, exit 2
    try:
        proc = _run_cli("robustness", "--n", "1", "--scheduler", http_server,
                        "--connect-timeout", "2", "--out", str(tmp_path / "rob"),
                        timeout=300)
    except subprocess.TimeoutExpired:
        pytest.fail("--connect-timeout 2 did not bound an HTTP server: still waiting at 300 s")
    assert proc.returncode == 2, proc.stderr
    line = _one_error_line(proc.stderr)
    assert "no Dask scheduler" in line and http_server in line


def test_probe_accepts_a_real_scheduler() -> None:
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    from smampc.experiments.robustness import _probe

    with LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster:
        _probe(cluster.scheduler_address, 10.0)  # no exception


# ===================================================================== one-line errors
def _bad_invocations(tmp: Path) -> list[list[str]]:
    afile = tmp / "a_file"
    afile.write_text("x\n")
    return [
        ["plant", "--out", str(afile)],
        ["plant", "--out", ""],
        ["plant", "--seed", "-1", "--out", str(tmp / "p")],
        ["reproduce", "--out", str(afile)],
        ["reproduce", "--seed", "-3", "--out", str(tmp / "r")],
        ["codegen", "--out", ""],
        ["codegen", "--out", str(afile)],
        ["codegen", "--out", str(tmp / "c"), "--precision", "half"],
        ["codegen"],
        ["robustness", "--n", "0", "--scheduler", "synchronous", "--out", str(tmp / "b")],
        ["robustness", "--workers", "0", "--out", str(tmp / "b")],
        ["robustness", "--out", str(afile), "--scheduler", "synchronous"],
        ["robustness", "--n", "1", "--scheduler", "nonsense-address", "--out",
         str(tmp / "b")],
        ["no-such-command"],
        ["plant", "--seed", "abc"],
    ]


def test_every_cli_error_is_one_line_with_exit_2(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    for argv in _bad_invocations(tmp_path):
        try:
            rc = cli.main(argv)
        except SystemExit as exc:  # argparse's own errors
            rc = int(exc.code or 0)
        err = capsys.readouterr().err
        assert rc == 2, (argv, err)
        line = _one_error_line(err)
        assert line.startswith("smampc"), (argv, line)


def test_an_unexpected_exception_is_one_line_with_exit_2(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    import smampc.plant.demo as demo

    def broken(*args: object, **kwargs: object) -> bool:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(demo, "plant_demo", broken)
    monkeypatch.delenv("SMAMPC_DEBUG", raising=False)
    assert cli.main(["plant", "--out", str(tmp_path / "p")]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "No space left on device" in line and line.startswith("smampc plant: error:")
    monkeypatch.setenv("SMAMPC_DEBUG", "1")  # a developer gets the traceback
    with pytest.raises(OSError, match="No space"):
        cli.main(["plant", "--out", str(tmp_path / "p")])


def test_version_comes_from_the_package_metadata(capsys: pytest.CaptureFixture[str]) -> None:
    import smampc

    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"smampc {version('smampc')}"
    assert smampc.__version__ == version("smampc")


def test_a_missing_extra_is_named_in_one_line(monkeypatch: pytest.MonkeyPatch,
                                              tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "tqdm", None)  # as if tqdm were not installed
    rc = cli.main(["robustness", "--n", "1", "--scheduler", "synchronous", "--out",
                   str(tmp_path / "rob")])
    assert rc == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "'robustness'" in line and 'pip install "smampc[robustness]"' in line
    assert "tqdm" in line


# ======================================================================== reproduce
def _small_suite(monkeypatch: pytest.MonkeyPatch) -> None:
    """``reproduce`` on one experiment without bounds and with the quick identification
    (the real pipeline, shortened; the whole suite is tested in test_experiments.py)."""
    import smampc.experiments.reproduce as suite_mod

    real = suite_mod.run_suite

    def small(**kwargs: object):  # type: ignore[no-untyped-def]
        kwargs.update(experiments=("step",), bounds=False)
        return real(**kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(suite_mod, "run_suite", small)


@pytest.mark.slow
def test_reproduce_publishes_atomically_and_names_its_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from smampc import __version__
    from smampc.experiments import plotting, reproduce_main

    _small_suite(monkeypatch)
    out = tmp_path / "results"
    (out / "plant").mkdir(parents=True)
    (out / "plant" / "keep.png").write_bytes(b"another command's output")
    assert reproduce_main(out, quick=True, seed=4) == 0
    doc = json.loads((out / "metrics.json").read_text())
    run = doc["run"]
    assert run["seed"] == 4 and run["quick"] is True
    assert run["smampc_version"] == __version__
    assert len(run["id"]) > 12 and run["started_utc"] <= run["finished_utc"]
    assert run["id"] in (out / "report.md").read_text()
    csv = (out / "runs" / "step_gpc.csv").read_bytes()
    assert (out / "plant" / "keep.png").read_bytes() == b"another command's output"
    assert not [p for p in out.iterdir() if p.name.startswith(".partial-")]

    # a second run dies while writing its figures: the first run's results stay, complete
    def die(*args: object, **kwargs: object) -> object:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(plotting, "write_figures", die)
    rc = cli.main(["reproduce", "--quick", "--seed", "5", "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err
    errors = [ln for ln in err.splitlines() if ln.startswith("smampc reproduce:")]
    assert len(errors) == 1 and "No space left" in errors[0] and "Traceback" not in err
    assert json.loads((out / "metrics.json").read_text())["run"]["id"] == run["id"]
    assert (out / "runs" / "step_gpc.csv").read_bytes() == csv
    assert not [p for p in out.iterdir() if p.name.startswith(".partial-")]
