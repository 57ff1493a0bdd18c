"""``python -m smampc``: the same entry point as the ``smampc`` console script."""

from __future__ import annotations

import sys

from smampc.cli import main

if __name__ == "__main__":
    sys.exit(main())
