"""The suite's names in one module (kept for ``from smampc.experiments.suite import …``).

The definitions live in :mod:`smampc.experiments.specs` (the experiments),
:mod:`smampc.experiments.identify` (rig identification), :mod:`smampc.experiments.controllers`
(the controllers), :mod:`smampc.experiments.run` (one run) and
:mod:`smampc.experiments.reproduce` (the whole suite); :mod:`smampc.experiments` exports them
all, and this module the same names.
"""

from __future__ import annotations

from smampc import experiments as _experiments
from smampc.experiments import *  # noqa: F403  (the package's names, one list of them)

__all__ = list(_experiments.__all__)
