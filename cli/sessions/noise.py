"""The ``noise`` session: read a static recording, measure its Allan deviation (``rig.calibration.noise``), print
the datasheet figures, draw the log-log plot (matplotlib, the ``report`` extra) and print JSON on request."""
from __future__ import annotations

import json
import sys
from dataclasses import replace

import numpy as np

from imurig.errors import InputError, require_module

#: names of the three terms in the datasheet figures, per sensor
TERMS = {"gyro": ("angle random walk", "bias instability", "rate random walk"),
         "accel": ("velocity random walk", "bias instability", "acceleration random walk")}


def _window(window, block):
    """The stretch to measure: None (the whole block), ``"longest"`` (its longest still stretch) or ``(t0, t1)``."""
    if window != "longest":
        return window
    from imurig.rig.calibration.noise import still_stretches

    found = still_stretches(block)
    if not found:
        raise InputError("no still stretch of 1 s found: the sensor never rests", param="window_s")
    return found[0]


def figures(report) -> dict:
    """The report as plain data (curves, SI figures, datasheet figures, which terms the curve shows)."""
    from imurig.rig.calibration.noise import AXES, datasheet_figures

    out = {"sensor_id": report.sensor_id, "rate_hz": report.rate_hz, "t0_s": report.t0_s, "t1_s": report.t1_s,
           "samples": report.samples, "sensors": {}}
    for s in report.sensors:
        axes = {}
        for name, a in zip(AXES, s.axes):
            resolved = dict(zip(TERMS[s.sensor], a.resolved))
            axes[name] = {"tau_s": a.tau_s.tolist(), "adev": a.adev.tolist(),
                          "white": a.white, "bias_instability": a.bias_instability,
                          "rate_random_walk": a.rate_random_walk, "adev_min": a.adev_min, "tau_min_s": a.tau_min_s,
                          "bias_instability_min": a.bias_instability_min,
                          "datasheet": {k: {"value": v, "unit": u} for k, (v, u) in
                                        datasheet_figures(s.sensor, a).items()},
                          "resolved": resolved}
        out["sensors"][s.sensor] = {"unit": s.unit, "axes": axes}
    return out


def table(report) -> str:
    """The figures, one line per sensor axis: each term in datasheet units and SI, ``—`` where the curve does
    not show it; beside the fitted bias instability its graphical reading (the curve's minimum / 0.664), which
    bounds it from above when the curve shows no flat part."""
    from imurig.rig.calibration.noise import AXES, datasheet_figures

    lines = [f"{report.sensor_id or 'imu'}: {report.samples} samples at {report.rate_hz:.4g} Hz, "
             f"{report.t0_s:.1f}-{report.t1_s:.1f} s ({report.duration_s:.1f} s still)"]
    for s in report.sensors:
        for name, a in zip(AXES, s.axes):
            d = datasheet_figures(s.sensor, a)
            parts = []
            for term, shown in zip(TERMS[s.sensor], a.resolved):
                value, unit = d[term]
                si, si_unit = d[f"{term} SI"]
                graphical = ""
                if term == "bias instability":
                    bound = datasheet_figures(s.sensor, replace(a, bias_instability=a.bias_instability_min))[term]
                    graphical = f"curve minimum/0.664 {bound[0]:.4g} {unit} at τ {a.tau_min_s:.3g} s"
                if shown:
                    parts.append(f"{term} {value:.4g} {unit} ({si:.3g} {si_unit}"
                                 f"{'; ' + graphical if graphical else ''})")
                elif graphical:
                    parts.append(f"{term} — (≤ {graphical})")
                else:
                    parts.append(f"{term} — (not shown up to τ {a.tau_s[-1]:.3g} s)")
            lines.append(f"  {s.sensor} {name}: " + "; ".join(parts))
    return "\n".join(lines)


