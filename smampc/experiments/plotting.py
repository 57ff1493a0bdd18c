"""Figures: the public plot API and the figures and report of ``smampc reproduce``.

The plot API (matplotlib; every function returns the ``Figure`` and draws nothing on screen
by itself, so notebooks, scripts and the CLI share it):

:func:`plot_result`
    One run (:class:`~smampc.sim.SimResult`, also as :meth:`SimResult.plot`): tracking,
    error, current, temperature (true and the controller's estimate) and θ, one signal group
    per panel, the metric window shaded.
:func:`plot_comparison`
    Several controllers on one experiment: tracking (with an optional tracking bound, drawn
    only inside the metric window it was optimised over), error, and **one current panel per
    controller** (their currents chatter and would hide each other). Legends name each
    controller's reference preview and sit outside the axes, so they never cover data.
:func:`plot_theta`
    θ(t) of an adaptive run, one panel per parameter.
:func:`plot_temperature`
    True wire temperature and the controller's in-graph estimate, one panel per run.

``smampc reproduce`` (:func:`write_figures`) writes, in each of the requested formats
(PNG by default; SVG and PDF on request):

``fig3_pulse_response``
    pulse reference: responses and error (cf. the paper's Fig. 3);
``fig4_pulse_control``
    the currents of the pulse run, one panel per controller (Fig. 4);
``fig5_6_step``
    step response, GPC vs PID (and cGPC), currents (Figs. 5–6);
``fig7_sine20``
    20 s sine with the best open-loop current found (Fig. 7);
``fig8_sine80``
    80 s sine with the best open-loop current found (Fig. 8);
``fig9_hysteresis``
    measured vs desired position over the second 80 s cycle, and position vs current of the
    same cycle (Fig. 9);
``fig10_theta``
    θ(t) of the adaptive GPC on the 80 s sine;
``fig11_temperature``
    true vs estimated wire temperature on the 20 s sine.

:func:`figure_captions` gives the caption of each (the report prints them).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from smampc._lib.pool import INHERITED, map_jobs
from smampc.exceptions import SettingsError

if TYPE_CHECKING:
    from smampc.experiments.identify import IdentifiedRig
    from smampc.experiments.reproduce import Suite
    from smampc.sim import SimResult

__all__ = [
    "FIGURE_FORMATS",
    "FIGURE_INPUTS",
    "draw_figure",
    "figure_captions",
    "plot_comparison",
    "plot_result",
    "plot_temperature",
    "plot_theta",
    "preview_seconds",
    "report_markdown",
    "write_figures",
]

#: File formats :func:`write_figures` can write.
FIGURE_FORMATS = ("png", "svg", "pdf")
#: What each figure of :func:`write_figures` is drawn from: ``stem → (experiments whose runs,
#: experiments whose tracking bound)`` (a figure can be drawn once those are done).
FIGURE_INPUTS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "fig3_pulse_response": (("pulse",), ()),
    "fig4_pulse_control": (("pulse",), ()),
    "fig5_6_step": (("step",), ()),
    "fig7_sine20": (("sine20",), ("sine20",)),
    "fig8_sine80": (("sine80",), ("sine80",)),
    "fig9_hysteresis": (("sine80",), ()),
    "fig10_theta": (("sine80",), ()),
    "fig11_temperature": (("sine20",), ()),
}
#: Resolution of the PNG figures, dots per inch.
_DPI = 110

_COLORS = {"gpc": "tab:blue", "cgpc": "tab:green", "pid": "tab:red", "pmpc": "tab:orange",
           "bound": "tab:purple"}
_LABELS = {"gpc": "GPC (adaptive)", "cgpc": "cGPC (adaptive, QP)", "pid": "PID",
           "pmpc": "physics MPC", "bound": "best open-loop current found (IPOPT)"}
_WINDOW_COLOR = "0.9"
_LEGEND = {"fontsize": 8, "loc": "upper left", "bbox_to_anchor": (1.01, 1.0),
           "borderaxespad": 0.0, "frameon": False}


def _figure(figsize: tuple[float, float]) -> Any:
    """A new figure: through pyplot where it is in use (notebooks), else a bare Figure.

    A bare ``matplotlib.figure.Figure`` needs no GUI backend (the CLI writes files only).
    """
    plt = sys.modules.get("matplotlib.pyplot")
    if plt is not None:
        return plt.figure(figsize=figsize, layout="constrained")
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained")


def _close(fig: Any) -> None:
    plt = sys.modules.get("matplotlib.pyplot")
    if plt is not None:
        plt.close(fig)


def preview_seconds(result: SimResult) -> float:
    """The reference preview the run's controller saw beyond t.

    Parameters
    ----------
    result : SimResult
        A run; its metadata's ``controller_horizon`` (samples, 0 if absent).

    Returns
    -------
    float
        ``horizon · dt``, s.
    """
    return float(result.metadata.get("controller_horizon", 0)) * result.dt


def _preview_text(result: SimResult) -> str:
    pv = preview_seconds(result)
    return "no preview" if pv == 0 else f"preview {pv:g} s"


def _window(result: SimResult) -> tuple[float, float]:
    w = result.metadata.get("metric_window", [0.0, math.inf])
    t_end = float(result.time[-1]) + result.dt if result.time.size else 0.0
    lo = 0.0 if w[0] is None else float(w[0])
    hi = t_end if w[1] is None or not math.isfinite(float(w[1])) else min(float(w[1]), t_end)
    return lo, hi


def _shade(ax: Any, result: SimResult, *, label: bool) -> None:
    lo, hi = _window(result)
    if hi > lo:
        ax.axvspan(lo, hi, color=_WINDOW_COLOR, zorder=0,
                   label="metric window" if label else None)


def _label(name: str, result: SimResult | None) -> str:
    base = _LABELS.get(name, name)
    return base if result is None else f"{base}, {_preview_text(result)}"


def _color(name: str, k: int) -> str:
    return _COLORS.get(name, f"C{k}")


def _new_figure(fig: Any, n_rows: int, height: float, width: float = 9.0) -> tuple[Any, Any]:
    if fig is None:
        fig = _figure((width, height))
    else:
        fig.clear()
    axes = fig.subplots(n_rows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, axes


_DEFAULT_SIGNALS = ("tracking", "error", "current", "temperature", "theta")


def plot_result(result: SimResult, *, signals: Sequence[str] | None = None,
                title: str | None = None, fig: Any = None) -> Any:
    """Plot one closed-loop run, one signal group per panel, the metric window shaded.

    Parameters
    ----------
    result : SimResult
        The run.
    signals : sequence of str, optional
        Panels, from ``"tracking"`` (reference, measured and true position, mm), ``"error"``
        (r − y, mm), ``"current"`` (applied current, A; the command too where it differs),
        ``"temperature"`` (true wire temperature and the controller's estimate, °C),
        ``"theta"`` (θ(t), one panel per parameter). Default: all that the run has data for.
    title : str, optional
        Figure title (default: the experiment and controller of ``result.metadata``).
    fig : matplotlib.figure.Figure, optional
        Draw into this figure (cleared first).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    SettingsError
        A name in ``signals`` that is not one of the panels above.

    Examples
    --------
    >>> from smampc.model import Carima
    >>> from smampc.pid import Pid
    >>> from smampc.sim import LinearPlant, Step, simulate_closed_loop
    >>> m = Carima([1.0, -0.9], [0.1], dt=0.1)
    >>> res = simulate_closed_loop(Pid(1.0, 1.0, dt=0.1), LinearPlant(m), Step(1.0, time=1.0),
    ...                            duration=10.0)
    >>> fig = plot_result(res)
    >>> [ax.get_ylabel() for ax in fig.axes]
    ['position (mm)', 'error r − y (mm)', 'current (A)']
    """
    names, theta = result.theta()
    rows = _result_rows(result, signals, n_theta=len(names))
    n = len(rows)
    fig, axes = _new_figure(fig, n, max(2.0, 1.6 * n + 0.6))
    for ax, (what, j) in zip(axes, rows, strict=True):
        _shade(ax, result, label=ax is axes[0])
        if what == "theta":
            ax.plot(result.time, theta[:, j], color=f"C{j % 10}", lw=0.9)
            ax.set_ylabel(f"θ: {names[j]}")
        else:
            _RESULT_PANELS[what](ax, result)
        ax.grid(alpha=0.3)
        handles, _ = ax.get_legend_handles_labels()
        if handles:
            ax.legend(**_LEGEND)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(_result_title(result, title), fontsize=10)
    return fig


def _result_rows(result: SimResult, signals: Sequence[str] | None, *,
                 n_theta: int) -> list[tuple[str, int]]:
    """The panels of :func:`plot_result`: ``(signal, θ index or −1)`` from top to bottom."""
    has_temp = bool(np.any(np.isfinite(result.temperature))) or bool(
        np.any(np.isfinite(result.diagnostics.get("temperature_estimate", np.nan))))
    if signals is None:
        signals = [s for s in _DEFAULT_SIGNALS
                   if (s != "temperature" or has_temp) and (s != "theta" or n_theta)]
    unknown = [s for s in signals if s not in _DEFAULT_SIGNALS]
    if unknown:
        raise SettingsError(f"signals={list(signals)!r}: {unknown} not in {_DEFAULT_SIGNALS}")
    rows: list[tuple[str, int]] = []
    for s in signals:
        rows += [(s, j) for j in range(n_theta)] if s == "theta" else [(s, -1)]
    return rows


def _tracking_panel(ax: Any, result: SimResult) -> None:
    """Reference, measured and true position, mm."""
    t = result.time
    ax.plot(t, result.reference, "k--", lw=1.0, label="reference")
    ax.plot(t, result.measured, color="C0", lw=0.9, label="measured")
    ax.plot(t, result.position, color="C1", lw=0.8, alpha=0.8, label="true position")
    ax.set_ylabel("position (mm)")


def _error_panel(ax: Any, result: SimResult) -> None:
    """The tracking error r − y, mm."""
    ax.plot(result.time, result.error, color="C0", lw=0.9)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_ylabel("error r − y (mm)")


def _current_panel(ax: Any, result: SimResult) -> None:
    """The applied current, and the command where it differs, A."""
    t = result.time
    ax.step(t, result.current, where="post", color="C0", lw=0.9, label="applied")
    if not np.allclose(result.command, result.current, equal_nan=True, atol=1e-9):
        ax.step(t, result.command, where="post", color="C3", lw=0.6, alpha=0.7,
                label="command")
    ax.set_ylabel("current (A)")


def _temperature_panel(ax: Any, result: SimResult) -> None:
    """True wire temperature and the controller's estimate, °C."""
    t = result.time
    ax.plot(t, result.temperature, color="C3", lw=1.0, label="true (plant)")
    est = result.diagnostics.get("temperature_estimate")
    if est is not None and np.any(np.isfinite(est)):
        ax.plot(t, est, color="C0", lw=1.0, ls="--", label="controller's estimate")
    ax.set_ylabel("temperature (°C)")


#: the panels of :func:`plot_result` other than θ, by signal name
_RESULT_PANELS = {"tracking": _tracking_panel, "error": _error_panel,
                  "current": _current_panel, "temperature": _temperature_panel}


def _result_title(result: SimResult, title: str | None) -> str:
    """:func:`plot_result`'s title: ``title`` or experiment — controller, and the preview."""
    ctrl = result.metadata.get("controller_name", result.metadata.get("controller", ""))
    exp = result.metadata.get("experiment", "")
    head = title if title is not None else " — ".join(str(x) for x in (exp, ctrl) if x)
    return f"{head} ({_preview_text(result)}; metric window shaded)".strip()


def plot_comparison(results: Mapping[str, SimResult], *, bound: SimResult | None = None,
                    bound_label: str | None = None, title: str | None = None,
                    error: bool = True, currents: bool = True, i_max: float | None = None,
                    fig: Any = None) -> Any:
    """Several controllers on the same experiment.

    Parameters
    ----------
    results : mapping of str to SimResult
        Runs by controller name (``"gpc"``, ``"cgpc"``, ``"pid"`` get the report's colours).
    bound : SimResult, optional
        The tracking bound's run; drawn only inside the metric window (the only part its
        optimisation is about) in the tracking and error panels.
    bound_label : str, optional
        Legend entry of the bound (default "best open-loop current found (IPOPT)").
    title : str, optional
        Figure title.
    error : bool
        Add the error panel.
    currents : bool
        Add one current panel per controller.
    i_max : float, optional
        Drive limit drawn in the current panels (A).
    fig : matplotlib.figure.Figure, optional
        Draw into this figure (cleared first).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    SettingsError
        ``results`` is empty.
    """
    if not results:
        raise SettingsError("results is empty: give at least one SimResult")
    names = list(results)
    heights = [3.0] + ([2.0] if error else []) + ([1.3] * len(names) if currents else [])
    if fig is None:
        fig = _figure((9.5, 1.0 + sum(heights)))
    else:
        fig.clear()
    axes = fig.subplots(len(heights), 1, sharex=True, squeeze=False,
                        gridspec_kw={"height_ratios": heights})[:, 0]
    for a in axes:
        _shade(a, results[names[0]], label=a is axes[0])
    label = bound_label or _LABELS["bound"]
    sel = _tracking_comparison(axes[0], results, bound, label)
    if error:
        _error_comparison(axes[1], results, bound, sel, label)
    if currents:
        _current_panels(axes[len(axes) - len(names):], results, i_max)
    for a in axes:
        a.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    if title is not None:
        fig.suptitle(title, fontsize=10)
    return fig


def _tracking_comparison(ax: Any, results: Mapping[str, SimResult], bound: SimResult | None,
                         bound_label: str) -> Any:
    """Reference and every run's measured position; the bound inside its metric window.

    Returns the bound's window selection (``None`` without a bound).
    """
    first = next(iter(results.values()))
    ax.plot(first.time, first.reference, "k--", lw=1.1, label="reference")
    for k, (c, r) in enumerate(results.items()):
        ax.plot(r.time, r.measured, color=_color(c, k), lw=0.9, label=_label(c, r))
    sel = None
    if bound is not None:
        lo, hi = _window(bound)
        sel = (bound.time >= lo) & (bound.time <= hi)
        ax.plot(bound.time[sel], bound.measured[sel], color=_COLORS["bound"], lw=0.9,
                alpha=0.85, label=f"{bound_label} (in the window)")
    ax.set_ylabel("position (mm)")
    ax.legend(**_LEGEND)
    return sel


def _error_comparison(ax: Any, results: Mapping[str, SimResult], bound: SimResult | None,
                      sel: Any, bound_label: str) -> None:
    """Every run's error r − y; the bound's inside its metric window."""
    for k, (c, r) in enumerate(results.items()):
        ax.plot(r.time, r.error, color=_color(c, k), lw=0.8, label=_LABELS.get(c, c))
    if bound is not None and sel is not None:
        ax.plot(bound.time[sel], bound.error[sel], color=_COLORS["bound"], lw=0.8,
                label=bound_label)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_ylabel("error r − y (mm)")
    ax.legend(**_LEGEND)


def _current_panels(axes: Sequence[Any], results: Mapping[str, SimResult],
                    i_max: float | None) -> None:
    """One current panel per run, on a common scale, with the drive limit if given."""
    top = max(float(np.nanmax(r.current)) for r in results.values())
    lim = top if i_max is None else max(top, i_max)
    for k, (ca, (c, r)) in enumerate(zip(axes, results.items(), strict=True)):
        ca.step(r.time, r.current, where="post", color=_color(c, k), lw=0.8,
                label=_LABELS.get(c, c))
        if i_max is not None:
            ca.axhline(i_max, color="k", lw=0.7, ls=":", label="drive limit")
        ca.set_ylim(-0.03 * lim, 1.08 * lim)
        ca.set_ylabel("I (A)")
        ca.legend(**_LEGEND)


def plot_theta(result: SimResult, *, title: str | None = None, fig: Any = None) -> Any:
    """θ(t) of a run, one panel per parameter (3 columns), metric window shaded.

    Parameters
    ----------
    result : SimResult
        A run that logged θ (``theta_*`` diagnostics: the RLS estimate, eq. 13).
    title : str, optional
        Figure title.
    fig : matplotlib.figure.Figure, optional
        Draw into this figure (cleared first).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    SettingsError
        If the run logged no θ (e.g. a PID).
    """
    names, theta = result.theta()
    if not names:
        raise SettingsError("this SimResult has no theta_* diagnostics (the controller has no "
                            "θ)")
    ncol = 3
    nrow = math.ceil(len(names) / ncol)
    if fig is None:
        fig = _figure((10.0, 1.0 + 1.7 * nrow))
    else:
        fig.clear()
    axes = fig.subplots(nrow, ncol, sharex=True, squeeze=False).ravel()
    for j, ax in enumerate(axes):
        if j >= len(names):
            ax.set_visible(False)
            continue
        _shade(ax, result, label=False)
        ax.plot(result.time, theta[:, j], color=f"C{j % 10}", lw=0.9)
        ax.set_title(names[j], fontsize=9)
        ax.grid(alpha=0.3)
        if j >= len(names) - ncol:
            ax.set_xlabel("time (s)")
    fig.suptitle(title or "θ(t), the RLS estimate (metric window shaded)", fontsize=10)
    return fig


def plot_temperature(results: Mapping[str, SimResult], *, t_limit: float | None = None,
                     title: str | None = None, fig: Any = None) -> Any:
    """True wire temperature and the controller's estimate, one panel per run.

    Parameters
    ----------
    results : mapping of str to SimResult
        Runs by controller name.
    t_limit : float, optional
        A temperature limit drawn in every panel (°C), e.g. the plant's overheat guard.
    title : str, optional
        Figure title.
    fig : matplotlib.figure.Figure, optional
        Draw into this figure (cleared first).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    SettingsError
        ``results`` is empty.
    """
    if not results:
        raise SettingsError("results is empty: give at least one SimResult")
    names = list(results)
    fig, axes = _new_figure(fig, len(names), 1.0 + 2.0 * len(names))
    for k, (ax, c) in enumerate(zip(axes, names, strict=True)):
        r = results[c]
        _shade(ax, r, label=k == 0)
        ax.plot(r.time, r.temperature, color=_color(c, k), lw=1.0, label="true (plant)")
        est = r.diagnostics.get("temperature_estimate")
        if est is not None and np.any(np.isfinite(est)):
            ax.plot(r.time, est, color="k", lw=0.9, ls="--", label="controller's estimate")
        if t_limit is not None:
            ax.axhline(t_limit, color="k", lw=0.7, ls=":", label=f"limit {t_limit:g} °C")
        ax.set_ylabel("T (°C)")
        ax.set_title(_LABELS.get(c, c), fontsize=9, loc="left")
        ax.grid(alpha=0.3)
        ax.legend(**_LEGEND)
    axes[-1].set_xlabel("time (s)")
    if title is not None:
        fig.suptitle(title, fontsize=10)
    return fig


# ============================================================================ reproduce
def _preview_sentence(suite: Suite) -> str:
    per = next(iter(suite.results.values())) if suite.results else {}
    parts = [f"{_LABELS.get(c, c)}: {_preview_text(r)}" for c, r in per.items()]
    return ("Reference preview (how far ahead each controller sees the reference): "
            + "; ".join(parts) + ".") if parts else ""


def figure_captions(suite: Suite) -> dict[str, str]:
    """Caption of each figure of :func:`write_figures`, by file stem.

    Parameters
    ----------
    suite : Suite
        The suite's results (the captions name each controller's preview).

    Returns
    -------
    dict of str to str
        ``stem → caption``.
    """
    pv = _preview_sentence(suite)
    win = "The shaded band is the metric window (where the RMSE is computed)."
    return {
        "fig3_pulse_response": f"Pulse reference: measured position and error. {win} {pv}",
        "fig4_pulse_control": "Pulse reference: the applied current, one panel per "
                              "controller; the dotted line is the drive limit.",
        "fig5_6_step": f"Step reference: GPC vs PID (and cGPC), then each controller's "
                       f"current. {win} {pv}",
        "fig7_sine20": f"20 s sine: responses, error and currents. The bound trace is the "
                       "best open-loop current found for the metric window, re-simulated on "
                       f"the plant; it is drawn only inside that window. {win} {pv}",
        "fig8_sine80": f"80 s sine, as Fig. 7: the bound is drawn inside the metric window "
                       f"only. {win} {pv}",
        "fig9_hysteresis": "Left: measured vs desired position over the second 80 s cycle "
                           "(the diagonal is perfect tracking). Right: position vs current "
                           "of the same cycle, the wire's hysteresis as each controller "
                           "drives it.",
        "fig10_theta": "θ(t) of the adaptive GPC on the 80 s sine: the RLS estimate "
                       "(forgetting 0.98) of a1 … a5, b0 … b3, starting from the "
                       "identified model. The shaded band is the metric window.",
        "fig11_temperature": "20 s sine: the wire's true temperature (plant) and the "
                             "adaptive controllers' in-graph estimate (dashed; the PID has "
                             "none), one panel per controller; the dotted line is the "
                             "plant's overheat guard.",
    }


def write_figures(suite: Suite, out: Path, *, formats: Sequence[str] = ("png",),
                  workers: int = 1, drawn: Mapping[str, Sequence[Path]] | None = None
                  ) -> list[Path]:
    """Write the figures of the module docstring into ``out``.

    Parameters
    ----------
    suite : Suite
    out : Path
    formats : sequence of {"png", "svg", "pdf"}
        File formats; every figure is written in each.
    workers : int
        Processes that draw the figures (POSIX ``fork``; else, or with 1, this process
        draws them all). The files do not depend on it.
    drawn : mapping, optional
        ``stem → files`` already drawn into ``out`` (:func:`draw_figure` of the same
        results, in ``formats``): not drawn again.

    Returns
    -------
    list of Path
        Every file written, figure by figure in the order of the module docstring (formats
        in the order given).

    Raises
    ------
    SettingsError
        ``formats`` empty or with a format not in :data:`FIGURE_FORMATS`.
    """
    fmts = _check_formats(formats)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stems = [stem for stem, _ in _figure_jobs(suite)]
    have = {k: list(v) for k, v in (drawn or {}).items()
            if [p.suffix[1:] for p in v] == list(fmts)
            and all(p.parent == out for p in v)}
    todo = [stem for stem in stems if stem not in have]
    if workers > 1 and len(todo) > 1:
        # imported (fonts loaded) once here, so every forked worker inherits them
        import matplotlib.backends.backend_agg
        import matplotlib.figure  # noqa: F401
    new = map_jobs(_draw_inherited, todo, workers, lambda stem, paths: None,
                   {"suite": suite, "out": out, "formats": fmts})
    have.update(zip(todo, new, strict=True))
    return [p for stem in stems for p in have[stem]]


def _draw_inherited(stem: str) -> list[Path]:
    return draw_figure(INHERITED["suite"], stem, INHERITED["out"],
                       formats=INHERITED["formats"])


def warm_up() -> None:
    """Import what drawing a figure needs and load its font (for processes that will draw:
    the first figure then does not pay for it)."""
    import matplotlib.backends.backend_agg
    import matplotlib.figure  # noqa: F401
    from matplotlib import font_manager

    font_manager.get_font(font_manager.findfont(font_manager.FontProperties()))


def _check_formats(formats: Sequence[str]) -> tuple[str, ...]:
    fmts = tuple(formats)
    bad = [f for f in fmts if f not in FIGURE_FORMATS]
    if bad or not fmts:
        raise SettingsError(f"formats={list(fmts)!r}: each must be one of {FIGURE_FORMATS}")
    return fmts


def draw_figure(suite: Suite, stem: str, out: Path, *, formats: Sequence[str] = ("png",)
                ) -> list[Path]:
    """Draw one figure of :func:`write_figures` into ``out``.

    ``suite`` needs only the runs and bounds :data:`FIGURE_INPUTS` names for ``stem`` (and
    its rig); the files are the ones :func:`write_figures` writes from the whole suite.

    Parameters
    ----------
    suite : Suite
    stem : str
        A key of :data:`FIGURE_INPUTS`.
    out : Path
        An existing directory.
    formats : sequence of {"png", "svg", "pdf"}

    Returns
    -------
    list of Path
        The files, in the order of ``formats``.

    Raises
    ------
    SettingsError
        ``stem`` is not a figure of ``suite``, or a format is not in :data:`FIGURE_FORMATS`.
    """
    fmts = _check_formats(formats)
    builds = dict(_figure_jobs(suite))
    if stem not in builds:
        raise SettingsError(f"stem={stem!r} is not one of this suite's figures {tuple(builds)}")
    fig = builds[stem]()
    paths = []
    for f in fmts:
        p = Path(out) / f"{stem}.{f}"
        _save(fig, p, f)
        paths.append(p)
    _close(fig)
    return paths


def _save(fig: Any, path: Path, fmt: str) -> None:
    """``fig.savefig(path, dpi=110)`` without creation dates; the same bytes every time.

    A PNG (of a bare Figure or one on pyplot's Agg canvas) is laid out and rendered in one
    draw (savefig draws twice: once without rendering, for the layout, then with the layout
    frozen); the bytes are the same. The figure is left at 110 dpi (it is closed next).
    """
    import matplotlib.image
    from matplotlib.backend_bases import FigureCanvasBase
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if fmt != "png" or type(fig.canvas) not in (FigureCanvasBase, FigureCanvasAgg):
        fig.savefig(path, dpi=_DPI, metadata=_file_metadata(fmt))
        return
    fig.dpi = _DPI
    canvas = fig.canvas if type(fig.canvas) is FigureCanvasAgg else FigureCanvasAgg(fig)
    canvas.draw()
    matplotlib.image.imsave(path, canvas.buffer_rgba(), format="png", origin="upper",
                            dpi=_DPI, metadata=_file_metadata(fmt))


def _figure_jobs(suite: Suite) -> list[tuple[str, Any]]:
    """``(stem, build)`` of every figure of ``suite``, in the module docstring's order;
    ``build()`` returns the figure."""
    i_max = float(suite.rig.params.i_max)
    res = suite.results
    jobs: list[tuple[str, Any]] = []
    if "pulse" in res:
        jobs.append(("fig3_pulse_response", lambda: plot_comparison(
            res["pulse"], currents=False,
            title="Pulse reference: system response (cf. paper Fig. 3)")))

        def pulse_control() -> Any:
            fig, axes = _new_figure(None, len(res["pulse"]), 1.0 + 1.5 * len(res["pulse"]))
            for k, (ax, (c, r)) in enumerate(zip(axes, res["pulse"].items(), strict=True)):
                ax.step(r.time, r.current, where="post", color=_color(c, k), lw=0.9,
                        label=_label(c, r))
                ax.axhline(i_max, color="k", lw=0.7, ls=":", label="drive limit")
                ax.set_ylabel("current (A)")
                ax.grid(alpha=0.3)
                ax.legend(**_LEGEND)
            axes[-1].set_xlabel("time (s)")
            fig.suptitle("Pulse reference: control signal (cf. paper Fig. 4)", fontsize=10)
            return fig

        jobs.append(("fig4_pulse_control", pulse_control))
    if "step" in res:
        jobs.append(("fig5_6_step", lambda: plot_comparison(
            res["step"], error=False, i_max=i_max,
            title="Step reference: GPC vs PID (cf. paper Figs. 5-6)")))
    for name, stem, fig_no in (("sine20", "fig7_sine20", "7"), ("sine80", "fig8_sine80", "8")):
        if name not in res:
            continue

        def sine(name: str = name, fig_no: str = fig_no) -> Any:
            ms = suite.bounds.get(name)
            start, b = (None, None) if ms is None else ms.best()
            return plot_comparison(res[name], bound=None if b is None else b.result,
                                   bound_label=None if ms is None else
                                   f"{_LABELS['bound']} [from {start}]"
                                   + ("" if ms.success else " [FAILED]"), i_max=i_max,
                                   title=f"Sine reference, period {name[4:]} s (cf. paper "
                                         f"Fig. {fig_no}); metric window shaded")

        jobs.append((stem, sine))
    if "sine80" in res:
        jobs.append(("fig9_hysteresis", lambda: _hysteresis_figure(suite)))
        gpc = res["sine80"].get("gpc")
        if gpc is not None and gpc.theta()[0]:
            jobs.append(("fig10_theta", lambda: plot_theta(
                gpc, title="Adaptive GPC on the 80 s sine: θ(t) (metric window shaded)")))
    if "sine20" in res:
        t_guard = getattr(suite.rig.params, "t_cutoff", None)
        jobs.append(("fig11_temperature", lambda: plot_temperature(
            res["sine20"], t_limit=None if t_guard is None else float(t_guard),
            title="20 s sine: true vs estimated wire temperature")))
    return jobs


def _file_metadata(fmt: str) -> dict[str, Any]:
    """No creation dates in the files, so the same run gives the same bytes."""
    if fmt == "svg":
        return {"Date": None}
    if fmt == "pdf":
        return {"CreationDate": None}
    return {}


def _hysteresis_figure(suite: Suite) -> Any:
    per = suite.results["sine80"]
    ctrls = tuple(per)
    ref = per[ctrls[0]]
    period = float(ref.metadata["reference"]["period"])
    fig = _figure((11.0, 4.8))
    axes = fig.subplots(1, 2)
    for k, c in enumerate(ctrls):
        r = per[c]
        sel = (r.time >= period) & (r.time < 2 * period)
        if not np.any(sel):  # quick runs: the part of the second cycle there is
            sel = r.time >= min(period, float(r.time[-1]))
        axes[0].plot(r.reference[sel], r.measured[sel], color=_color(c, k), lw=1.0,
                     label=_LABELS.get(c, c))
        axes[1].plot(r.current[sel], r.position[sel], color=_color(c, k), lw=1.0,
                     label=_LABELS.get(c, c))
    lo = float(np.min(ref.reference))
    hi = float(np.max(ref.reference))
    axes[0].plot([lo, hi], [lo, hi], "k:", lw=0.8, label="ideal")
    axes[0].set_xlabel("desired position (mm)")
    axes[0].set_ylabel("measured position (mm)")
    axes[0].set_title("Input-output relation, second 80 s cycle (cf. Fig. 9)", fontsize=10)
    axes[1].set_xlabel("current (A)")
    axes[1].set_ylabel("true position (mm)")
    axes[1].set_title("Position vs current, same cycle: the plant's hysteresis", fontsize=10)
    for ax in axes:
        ax.grid(alpha=0.3)
    for ax in axes:  # below the axes: the loops fill their panels
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=4,
                  frameon=False)
    return fig


