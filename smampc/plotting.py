"""Figures and the report of ``smampc reproduce`` (mirroring the paper's Figs. 3–9).

Only the CLI / :func:`smampc.experiments.reproduce_main` import this module. Figures (PNG,
matplotlib's Agg backend, axes labelled with units):

``fig3_pulse_response.png``    pulse reference and the three responses (Fig. 3);
``fig4_pulse_control.png``     the currents of the pulse run (Fig. 4);
``fig5_6_step.png``            step response, GPC vs PID (and cGPC) (Figs. 5–6);
``fig7_sine20.png``            20 s sine with the tracking bound (Fig. 7);
``fig8_sine80.png``            80 s sine with the tracking bound (Fig. 8);
``fig9_hysteresis.png``        measured vs desired position over the second 80 s cycle, and
                               position vs current of the same cycle (Fig. 9).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from smampc._experiments_suite import Suite

__all__ = ["report_markdown", "write_figures"]

_COLORS = {"gpc": "tab:blue", "cgpc": "tab:green", "pid": "tab:red", "bound": "tab:purple"}
_LABELS = {"gpc": "GPC (adaptive)", "cgpc": "cGPC (adaptive, QP)", "pid": "PID",
           "bound": "tracking bound (IPOPT)"}


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _tracking(ax: Any, suite: Suite, name: str, ctrls: tuple[str, ...], bound: bool) -> None:
    per = suite.results[name]
    first = per[ctrls[0]]
    ax.plot(first.time, first.reference, "k--", lw=1.2, label="reference")
    for c in ctrls:
        r = per[c]
        ax.plot(r.time, r.measured, color=_COLORS[c], lw=1.0, label=_LABELS[c])
    b = suite.bounds.get(name)
    if bound and b is not None:
        ax.plot(b.result.time, b.result.measured, color=_COLORS["bound"], lw=0.9, alpha=0.8,
                label=f"{_LABELS['bound']} [{b.status}]")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("position (mm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")


def write_figures(suite: Suite, out: Path) -> list[Path]:
    """Write the PNG figures of the module docstring into ``out``; returns their paths."""
    plt = _plt()
    out = Path(out)
    paths: list[Path] = []
    ctrls = tuple(next(iter(suite.results.values())).keys()) if suite.results else ()

    def save(fig: Any, fname: str) -> None:
        p = out / fname
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    if "pulse" in suite.results:
        fig, ax = plt.subplots(figsize=(8, 4))
        _tracking(ax, suite, "pulse", ctrls, bound=False)
        ax.set_title("Pulse reference: system response (cf. paper Fig. 3)")
        save(fig, "fig3_pulse_response.png")
        fig, ax = plt.subplots(figsize=(8, 3.5))
        for c in ctrls:
            r = suite.results["pulse"][c]
            ax.step(r.time, r.current, where="post", color=_COLORS[c], lw=1.0, label=_LABELS[c])
        ax.axhline(suite.rig.params.i_max, color="k", lw=0.8, ls=":", label="drive limit")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("current (A)")
        ax.set_title("Pulse reference: control signal (cf. paper Fig. 4)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        save(fig, "fig4_pulse_control.png")
    if "step" in suite.results:
        fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        _tracking(axes[0], suite, "step", ctrls, bound=False)
        axes[0].set_title("Step reference: GPC vs PID (cf. paper Figs. 5-6)")
        for c in ctrls:
            r = suite.results["step"][c]
            axes[1].step(r.time, r.current, where="post", color=_COLORS[c], lw=1.0,
                         label=_LABELS[c])
        axes[1].set_xlabel("time (s)")
        axes[1].set_ylabel("current (A)")
        axes[1].grid(alpha=0.3)
        save(fig, "fig5_6_step.png")
    for name, fname, fig_no in (("sine20", "fig7_sine20.png", "7"),
                                ("sine80", "fig8_sine80.png", "8")):
        if name not in suite.results:
            continue
        fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        _tracking(axes[0], suite, name, ctrls, bound=True)
        axes[0].set_title(f"Sine reference, period {name[4:]} s (cf. paper Fig. {fig_no})")
        for c in ctrls:
            r = suite.results[name][c]
            axes[1].plot(r.time, r.error, color=_COLORS[c], lw=0.9, label=_LABELS[c])
        b = suite.bounds.get(name)
        if b is not None:
            axes[1].plot(b.result.time, b.result.error, color=_COLORS["bound"], lw=0.9,
                         label=_LABELS["bound"])
        axes[1].set_xlabel("time (s)")
        axes[1].set_ylabel("error r - y (mm)")
        axes[1].grid(alpha=0.3)
        save(fig, fname)
    if "sine80" in suite.results:
        ref = suite.results["sine80"][ctrls[0]]
        period = float(ref.metadata["reference"]["period"])
        fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
        for c in ctrls:
            r = suite.results["sine80"][c]
            sel = (r.time >= period) & (r.time < 2 * period)
            if not np.any(sel):  # quick runs: the part of the second cycle there is
                sel = r.time >= min(period, float(r.time[-1]))
            axes[0].plot(r.reference[sel], r.measured[sel], color=_COLORS[c], lw=1.0,
                         label=_LABELS[c])
            axes[1].plot(r.current[sel], r.position[sel], color=_COLORS[c], lw=1.0,
                         label=_LABELS[c])
        lo = float(np.min(ref.reference))
        hi = float(np.max(ref.reference))
        axes[0].plot([lo, hi], [lo, hi], "k:", lw=0.8, label="ideal")
        axes[0].set_xlabel("desired position (mm)")
        axes[0].set_ylabel("measured position (mm)")
        axes[0].set_title("Input-output relation, second 80 s cycle (cf. Fig. 9)")
        axes[1].set_xlabel("current (A)")
        axes[1].set_ylabel("position (mm)")
        axes[1].set_title("Position vs current: the hysteresis compensated")
        for ax in axes:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        save(fig, "fig9_hysteresis.png")
    return paths


def _fmt(v: float, digits: int = 4) -> str:
    if not math.isfinite(v):
        return "–"
    return f"{v:.{digits}g}"


def report_markdown(suite: Suite, figures: list[Path]) -> str:
    """The report: main table, ratios to the bound, winners, model, PID, bound status."""
    rig = suite.rig
    ctrls = tuple(next(iter(suite.metrics.values())).keys()) if suite.metrics else ()
    lines = ["# smampc reproduce — the paper's experiments on the simulated rig", ""]
    lines.append(f"seed {suite.seed}, {'quick' if suite.quick else 'full'} runs; "
                 "every run starts from the wire settled at the hold current "
                 f"{rig.hold_current:.4f} A (position {rig.settings.hold_position:g} mm, "
                 f"T = {rig.initial_state[0]:.2f} °C, ξ = {rig.initial_state[1]:.3f}).")
    lines += ["", "## Main table: tracking RMSE (mm, measured position, metric window)", ""]
    head = "| experiment | " + " | ".join(ctrls) + " | bound | winner |"
    lines += [head, "|" + "---|" * (len(ctrls) + 3)]
    for name, per in suite.metrics.items():
        b = suite.bounds.get(name)
        winner = min(ctrls, key=lambda c: per[c]["rmse_mm"])
        bcell = "–" if b is None else (_fmt(b.rmse_mm) + ("" if b.success else " (FAILED)"))
        cells = " | ".join(_fmt(per[c]["rmse_mm"]) for c in ctrls)
        lines.append(f"| {name} | {cells} | {bcell} | {winner} |")
    if suite.bounds:
        lines += ["", "## RMSE as a ratio to the tracking bound", "",
                  "| experiment | " + " | ".join(ctrls) + " |",
                  "|" + "---|" * (len(ctrls) + 1)]
        for name, b in suite.bounds.items():
            per = suite.metrics[name]
            cells = " | ".join(
                _fmt(per[c]["rmse_mm"] / b.rmse_mm, 3) if b.success and b.rmse_mm > 0 else "–"
                for c in ctrls
            )
            lines.append(f"| {name} | {cells} |")
    lines += ["", "## All metrics", ""]
    keys = list(next(iter(next(iter(suite.metrics.values())).values())).keys())
    lines += ["| experiment | controller | " + " | ".join(keys) + " |",
              "|" + "---|" * (len(keys) + 2)]
    for name, per in suite.metrics.items():
        for c in ctrls:
            lines.append(f"| {name} | {c} | " + " | ".join(_fmt(per[c][k]) for k in keys) + " |")
    lines += ["", "## Tracking bound (IPOPT on the smoothed model, re-simulated on the plant)",
              ""]
    if suite.bounds:
        lines += ["| experiment | status | iterations | source | bound RMSE (mm) | "
                  "on true position | on the smoothed model | warm start RMSE | wall time (s) |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for name, b in suite.bounds.items():
            lines.append(f"| {name} | {b.status} | {b.iterations} | {b.source} | "
                         f"{_fmt(b.rmse_mm)} | {_fmt(b.rmse_position_mm)} | "
                         f"{_fmt(b.model_rmse_mm)} | "
                         f"{_fmt(b.warm_start_rmse_mm)} | {b.wall_time_s:.1f} |")
        failed = [n for n, b in suite.bounds.items() if not b.success]
        if failed:
            lines += ["", f"**The bound optimisation did not succeed for {', '.join(failed)}**: "
                      "its value is an upper estimate only and no ratio is reported."]
    else:
        lines.append("not computed")
    m = rig.model
    lines += ["", "## Identified model (one identification experiment for all controllers)", "",
              f"- `A = {np.array2string(m.a, precision=5, max_line_width=200)}`",
              f"- `B = {np.array2string(m.b, precision=5, max_line_width=200)}`, "
              f"d = {m.delay}, Ts = {m.dt:g} s",
              f"- DC gain {m.dc_gain:.4g} mm/A; largest pole modulus "
              f"{float(np.max(np.abs(m.poles))):.4f}",
              f"- fit: one-step {rig.fit.fit:.1f} %, free run {rig.fit.fit_simulation:.1f} % "
              f"(NRMSE), {rig.fit.n_samples} rows",
              f"- input: PRBS-timed staircase {rig.staircase_currents[0]:.4f} → "
              f"{rig.staircase_currents[1]:.4f} A ({rig.settings.low_position:g} → "
              f"{rig.settings.high_position:g} mm on the heating branch), "
              f"{rig.settings.n_samples} samples"]
    d = rig.pid_design
    lines += ["", "## PID (designed from the same model)", "",
              f"- method {d.method}: Kp = {d.kp:.4g} A/mm, Ki = {d.ki:.4g} A/(mm s), "
              f"Kd = {d.kd:.4g} A s/mm",
              f"- margins on the identified model: gain margin {_fmt(d.gain_margin)}, "
              f"phase margin {_fmt(d.phase_margin_deg)}°, Ms {_fmt(d.ms)}, "
              f"crossover {_fmt(d.crossover_rad_s)} rad/s",
              "- limits 0 … "
              f"{rig.params.i_max:g} A, back-calculation anti-windup; no supervisor for any "
              "controller"]
    lines += ["", "## Stage times (s)", ""]
    lines += [f"- {k}: {v:.2f}" for k, v in suite.stage_times.items()]
    lines += ["", "## Figures", ""]
    lines += [f"![{p.stem}]({p.name})" for p in figures]
    return "\n".join(lines) + "\n"
