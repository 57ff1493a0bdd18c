"""The wheel is the product: build it, install it into a fresh venv outside the checkout, and
use it there as a user would (``smampc codegen`` + ``make``, ``reproduce --quick``, ``plant``).

The wheel is built from a copy of the package's sources under ``tmp_path`` (a build writes
``build/`` and ``*.egg-info`` next to ``pyproject.toml``; the checkout stays untouched). The
fresh venv gets the wheel and its dependencies from pip's configured index (its cache after
``make venv``); with ``SMAMPC_WHEEL_OFFLINE=1`` the dependencies are borrowed from this
interpreter's site-packages instead (a ``.pth`` file: smampc itself still comes only from the
wheel, which the test checks).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from tests.conftest import require_tool

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


def _env(venv: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "SMAMPC_CODEGEN_DIR", "VIRTUAL_ENV", "PYTHONHOME")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["MPLBACKEND"] = "Agg"
    return env


def _run(cmd: list[str], *, cwd: Path, env: dict[str, str] | None = None,
         timeout: float = 1800.0) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout, check=False)
    assert proc.returncode == 0, f"{cmd} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n" \
                                 f"{proc.stderr[-3000:]}"
    return proc


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel built from a copy of the sources."""
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, src / name)
    shutil.copytree(ROOT / "smampc", src / "smampc",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.so"))
    dist = tmp_path_factory.mktemp("dist")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--wheel-dir", str(dist), "."],
         cwd=src)
    (whl,) = dist.glob("smampc-*.whl")
    return whl


def test_the_wheel_carries_templates_license_and_types(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    for f in ("smampc/py.typed", "smampc/codegen/templates/smampc.h.in",
              "smampc/codegen/templates/smampc.c", "smampc/codegen/templates/Makefile.in",
              "smampc/codegen/templates/firmware/firmware_example.c",
              "smampc/codegen/templates/cortex_m4/startup.c",
              "smampc/codegen/templates/fuzz/fuzz_step.c",
              "smampc/codegen/templates/stm32/smampc_app.c",
              "smampc/codegen/templates/cortex_m4/qemu_count.c"):
        assert f in names, f
    lic = [n for n in names if n.endswith("LICENSE") and ".dist-info/" in n]
    assert lic, sorted(names)[:20]
    text = zipfile.ZipFile(wheel).read(lic[0]).decode()
    assert "BSD 3-Clause" in text and "smampc developers" in text
    meta = next(n for n in names if n.endswith(".dist-info/METADATA"))
    assert "Provides-Extra: robustness" in zipfile.ZipFile(wheel).read(meta).decode()


@pytest.fixture(scope="module")
def venv(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh venv outside the checkout with the wheel installed."""
    root = tmp_path_factory.mktemp("user")
    env_dir = root / "venv"
    _run([sys.executable, "-m", "venv", str(env_dir)], cwd=root)
    py = env_dir / "bin" / "python"
    if os.environ.get("SMAMPC_WHEEL_OFFLINE") == "1":
        _run([str(py), "-m", "pip", "install", "--no-deps", str(wheel)], cwd=root)
        site = _run([str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                    cwd=root).stdout.strip()
        (Path(site) / "_smampc_test_deps.pth").write_text(
            sysconfig.get_path("purelib") + "\n")
    else:
        _run([str(py), "-m", "pip", "install", str(wheel)], cwd=root, timeout=1800)
    return env_dir


def test_an_installed_wheel_works_outside_the_checkout(venv: Path, tmp_path: Path) -> None:
    require_tool("make")
    require_tool("gcc")
    env = _env(venv)
    py, smampc = str(venv / "bin" / "python"), str(venv / "bin" / "smampc")
    where = _run([py, "-c", "import smampc, smampc.codegen as g; "
                            "print(smampc.__file__); print(g.templates_dir())"],
                 cwd=tmp_path, env=env).stdout.split()
    assert all(Path(p).resolve().is_relative_to(venv.resolve()) for p in where), where
    assert not any(Path(p).resolve().is_relative_to(ROOT) for p in where), where
    from importlib.metadata import version

    assert _run([smampc, "--version"], cwd=tmp_path, env=env).stdout.strip() == \
        f"smampc {version('smampc')}"
    # design → C → build, in the user's directory
    _run([smampc, "codegen", "--out", "gen"], cwd=tmp_path, env=env)
    _run(["make", "-C", "gen"], cwd=tmp_path, env=env)
    assert (tmp_path / "gen" / "libsmampc.a").is_file()
    assert (tmp_path / "gen" / "replay").is_file()
    # the paper's experiments, quick, and the plant demonstration
    _run([smampc, "reproduce", "--quick", "--out", "res"], cwd=tmp_path, env=env)
    assert (tmp_path / "res" / "metrics.json").is_file()
    assert (tmp_path / "res" / "report.md").is_file()
    _run([smampc, "plant", "--out", "plant"], cwd=tmp_path, env=env)
    assert list((tmp_path / "plant").glob("*.png"))