def _fmt(v: float, digits: int = 4) -> str:
    if not math.isfinite(v):
        return "–"
    return f"{v:.{digits}g}"


def _input_line(rig: IdentifiedRig) -> str:
    st = rig.settings
    i_lo, i_hi = rig.staircase_currents
    lines = ""
    v = rig.validation
    if v is not None:
        lines = (f"\n- held-out validation record (another draw, another noise seed): NRMSE of "
                 f"the 1 … {v.horizon}-step predictions {v.nrmse:.3f} against persistence "
                 f"{v.persistence_nrmse:.3f} (at {v.horizon} steps alone "
                 f"{v.nrmse_at_horizon:.3f} against {v.persistence_at_horizon:.3f})")
    if st.excitation == "pulses":
        a0, a1 = st.pulse_amplitude
        return (f"- input: heat pulses (hold + {a0:g} … {a1:g} A for {st.heat_time[0]:g} … "
                f"{st.heat_time[1]:g} s) and free cooling (0 A for {st.cool_time[0]:g} … "
                f"{st.cool_time[1]:g} s) about the hold current {rig.hold_current:.4f} A, from "
                f"the hold state, {st.n_samples} samples; record "
                f"{np.min(rig.identification_measured):.2f} … "
                f"{np.max(rig.identification_measured):.2f} mm; least squares in the DC-gain "
                f"box of the model check" + lines)
    if st.excitation == "prbs":
        amp = st.amplitude_fraction * (i_hi - i_lo)
        return (f"- input: PRBS {i_lo:.4f} ± {amp:.4f} A (bias holds the wire at "
                f"{st.low_position:g} mm, the bottom of the band; amplitude "
                f"{st.amplitude_fraction:g} × the current span to {st.high_position:g} mm), "
                f"bit {st.clock * rig.params.dt:g} s, {st.n_samples} samples; record "
                f"{np.min(rig.identification_measured):.2f} … "
                f"{np.max(rig.identification_measured):.2f} mm" + lines)
    return (f"- input: PRBS-timed staircase {i_lo:.4f} → {i_hi:.4f} A ({st.low_position:g} → "
            f"{st.high_position:g} mm on the heating branch), {st.n_samples} samples" + lines)


