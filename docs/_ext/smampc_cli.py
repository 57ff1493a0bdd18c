"""The ``smampc-cli`` directive: the CLI reference, generated from ``smampc.cli``'s parser.

Usage in a page::

    ```{smampc-cli}
    ```

renders the ``--help`` of ``smampc`` and of every subcommand as literal blocks, each under
its own section, so the reference cannot drift from the argument parser.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

from docutils import nodes
from sphinx.util.docutils import SphinxDirective


def _help(parser: argparse.ArgumentParser) -> str:
    os.environ["COLUMNS"] = "92"  # stable line breaks, whatever the terminal
    return parser.format_help()


class SmampcCli(SphinxDirective):
    """Render ``smampc --help`` and each ``smampc COMMAND --help``."""

    has_content = False

    def run(self) -> list[nodes.Node]:
        from smampc.cli import build_parser

        parser = build_parser()
        out: list[nodes.Node] = [nodes.literal_block(text=_help(parser), language="text")]
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        for name, p in sub.choices.items():
            sec = nodes.section(ids=[f"cli-{name}"])
            sec += nodes.title(text=f"smampc {name}")
            sec += nodes.literal_block(text=_help(p), language="text")
            out.append(sec)
        return out


def setup(app: Any) -> dict[str, Any]:
    app.add_directive("smampc-cli", SmampcCli)
    return {"parallel_read_safe": True, "version": "1"}
