"""Entry function of the ``smampc codegen`` subcommand."""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from smampc.codegen._generate import check_out_dir, generate
from smampc.codegen._manifest import PRECISIONS, Manifest

__all__ = ["codegen_main", "resolve_step_function"]


def resolve_step_function(*, constrained: bool = False) -> tuple[Any, Mapping[str, Any]]:
    """The adaptive controller's step Function and manifest, from :mod:`smampc.adaptive`.

    With ``constrained=True``: :func:`~smampc.codegen.build_constrained_step_function` (the
    graph's pre/post halves and the QP data; the QP is solved in C). Otherwise calls
    ``smampc.adaptive.build_step_function()``, which must return
    ``(step, manifest)`` (or an object with ``step``/``function`` and ``manifest``
    attributes).

    Parameters
    ----------
    constrained : bool
        The current-limited (QP) variant instead of the closed-form step.

    Returns
    -------
    step : casadi.Function or ConstrainedStep
        The step Function (or the constrained variant's halves).
    manifest : mapping or Manifest
        Its manifest (slices, sizes, defaults).

    Raises
    ------
    RuntimeError
        If :mod:`smampc.adaptive` or its ``build_step_function`` does not exist (yet), or it
        returns something else.
    """
    if constrained:
        from smampc.codegen._constrained import build_constrained_step_function

        return build_constrained_step_function()
    try:
        adaptive = importlib.import_module("smampc.adaptive")
    except ImportError as exc:
        raise RuntimeError(
            "smampc.adaptive is not available, so there is no adaptive step Function to "
            "generate; pass step= and manifest= to codegen_main"
        ) from exc
    build = getattr(adaptive, "build_step_function", None)
    if build is None:
        raise RuntimeError(
            "smampc.adaptive has no build_step_function(); pass step= and manifest= to "
            "codegen_main"
        )
    built = build(constrained=constrained)
    if isinstance(built, tuple) and len(built) == 2:
        return built[0], built[1]
    step = getattr(built, "step", None) or getattr(built, "function", None)
    manifest = getattr(built, "manifest", None)
    if step is None or manifest is None:
        raise RuntimeError(
            "smampc.adaptive.build_step_function() must return (step, manifest); got "
            f"{type(built).__name__}"
        )
    return step, manifest


def codegen_main(
    out_dir: str | os.PathLike[str],
    *,
    constrained: bool = False,
    precision: str = "double",
    step: Any = None,
    manifest: Mapping[str, Any] | Manifest | None = None,
    force: bool = False,
    config: str | os.PathLike[str] | None = None,
    memory: bool = False,
) -> int:
    """Generate the C controller into ``out_dir``; the ``smampc codegen`` command.

    Parameters
    ----------
    out_dir : path
        Output directory; afterwards ``make -C out_dir`` builds ``libsmampc.a``,
        ``libsmampc.so`` and ``replay``.
    constrained : bool
        Generate the current-limited variant (passed to ``build_step_function``).
    precision : {"double", "float"}
        C floating type.
    step, manifest : optional
        An explicit step Function and manifest; default: from
        :func:`resolve_step_function`.
    force : bool
        Regenerate even when nothing changed.
    config : path, optional
        A design file (:func:`smampc.design.load_design`): the step is built from its
        settings and start-up model, so the C is the controller the design describes
        (``Design.make_controller()`` in Python). Not combined with ``constrained`` or
        ``step``.
    memory : bool
        Also write ``memory.md`` and ``memory.json`` into ``out_dir``: flash, RAM and stack
        (``-fstack-usage``) of the library on a Cortex-M4F and, where ``qemu-system-arm`` is
        installed, instructions per step under emulation (:func:`smampc.codegen.memory_report`;
        needs ``arm-none-eabi-gcc``).

    Returns
    -------
    int
        Exit status: 0 on success, 2 on invalid arguments (an empty ``out_dir`` included), a
        missing step Function, or files in ``out_dir`` that codegen did not write (the
        message goes to stderr in one line; nothing is overwritten).
    """
    try:
        check_out_dir(out_dir)
    except (TypeError, ValueError) as exc:
        print(f"smampc codegen: {exc}", file=sys.stderr)
        return 2
    if precision not in PRECISIONS:
        print(f"smampc codegen: precision={precision!r} must be one of {PRECISIONS}",
              file=sys.stderr)
        return 2
    try:
        if config is not None:
            if constrained or step is not None:
                print("smampc codegen: --config describes the unconstrained adaptive step; "
                      "it cannot be combined with --constrained or an explicit step",
                      file=sys.stderr)
                return 2
            from smampc.design import load_design

            design = load_design(config)
            step, manifest = design.step_function()
        if step is None:
            step, resolved = resolve_step_function(constrained=constrained)
            manifest = resolved if manifest is None else manifest
        if manifest is None:
            print("smampc codegen: a manifest is needed with an explicit step", file=sys.stderr)
            return 2
        result = generate(step, manifest, out_dir, precision=precision, force=force)
    except (RuntimeError, ValueError, TypeError, OSError) as exc:
        print(f"smampc codegen: {exc}", file=sys.stderr)
        return 2
    state = "unchanged, skipped" if result.skipped else f"wrote {len(result.files)} files"
    print(f"smampc codegen: {result.out_dir} ({precision}): {state}; digest {result.digest[:12]}")
    if memory:
        try:
            md = _memory_table(result.out_dir, None if config is None else design,
                               constrained=constrained)
        except (RuntimeError, ValueError, OSError) as exc:
            print(f"smampc codegen: --memory: {exc}", file=sys.stderr)
            return 2
        print(f"memory table: {md}")
    print(f"build with: make -C {result.out_dir}")
    return 0


def _memory_table(out: Path, design: Any, *, constrained: bool) -> Path:
    """``memory.md``/``.json`` in ``out`` (the instruction count on the design's controller
    closed around its own start-up model, where QEMU is installed)."""
    import shutil
    import tempfile

    from smampc.codegen._memory import memory_report, model_loop_trace

    trace = None
    if shutil.which("qemu-system-arm"):
        from smampc.adaptive import AdaptiveGpc, AdaptiveGpcSettings, default_start_model

        if design is None:
            # the current-limited build is counted on the trace of its Python twin (the QP
            # solved by OSQP there, by the generated active-set solver in the C)
            settings = AdaptiveGpcSettings(law="qp" if constrained else "closed")
            model = default_start_model(settings)
            ctrl = AdaptiveGpc(model, settings)
        else:
            model, ctrl = design.start_model, design.make_controller()
        # counted from a cold boot (the drive declared off: smampc_set_history), so that the
        # trace runs the law rather than the restart's wait
        from smampc.safety import UNPOWERED

        ctrl.reset(history=UNPOWERED)
        trace = model_loop_trace(ctrl, model)
    with tempfile.TemporaryDirectory(prefix="smampc_mem_") as tmp:
        report = memory_report(out, tmp, trace=trace, history=UNPOWERED)
    return report.write(out)[1]