#: ratio of this PID's anchor RMSE to sma-plant.md's quoted one that counts as "met" (±30 %)
ANCHOR_BAND = (0.7, 1.3)


def _fairness_lines(suite: Suite) -> list[str]:
    """The "Fairness" section: model gain vs the wire's, PID gains and margins, PI anchor."""
    rig = suite.rig
    d = rig.pid_design
    lines = ["", "## Fairness of the PID baseline", "",
             "One identification experiment gives the model that starts GPC and cGPC and "
             "designs the PID (Ms ≤ 1.5 on that model); all three have the drive's limits "
             f"0 … {rig.params.i_max:g} A and anti-windup. "
             + (_preview_sentence(suite) + " GPC's preview is part of the method (its "
                "cost looks N2 samples ahead); the PID, a feedback law, uses r(t) only."
                if suite.results else ""), "",
             "| quantity | value |", "|---|---|",
             f"| identified model DC gain | {rig.model.dc_gain:.4g} mm/A |",
             f"| true in-band heating gain (plant, +2 mA step from the hold state, 60 s) | "
             f"{rig.in_band_gain:.4g} mm/A |",
             f"| PID Kp, Ki | {d.kp:.4g} A/mm, {d.ki:.4g} A/(mm s) |",
             f"| PID margins on the model | GM {_fmt(d.gain_margin)}, PM "
             f"{_fmt(d.phase_margin_deg)}°, Ms {_fmt(d.ms)} |"]
    fair = suite.fairness
    if fair.get("anchor"):
        lines += ["", "Context: the PI anchor of sma-plant.md (Ts = 50 ms, 2.5 ± 2 mm sine), "
                  "this PID's gains at 50 ms on the same wire:", "",
                  "| sine period | this PID (mm) | sma-plant.md anchor (mm) | ratio |",
                  "|---|---|---|---|"]
        off = []
        for period, v in fair["anchor"].items():
            ratio = v["rmse_mm"] / v["quoted_mm"]
            lines.append(f"| {period} s | {_fmt(v['rmse_mm'])} | ≈ {v['quoted_mm']:g} | "
                         f"{ratio:.2f} |")
            if not ANCHOR_BAND[0] <= ratio <= ANCHOR_BAND[1]:
                off.append(f"{period} s ({ratio:.2f}×)")
        if off:
            lines += ["", f"**Anchor not met** on the {', '.join(off)} sine (outside "
                      f"{ANCHOR_BAND[0]:g}–{ANCHOR_BAND[1]:g}× the quoted RMSE): on that "
                      "period this PI is not the tuning sma-plant.md quotes, so the PID "
                      "baseline's fairness rests on the other period and on the Ms design."]
    st = fair.get("staircase")
    if st:
        lines += ["", "The earlier identification (PRBS-timed staircase) for comparison: model "
                  f"DC gain {st['dc_gain']:.4g} mm/A → Kp {st['kp']:.4g} A/mm, Ki "
                  f"{st['ki']:.4g} A/(mm s) (GM {_fmt(st['gain_margin'])}, Ms "
                  f"{_fmt(st['ms'])}); that PI limit-cycles on the wire: step RMSE "
                  f"{_fmt(st['rmse_mm']['step'])} mm, sine80 {_fmt(st['rmse_mm']['sine80'])} mm."]
    per = suite.metrics
    losses = [(n, per[n]["gpc"]["rmse_mm"], per[n]["pid"]["rmse_mm"]) for n in per
              if "gpc" in per[n] and "pid" in per[n]
              and per[n]["gpc"]["rmse_mm"] >= per[n]["pid"]["rmse_mm"]]
    if losses:
        lines += ["", "**GPC (paper tuning) does not beat the fair PID on "
                  + ", ".join(f"{n} (GPC {g:.4f} mm vs PID {p:.4f} mm)" for n, g, p in losses)
                  + ".** Measured facts: the start-up model's DC gain is "
                  f"{rig.model.dc_gain:.3g} mm/A against the wire's {rig.in_band_gain:.3g} mm/A, "
                  "so the paper's λ = 0.25 (A² against mm²) leaves the GPC nearly "
                  "move-unpenalised on this rig's gain scale and its adaptation (RLS, forgetting "
                  "0.98) has to correct the model online through the hysteresis reversals, "
                  "while the PI designed for Ms ≤ 1.5 on the same model runs at a crossover "
                  f"of {_fmt(d.crossover_rad_s)} rad/s and only crosses the cooling dead band "
                  "twice per sine period. The spec test for that claim is marked "
                  "xfail(strict=True) with the numbers."]
    return lines


