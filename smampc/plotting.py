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
    from smampc.experiments import IdentifiedRig

__all__ = ["report_markdown", "write_figures"]

_COLORS = {"gpc": "tab:blue", "cgpc": "tab:green", "pid": "tab:red", "pmpc": "tab:orange",
           "bound": "tab:purple"}
_LABELS = {"gpc": "GPC (adaptive)", "cgpc": "cGPC (adaptive, QP)", "pid": "PID",
           "pmpc": "physics MPC", "bound": "tracking bound (IPOPT)"}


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
        axes[1].set_title("Position vs current, same cycle: the plant's hysteresis")
        for ax in axes:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        save(fig, "fig9_hysteresis.png")
    return paths


def _fmt(v: float, digits: int = 4) -> str:
    if not math.isfinite(v):
        return "–"
    return f"{v:.{digits}g}"


def _input_line(rig: IdentifiedRig) -> str:
    st = rig.settings
    i_lo, i_hi = rig.staircase_currents
    if st.excitation == "prbs":
        amp = st.amplitude_fraction * (i_hi - i_lo)
        return (f"- input: PRBS {i_lo:.4f} ± {amp:.4f} A (bias holds the wire at "
                f"{st.low_position:g} mm, the bottom of the band; amplitude "
                f"{st.amplitude_fraction:g} × the current span to {st.high_position:g} mm), "
                f"bit {st.clock * rig.params.dt:g} s, {st.n_samples} samples; record "
                f"{np.min(rig.identification_measured):.2f} … "
                f"{np.max(rig.identification_measured):.2f} mm")
    return (f"- input: PRBS-timed staircase {i_lo:.4f} → {i_hi:.4f} A ({st.low_position:g} → "
            f"{st.high_position:g} mm on the heating branch), {st.n_samples} samples")


#: ratio of this PID's anchor RMSE to sma-plant.md's quoted one that counts as "met" (±30 %)
ANCHOR_BAND = (0.7, 1.3)


def _fairness_lines(suite: Suite) -> list[str]:
    """The "Fairness" section: model gain vs the wire's, PID gains and margins, PI anchor."""
    rig = suite.rig
    d = rig.pid_design
    lines = ["", "## Fairness of the PID baseline", "",
             "One identification experiment gives the model that starts GPC and cGPC and "
             "designs the PID (Ms ≤ 1.5 on that model); all three have the drive's limits "
             f"0 … {rig.params.i_max:g} A and anti-windup.", "",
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
        lines += ["", "The bound is the best open-loop current *found* (a local optimum of a "
                  "non-convex problem, current held over blocks, the smoothed model, T ≤ "
                  "110 °C), re-simulated on the plant: an upper estimate of the physical limit, "
                  "not a proof that no controller can do better; a ratio to it is a lower "
                  "estimate of how far a controller is from the limit."]
        kept = [n for n, b in suite.bounds.items() if b.source == "warm_start"]
        if kept:
            lines += ["", f"For {', '.join(kept)} IPOPT found no improvement on the plant over "
                      "its warm start (the best controller's current): the bound there equals "
                      "that controller's RMSE by construction."]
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
              _input_line(rig)]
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
    lines += _fairness_lines(suite)
    lines += ["", "## Stage times (s)", ""]
    lines += [f"- {k}: {v:.2f}" for k, v in suite.stage_times.items()]
    lines += ["", "## Figures", ""]
    lines += [f"![{p.stem}]({p.name})" for p in figures]
    return "\n".join(lines) + "\n"
