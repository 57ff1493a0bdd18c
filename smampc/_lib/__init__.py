"""Internals shared by every smampc package (argument checks, output files, provenance).

Not part of the public API: names here may change without notice. Any smampc module may
import from :mod:`smampc._lib`; nothing in :mod:`smampc._lib` imports the rest of smampc
except :mod:`smampc.exceptions`.
"""