def _run_lines(run: dict[str, Any] | None) -> list[str]:
    if not run:
        return []
    v = run.get("versions", {})
    git = run.get("git")
    commit = ("not a git checkout" if not git else
              f"`{git['commit'][:12]}`" + (" (with uncommitted changes)" if git.get("dirty")
                                           else ""))
    lines = ["", "## Run", "",
             "| | |", "|---|---|",
             f"| run id | `{run.get('run_id')}` |",
             f"| created (UTC) | {run.get('created_utc')} |",
             f"| seed | {run.get('seed')} |",
             f"| source commit | {commit} |",
             "| versions | " + ", ".join(f"{k} {val}" for k, val in v.items()) + " |"]
    tuning = run.get("tuning") or {}
    g = tuning.get("gpc") or {}
    if g:
        keys = ("na", "nb", "delay", "n1", "n2", "nu", "move_weight", "forgetting", "dt",
                "u_min", "u_max")
        lines.append("| GPC tuning | " + ", ".join(f"{k} = {g[k]}" for k in keys if k in g)
                     + " |")
    pid = tuning.get("pid") or {}
    if pid:
        lines.append(f"| PID | Kp = {pid['kp']:.4g} A/mm, Ki = {pid['ki']:.4g} A/(mm s), "
                     f"Kd = {pid['kd']:.4g} A s/mm ({pid['method']}) |")
    lines += ["", "The same run id is in `metrics.json` (key `run`, with the full tuning) "
              "and in the metadata of every file under `runs/`."]
    return lines