def plot(path, report, title: str = "") -> None:
    """The log-log Allan plot: one panel per sensor, each axis' curve, its fitted model, the slope −½ line (N at
    τ = 1 s), the flat level (0.664 B), the slope +½ line (K at τ = 3 s) and the points they are read at."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from imurig.rig.calibration.allan import FLICKER_FACTOR
    from imurig.rig.calibration.noise import AXES

    fig, panels = plt.subplots(1, len(report.sensors), figsize=(6.5 * len(report.sensors), 5.2), squeeze=False)
    for ax, s in zip(panels[0], report.sensors):
        for name, a, colour in zip(AXES, s.axes, ("tab:red", "tab:green", "tab:blue")):
            t = a.tau_s
            span = np.geomspace(t[0], max(t[-1], 3.0), 64)
            ax.loglog(t, a.adev, "o-", color=colour, ms=4, lw=1.4, label=f"{name}")
            ax.loglog(span, a.model(span), "-", color=colour, lw=0.8, alpha=0.5)
            white, flat, rrw = a.resolved
            if white and a.white > 0:
                ax.loglog(span, a.white / np.sqrt(span), ":", color=colour, lw=1)
                ax.plot([1.0], [a.white], "v", color=colour, ms=8, mfc="none")
            if flat and a.bias_instability > 0:
                ax.axhline(FLICKER_FACTOR * a.bias_instability, ls="--", color=colour, lw=0.8)
            ax.plot([a.tau_min_s], [a.adev_min], "s", color=colour, ms=8, mfc="none")
            if rrw and a.rate_random_walk > 0:
                ax.loglog(span, a.rate_random_walk * np.sqrt(span / 3.0), ":", color=colour, lw=1)
                ax.plot([3.0], [a.rate_random_walk], "^", color=colour, ms=8, mfc="none")
        ax.plot([], [], "k:", label="slope −½ (N at τ=1 s ▽) / +½ (K at τ=3 s △)")
        ax.plot([], [], "ks", mfc="none", label="minimum (B ≤ min/0.664)")
        ax.plot([], [], "k-", alpha=0.5, label="fitted model")
        ax.set_xlabel("τ (s)")
        ax.set_ylabel(f"Allan deviation ({s.unit})")
        ax.set_title(f"{s.sensor}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="lower left")
    fig.suptitle(title or f"Allan deviation: {report.sensor_id}, {report.duration_s:.0f} s at "
                          f"{report.rate_hz:.4g} Hz", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_noise(args, window, out) -> int:
    """``imurig noise`` once the command has checked its options and the output ``out`` (a Path or None): read,
    measure, print; the plot is written last (nothing is written when the recording moves or is too short)."""
    from imurig.drivers.inputs import open_samples
    from imurig.rig.calibration.noise import MovingRecording, noise_report

    if out is not None:
        require_module("matplotlib", "report", "the Allan plot (-o)")
    block = open_samples(args.imu, protocol=args.protocol, port=args.port)
    for note in block.notes:
        print(f"imurig noise: {note}", file=sys.stderr)
    window = _window(window, block)
    try:
        report = noise_report(block, window_s=window, max_tau_s=args.max_tau_s,
                              sensors=tuple(args.sensors or ("gyro", "accel")), source=str(args.imu))
    except MovingRecording as exc:      # the command line's way to measure the still stretch instead
        text = str(exc).split("; the longest still stretch")[0]
        hint = (f"; the longest still stretch is {exc.still[0][0]:.1f}-{exc.still[0][1]:.1f} s: give --window "
                f"{exc.still[0][0]:.1f},{exc.still[0][1]:.1f} or --window longest" if exc.still else
                "; it rests nowhere for 1 s")
        raise InputError(text + hint) from None
    if args.json:
        from imurig.cli.report import jsonable

        print(json.dumps(jsonable(figures(report)), indent=2, ensure_ascii=False))
    else:
        print(table(report))
    if out is not None:
        plot(out, report)
        print(f"imurig noise: wrote {out}", file=sys.stderr)
    return 0
