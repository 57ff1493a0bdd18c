"""Sphinx configuration of the smampc documentation (``make docs``)."""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE / "_ext"))
sys.path.insert(0, str(ROOT))

from smampc import __version__  # noqa: E402

project = "smampc"
author = "smampc developers"
copyright = "smampc developers, BSD-3-Clause"
release = __version__
version = __version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "myst_nb",
    "smampc_cli",
]

# ---------------------------------------------------------------- the notebooks (gallery)
# The notebooks live in notebooks/ (committed without outputs); they are copied next to
# the gallery page and executed at build time by myst-nb, with their short runs.
# SMAMPC_DOCS_NOTEBOOKS (a glob, default all) builds a part of the gallery, for a quick look.
os.environ.setdefault("SMAMPC_NB_QUICK", "1")
# the kernels inherit this: figures are captured inline even where MPLBACKEND=Agg is set
os.environ["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
_GALLERY = HERE / "gallery"
_GALLERY.mkdir(exist_ok=True)
_PATTERN = os.environ.get("SMAMPC_DOCS_NOTEBOOKS", "*.ipynb")
for stale in _GALLERY.glob("*.ipynb"):
    if not stale.match(_PATTERN):
        stale.unlink()
for nb in sorted((ROOT / "notebooks").glob(_PATTERN)):
    target = _GALLERY / nb.name
    if not target.exists() or target.read_bytes() != nb.read_bytes():
        shutil.copyfile(nb, target)
nb_execution_mode = os.environ.get("SMAMPC_DOCS_EXECUTE", "force")
nb_execution_timeout = 900
nb_execution_raise_on_error = True
nb_merge_streams = True
myst_enable_extensions = ["dollarmath", "colon_fence"]

# ---------------------------------------------------------------- API reference
autosummary_generate = True
autosummary_ignore_module_all = False  # a module's page lists its __all__
autodoc_default_options = {"members": True, "inherited-members": False}
autodoc_typehints = "none"  # numpydoc's Parameters sections carry the types and units
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "**.ipynb_checkpoints", "generated/*.md"]
templates_path = ["_templates"]

html_theme = "furo"
html_title = f"smampc {release}"
html_static_path: list[str] = []

suppress_warnings = ["mystnb.unknown_mime_type"]


def _check_gallery_figures(app: object, exc: BaseException | None) -> None:
    """Every executed notebook page shows at least one figure (else a warning: -W fails)."""
    if exc is not None or nb_execution_mode == "off":
        return
    from sphinx.util import logging

    log = logging.getLogger("smampc.docs")
    outdir = Path(app.outdir)  # type: ignore[attr-defined]
    for nb in sorted(_GALLERY.glob("*.ipynb")):
        page = outdir / "gallery" / f"{nb.stem}.html"
        if page.exists() and "<img" not in page.read_text(encoding="utf-8"):
            log.warning(f"gallery page {page.name} shows no figure: were the figures captured?")


def setup(app: object) -> None:
    app.connect("build-finished", _check_gallery_figures)  # type: ignore[attr-defined]