def _fit_lines(rig: IdentifiedRig) -> list[str]:
    return [
        f"- fit on the identification record (NRMSE, 100 % = perfect, 0 % = no better than "
        f"the record's mean, negative = worse than the mean): one-step "
        f"{rig.fit.fit:.1f} % — the one-sample-ahead prediction of Δy(t) from measured "
        f"data (eq. 15's regression), {rig.fit.n_samples} rows; free run "
        f"{rig.fit.fit_simulation:.1f} % — the model simulated from the current alone, "
        "never corrected by a measurement. A linear model cannot free-run a hysteretic wire "
        "(in the cooling dead band the current changes and the wire does not move), so a "
        "poor or negative free-run fit is expected; what GPC uses is the prediction over "
        "its 2 s horizon restarted from the measured output at every sample, and the RLS "
        "keeps correcting θ online.",
    ]


def _bound_lines(suite: Suite) -> list[str]:
    """The report's section on the best open-loop currents found."""
    lines = ["", "## Best open-loop current found (IPOPT on a simplified model, re-simulated "
             "on the plant)", ""]
    if not suite.bounds:
        return [*lines, "not computed"]
    lines += ["| bound | window (s) | best (mm) | from | spread over the starts (mm) | "
              "noise floor (mm) | starts | block × Ts | max_iter | wall time (s) |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for key, ms in suite.bounds.items():
        start, _ = ms.best()
        lo, hi = ms.spread_mm
        w0, w1 = ms.window
        s = ms.settings
        lines.append(f"| {key} | {w0:g} … {w1:g} | {_fmt(ms.rmse_mm)} | {start} | "
                     f"{_fmt(lo)} … {_fmt(hi)} | {_fmt(ms.noise_floor_mm, 3)} | "
                     f"{', '.join(ms.starts)} | {s.block} | {s.max_iter} | "
                     f"{ms.wall_time_s:.1f} |")
    lines += ["", "| bound | start | RMSE (mm) | optimiser's own (mm) | warm start (mm) | "
              "reported | IPOPT status | iterations |", "|---|---|---|---|---|---|---|---|"]
    for key, ms in suite.bounds.items():
        for st, b in ms.starts.items():
            lines.append(f"| {key} | {st} | {_fmt(b.rmse_mm)} | {_fmt(b.optimiser_rmse_mm)} | "
                         f"{_fmt(b.warm_start_rmse_mm)} | {b.source} | {b.status} | "
                         f"{b.iterations} |")
    lines += ["", "Each value is the **best open-loop current found** with full preview and "
              "the drive's limits: IPOPT from each warm start on the plant's physics in CasADi "
              "(heating/cooling switch smoothed, minor loops by the Duhem kinetics: the "
              "optimisation model has no return-point memory), every answer re-simulated on "
              "the true plant and scored like the controllers. It is a local optimum in a "
              "fast configuration (current blocks, iteration limit), an upper estimate of "
              "the physical limit and not a proof; `smampc bound --out DIR` runs the "
              "multi-start study with finer blocks. \"reported = warm_start\": the optimiser's "
              "answer re-simulated worse than its start, which is then reported (the "
              "optimiser's own figure is beside it). The noise floor is the metric's RMSE "
              "with the wire exactly on the reference (sensor noise and quantisation): no "
              "current can be expected below it.",
              "", "The step has two bounds: `step` over the suite's window, which opens at "
              "the step time — with preview an open-loop current heats early and can finish "
              "the rise before the window opens (down to the noise floor), so it says little "
              "about the rise — and `step_from_0s` over a window from t = 0, where heating "
              "early costs error: that one measures how fast the wire can follow the step."]
    failed = [k for k, ms in suite.bounds.items() if not ms.success]
    if failed:
        lines += ["", f"**The optimisation failed for every start of {', '.join(failed)}**: "
                  "its value is the best warm start's, re-simulated."]
    return lines


def report_markdown(suite: Suite, figures: list[Path], *,
                    run: dict[str, Any] | None = None) -> str:
    """The report: run record, main table, ratios to the bound, model, PID, figures.

    Parameters
    ----------
    suite : Suite
        The suite's results (:func:`smampc.experiments.reproduce.run_suite`).
    figures : list of Path
        As returned by :func:`write_figures`; the PNGs (else the first format) are linked,
        each with its caption (:func:`figure_captions`).
    run : dict, optional
        The run record (``smampc.experiments.reproduce.suite_metadata``).

    Returns
    -------
    str
        The Markdown text of ``report.md``.
    """
    ctrls = tuple(next(iter(suite.metrics.values())).keys()) if suite.metrics else ()
    lines = _report_head(suite)
    lines += _run_lines(run)
    lines += _main_table_lines(suite, ctrls)
    if suite.bounds:
        lines += _ratio_lines(suite, ctrls)
    lines += _all_metrics_lines(suite, ctrls)
    lines += _bound_lines(suite)
    lines += _model_lines(suite.rig)
    lines += _pid_lines(suite.rig)
    lines += _fairness_lines(suite)
    lines += ["", "## Stage times (s)", ""]
    lines += [f"- {k}: {v:.2f}" for k, v in suite.stage_times.items()]
    lines += _figure_lines(suite, figures)
    return "\n".join(lines) + "\n"


def _report_head(suite: Suite) -> list[str]:
    """The report's title, the common initial state and the controllers' previews."""
    rig = suite.rig
    lines = ["# smampc reproduce — the paper's experiments on the simulated rig", ""]
    lines.append(f"seed {suite.seed}, {'quick' if suite.quick else 'full'} runs; "
                 "every run starts from the wire settled at the hold current "
                 f"{rig.hold_current:.4f} A (position {rig.settings.hold_position:g} mm, "
                 f"T = {rig.initial_state[0]:.2f} °C, ξ = {rig.initial_state[1]:.3f}).")
    pv = _preview_sentence(suite)
    if pv:
        lines += ["", pv]
    return lines


def _main_table_lines(suite: Suite, ctrls: tuple[str, ...]) -> list[str]:
    """The main table: tracking RMSE per experiment and controller, the bound, the winner."""
    lines = ["", "## Main table: tracking RMSE (mm, measured position, metric window)", ""]
    head = ("| experiment | " + " | ".join(ctrls)
            + " | best open-loop current found | noise floor | winner |")
    lines += [head, "|" + "---|" * (len(ctrls) + 4)]
    for name, per in suite.metrics.items():
        ms = suite.bounds.get(name)
        winner = min(ctrls, key=lambda c: per[c]["rmse_mm"])
        bcell = "–" if ms is None else (_fmt(ms.rmse_mm) + ("" if ms.success else " (FAILED)"))
        ncell = "–" if ms is None else _fmt(ms.noise_floor_mm, 3)
        cells = " | ".join(_fmt(per[c]["rmse_mm"]) for c in ctrls)
        lines.append(f"| {name} | {cells} | {bcell} | {ncell} | {winner} |")
    return lines


def _ratio_lines(suite: Suite, ctrls: tuple[str, ...]) -> list[str]:
    """Each controller's RMSE as a ratio to the best open-loop current found without it."""
    lines = ["", "## RMSE as a ratio to the best open-loop current found", "",
             "Each controller's ratio is taken against the best current found **without "
             "that controller's own applied current as a warm start** (an optimiser that "
             "cannot improve a start would otherwise make the ratio 1 by construction); "
             "the start it came from is in brackets. A ratio below 1 means the "
             "closed-loop controller beat every open-loop current found there.", "",
             "| experiment | " + " | ".join(ctrls) + " |",
             "|" + "---|" * (len(ctrls) + 1)]
    below: list[str] = []
    for name, per in suite.metrics.items():
        ms = suite.bounds.get(name)
        if ms is None:
            continue
        row: list[str] = []
        for c in ctrls:
            start, ref = ms.bound_for(c)
            r = ms.ratio(c, per[c]["rmse_mm"])
            row.append(f"{_fmt(r, 3)} [{start}]")
            if per[c]["rmse_mm"] < ref.rmse_mm:
                below.append(f"{c} on {name} ({_fmt(per[c]['rmse_mm'])} mm < "
                             f"{_fmt(ref.rmse_mm)} mm)")
        lines.append(f"| {name} | " + " | ".join(row) + " |")
    if below:
        lines += ["", "**Closed-loop controllers below the best open-loop current found: "
                  + "; ".join(below) + ".** There the optimiser's configuration did not "
                  "find a current as good as the controller's: the bound is no limit."]
    return lines


def _all_metrics_lines(suite: Suite, ctrls: tuple[str, ...]) -> list[str]:
    """Every metric of every run, one row per experiment and controller."""
    lines = ["", "## All metrics", ""]
    keys = list(next(iter(next(iter(suite.metrics.values())).values())).keys())
    lines += ["| experiment | controller | " + " | ".join(keys) + " |",
              "|" + "---|" * (len(keys) + 2)]
    for name, per in suite.metrics.items():
        for c in ctrls:
            lines.append(f"| {name} | {c} | " + " | ".join(_fmt(per[c][k]) for k in keys) + " |")
    return lines


def _model_lines(rig: IdentifiedRig) -> list[str]:
    """The identified model: A, B, d, Ts, DC gain, poles, fits and the input record."""
    m = rig.model
    return ["", "## Identified model (one identification experiment for all controllers)", "",
            f"- `A = {np.array2string(m.a, precision=5, max_line_width=200)}`",
            f"- `B = {np.array2string(m.b, precision=5, max_line_width=200)}`, "
            f"d = {m.delay}, Ts = {m.dt:g} s",
            f"- DC gain {m.dc_gain:.4g} mm/A; largest pole modulus "
            f"{float(np.max(np.abs(m.poles))):.4f}",
            *_fit_lines(rig),
            _input_line(rig)]


def _pid_lines(rig: IdentifiedRig) -> list[str]:
    """The PID designed from the same model: gains, margins, limits."""
    d = rig.pid_design
    return ["", "## PID (designed from the same model)", "",
            f"- method {d.method}: Kp = {d.kp:.4g} A/mm, Ki = {d.ki:.4g} A/(mm s), "
            f"Kd = {d.kd:.4g} A s/mm",
            f"- margins on the identified model: gain margin {_fmt(d.gain_margin)}, "
            f"phase margin {_fmt(d.phase_margin_deg)}°, Ms {_fmt(d.ms)}, "
            f"crossover {_fmt(d.crossover_rad_s)} rad/s",
            "- limits 0 … "
            f"{rig.params.i_max:g} A, back-calculation anti-windup; no supervisor for any "
            "controller"]


def _figure_lines(suite: Suite, figures: list[Path]) -> list[str]:
    """The figures, one per stem (the PNG, else the first format), each with its caption."""
    lines = ["", "## Figures", ""]
    captions = figure_captions(suite)
    by_stem: dict[str, list[Path]] = {}
    for p in figures:
        by_stem.setdefault(p.stem, []).append(p)
    for stem, files in by_stem.items():
        shown = next((p for p in files if p.suffix == ".png"), files[0])
        others = [p.name for p in files if p is not shown]
        lines += [f"![{stem}]({shown.name})", "", f"*{captions.get(stem, stem)}*"
                  + (f" (also: {', '.join(others)})" if others else ""), ""]
    return lines
