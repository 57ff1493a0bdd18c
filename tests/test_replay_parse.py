"""The ``replay`` example program parses its CSV strictly (smampc/codegen/templates/replay.c).

A trace line is exactly ``1 + SMAMPC_NW`` numbers separated by commas, optionally followed
by white space (CR/LF); anything else — trailing garbage, an extra or a missing column — is a
malformed line: a message on stderr naming the line number and exit status 2. The controller
is the small stand-in step of :func:`smampc.codegen.reference_step_function` (NW = 5).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from smampc.codegen import build_host, generate, parse_replay_output, reference_step_function
from tests.conftest import require_tool
from tests.test_codegen import NW, _csv, _trace

N_COLS = 2 + 9 + 6  # u, status, x[9], diag[6] of the stand-in step


@pytest.fixture(scope="module")
def replay_exe(tmp_path_factory) -> Path:
    require_tool("gcc")
    step, man = reference_step_function(nw=NW)
    root = tmp_path_factory.mktemp("replay_parse")
    gen = generate(step, man, root / "gen")
    build = build_host(gen.out_dir, root / "build", compiler="gcc")
    return build.executables["replay"]


def _run(exe: Path, path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(exe), str(path)], capture_output=True, text=True, check=False,
                          timeout=60)


def _good_rows(n: int) -> list[str]:
    y, w = _trace(21, n, bad=False)
    return [",".join(repr(float(v)) for v in [y[k], *w[k]]) for k in range(n)]


def test_valid_csv_exit_0(replay_exe, tmp_path):
    y, w = _trace(5, 40, bad=True)  # NaN, ±Inf and out-of-band samples: "nan", "inf", "-inf"
    csv = _csv(tmp_path / "trace.csv", y, w)
    proc = _run(replay_exe, csv)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    rows = parse_replay_output(proc.stdout)
    assert rows.shape == (40, N_COLS)


def test_tolerated_layout_gives_the_same_output(replay_exe, tmp_path):
    """CRLF line ends, blanks around the commas, comments, blank lines, no final newline."""
    good = _good_rows(6)
    plain = tmp_path / "plain.csv"
    plain.write_text("\n".join(good) + "\n")
    ref = _run(replay_exe, plain)
    assert ref.returncode == 0, ref.stderr
    loose = tmp_path / "loose.csv"
    lines = ["# header", good[0], "", good[1] + " \t", "  " + good[2].replace(",", " , "),
             "   ", good[3] + "\r", "#" + good[0], good[4], good[5]]
    loose.write_bytes("\r\n".join(lines).encode())  # the last line has no newline
    proc = _run(replay_exe, loose)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ref.stdout
    assert parse_replay_output(proc.stdout).shape == (6, N_COLS)


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        pytest.param(lambda s: s + "garbage", NW + 1, id="trailing_garbage"),
        pytest.param(lambda s: s.rsplit(",", 1)[0] + ",3.0garbage", NW + 1,
                     id="number_with_garbage"),
        pytest.param(lambda s: s + ",1.0", NW + 2, id="extra_column"),
        pytest.param(lambda s: s.rsplit(",", 1)[0], NW + 1, id="missing_column"),
        pytest.param(lambda s: s + ",", NW + 2, id="trailing_comma"),
        pytest.param(lambda s: s.replace(",", ",,", 1), 2, id="empty_field"),
        pytest.param(lambda s: s.replace(",", " ", 1), 1, id="space_separated"),
        pytest.param(lambda s: s.replace(",", ";"), 1, id="wrong_separator"),
        pytest.param(lambda s: s + " x", NW + 1, id="garbage_after_blank"),
        pytest.param(lambda s: "y," + s.split(",", 1)[1], 1, id="not_a_number"),
        pytest.param(lambda s: s.replace(",", ",\r", 1), 2, id="cr_inside_line"),
    ],
)
def test_malformed_line_exit_2(replay_exe, tmp_path, mutate, field):
    good = _good_rows(4)
    lines = ["# y, w_1..w_NW", good[0], good[1], mutate(good[2]), good[3]]
    csv = tmp_path / "bad.csv"
    csv.write_text("\n".join(lines) + "\n")
    proc = _run(replay_exe, csv)
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert f"line 4, field {field}:" in proc.stderr, proc.stderr
    assert f"expected {NW + 1} comma-separated numbers" in proc.stderr
    # the two samples before the malformed line were processed, nothing after it
    assert parse_replay_output(proc.stdout).shape == (2, N_COLS)


def test_nul_byte_and_overlong_line_exit_2(replay_exe, tmp_path):
    good = _good_rows(2)
    nul = tmp_path / "nul.csv"
    nul.write_bytes((good[0] + "\n" + good[1] + "\0junk\n").encode())
    proc = _run(replay_exe, nul)
    assert proc.returncode == 2 and "line 2: contains a NUL byte" in proc.stderr, proc.stderr
    long = tmp_path / "long.csv"
    long.write_text(good[0] + "\n" + good[1] + " " * 70000 + "\n")
    proc = _run(replay_exe, long)
    assert proc.returncode == 2 and "line 2: longer than" in proc.stderr, proc.stderr


def test_stdin_and_missing_file(replay_exe, tmp_path):
    good = _good_rows(3)
    proc = subprocess.run([str(replay_exe)], input="\n".join(good) + "\n", capture_output=True,
                          text=True, check=False, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert parse_replay_output(proc.stdout).shape == (3, N_COLS)
    proc = subprocess.run([str(replay_exe)], input=good[0] + ",1\n", capture_output=True,
                          text=True, check=False, timeout=60)
    assert proc.returncode == 2 and "<stdin>: line 1, field" in proc.stderr
    proc = _run(replay_exe, tmp_path / "absent.csv")
    assert proc.returncode == 2 and "cannot open" in proc.stderr
