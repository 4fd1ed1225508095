"""The accuracy report at the edge: ``metrics.json``, error plots (matplotlib PNG), a ribbon picture coloured by
error (pyvista offscreen), and a self-contained ``report.html`` with every image inlined as base64."""
from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path

import numpy as np


def jsonable(value):
    """numpy scalars/arrays to plain Python; NaN and inf to None (JSON has neither)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def write_metrics_json(path: str | Path, metrics: dict) -> None:
    """Write ``metrics`` as indented JSON (NaN as null)."""
    Path(path).write_text(json.dumps(jsonable(metrics), indent=2) + "\n")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_errors(path: str | Path, t_s: np.ndarray, errors_deg: dict[str, dict[str, np.ndarray]],
                scored: np.ndarray, title: str = "") -> None:
    """Total, heading and inclination error (deg) over time, one line per estimator; unscored time shaded."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    t = np.asarray(t_s) - t_s[0]
    for ax, key in zip(axes, ("total", "heading", "inclination")):
        for name, e in errors_deg.items():
            ax.plot(t, e[key], lw=0.8, label=name)
        ax.set_ylabel(f"{key} (deg)")
        ax.grid(alpha=0.3)
        off = ~np.asarray(scored, dtype=bool)
        if off.any():
            ax.fill_between(t, 0, 1, where=off, color="grey", alpha=0.15, transform=ax.get_xaxis_transform(),
                            linewidth=0)
    axes[0].legend(loc="upper left", fontsize=8)
    axes[0].set_title(title or "orientation error against the reference (grey: not scored)")
    axes[-1].set_xlabel("time on the reference clock (s from its first sample)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_sync(path: str | Path, lags_s: np.ndarray, correlation: np.ndarray, offset_s: float,
              t_ref_s: np.ndarray, speed_ref: np.ndarray, t_imu_on_ref_s: np.ndarray, speed_imu: np.ndarray) -> None:
    """The time synchronisation: correlation against lag, and both angular speeds after the shift."""
    plt = _pyplot()
    fig, (a, b) = plt.subplots(2, 1, figsize=(10, 6))
    a.plot(np.asarray(lags_s) * 1e3, correlation, lw=0.8)
    a.axvline(offset_s * 1e3, color="red", lw=0.8, label=f"offset {offset_s * 1e3:.2f} ms")
    a.set_xlabel("time added to the IMU clock (ms)")
    a.set_ylabel("correlation of |ω|")
    a.legend(fontsize=8)
    a.grid(alpha=0.3)
    t0 = t_ref_s[0]
    b.plot(t_ref_s - t0, np.degrees(speed_ref), lw=0.8, label="reference")
    b.plot(t_imu_on_ref_s - t0, np.degrees(speed_imu), lw=0.6, label="IMU (shifted)", alpha=0.8)
    b.set_xlabel("time on the reference clock (s)")
    b.set_ylabel("|ω| low-passed (deg/s)")
    b.legend(fontsize=8)
    b.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def render_error_ribbon(path: str | Path, t_s: np.ndarray, q_ref_body: np.ndarray, error_deg: np.ndarray,
                        window_size: tuple[int, int] = (800, 600), max_points: int = 20000) -> None:
    """Offscreen picture of the ribbon swept by the estimate's unit pointer (``q_ref_body`` (N, 4) at ``t_s`` (N,)
    s), coloured by its total error (deg): the view's own ribbon (``viz.scene.ribbon_mesh``), every
    ``N // max_points``-th sample where both are valid."""
    from imurig.viz.offscreen import prefer_offscreen
    from imurig.viz.scene import ribbon_mesh

    prefer_offscreen()
    import pyvista as pv

    ok = np.isfinite(q_ref_body).all(axis=1) & np.isfinite(error_deg)
    t, q, e = np.asarray(t_s)[ok], q_ref_body[ok], np.asarray(error_deg)[ok]
    step = max(1, len(q) // max_points)
    mesh = ribbon_mesh(t[::step], q[::step])
    mesh.point_data["error_deg"] = np.repeat(e[::step].astype(np.float32), 2)
    plotter = pv.Plotter(off_screen=True, window_size=window_size)
    plotter.ren_win.SetMultiSamples(0)
    plotter.set_background("white")
    # the colour scale from 0°: an error is never negative, and the smallest one (~1e-17° at a start) is noise
    top = float(np.max(e[::step])) if len(e) else 1.0
    plotter.add_mesh(mesh, scalars="error_deg", cmap="plasma", ambient=0.45, diffuse=0.6,
                     clim=(0.0, top if top > 0 else 1.0),
                     scalar_bar_args={"title": "total error (deg)", "color": "black", "vertical": True,
                                      "position_x": 0.85, "position_y": 0.2, "height": 0.6})
    plotter.add_axes(color="black")
    plotter.camera_position = [(2.6, -2.6, 2.0), (0, 0, 0), (0, 0, 1)]
    plotter.screenshot(str(path))
    plotter.close()


def _img(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(path.name)}" src="data:image/png;base64,{data}">'


def write_html(path: str | Path, metrics: dict, images: list[Path], title: str) -> None:
    """A self-contained HTML page: the error table per estimator, the alignment, the warnings, the images."""
    m = jsonable(metrics)

    def fmt(v):
        if v is None:
            return "–"
        if isinstance(v, float):
            return f"{v:.6g}"
        if isinstance(v, dict):
            return ", ".join(f"{html.escape(str(k))} {fmt(x)}" for k, x in v.items())
        if isinstance(v, list):
            return ", ".join(fmt(x) for x in v)
        return html.escape(str(v))

    keys = ("rmse_total_deg", "rmse_heading_deg", "rmse_inclination_deg", "max_total_deg", "drift_deg_per_min",
            "samples_scored")
    # the column names may break after an underscore: the table then fits a 1280-px window (seen in Chromium)
    heads = "".join(f"<th>{k.replace('_', '_<wbr>')}</th>" for k in keys)
    rows = "".join(f"<tr><th>{html.escape(name)}</th>" + "".join(f"<td>{fmt(e.get(k))}</td>" for k in keys)
                   + f"<td>{fmt(e['alignment'].get('mode'))} {fmt(e['alignment'].get('angle_deg'))}°</td></tr>"
                   for name, e in m.get("estimators", {}).items())
    align_keys = ("time_offset_s", "time_offset_measured_s", "clock_drift_ppm", "time_sync_correlation",
                  "q_cluster_sensor", "misalignment_deg", "mount_singular_values", "mount_residual_deg_s",
                  "marker_residual_rms_mm", "reference_gap_fraction")
    align_rows = "".join(f"<tr><th>{k}</th><td>{fmt(m[k])}</td></tr>" for k in align_keys if k in m)
    warnings = "".join(f"<li>{html.escape(w)}</li>" for w in m.get("warnings", [])) or "<li>none</li>"
    body = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;max-width:1000px;margin:2em auto;padding:0 1em}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right}}td:first-child{{overflow-wrap:anywhere}}
img{{max-width:100%}}</style></head>
<body><h1>{html.escape(title)}</h1>
<p>IMU <code>{html.escape(str(m.get('imu', '')))}</code> against reference
<code>{html.escape(str(m.get('reference', '')))}</code> ({html.escape(str(m.get('reference_kind', '')))}).</p>
<h2>Errors (degrees, over the scored movement samples)</h2>
<table><tr><th>estimator</th>{heads}<th>reference alignment</th></tr>{rows}
</table>
{calibration_html(m)}
<h2>Alignment</h2><table>{align_rows}</table>
<h2>Warnings</h2><ul>{warnings}</ul>
<h2>Figures</h2>{''.join(_img(Path(p)) for p in images)}
</body></html>
"""
    Path(path).write_text(body)


# --- a rig ---------------------------------------------------------------------------------------------------

def plot_body_errors(path: str | Path, t_s: np.ndarray, bodies: dict, estimator: str, title: str = "") -> None:
    """Each body's total error (deg) over time for one estimator, one panel per body (``bodies``: name ->
    ``rig.check.rig_check.BodyArrays``); unscored time shaded."""
    plt = _pyplot()
    names = list(bodies)
    fig, axes = plt.subplots(len(names), 1, figsize=(10, 1.6 + 1.5 * len(names)), sharex=True, squeeze=False)
    t = np.asarray(t_s) - t_s[0]
    for ax, name in zip(axes[:, 0], names):
        b = bodies[name]
        e = b.errors_deg[estimator]
        ax.plot(t, e["total"], lw=0.8, label="total")
        ax.plot(t, e["heading"], lw=0.6, alpha=0.7, label="heading")
        ax.plot(t, e["inclination"], lw=0.6, alpha=0.7, label="inclination")
        off = ~np.asarray(b.scored, dtype=bool)
        if off.any():
            ax.fill_between(t, 0, 1, where=off, color="grey", alpha=0.15, transform=ax.get_xaxis_transform(),
                            linewidth=0)
        ax.set_ylabel(f"{name}\n(deg)")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper left", fontsize=8, ncol=3)
    axes[0, 0].set_title(title or f"{estimator}: each body's error against the reference (grey: not scored)")
    axes[-1, 0].set_xlabel("time on the reference clock (s from its first sample)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def plot_joint_angles(path: str | Path, t_s: np.ndarray, joints: dict, estimator: str, title: str = "") -> bool:
    """Per joint with an angle convention, each angle (deg) against time: the IMUs' (``estimator``) and the
    reference's overlaid (``joints``: child -> ``rig.check.rig_check.JointArrays``). False when no joint has angles."""
    rows = [(child, a) for child, j in joints.items() for a in j.angles_ref]
    if not rows:
        return False
    plt = _pyplot()
    fig, axes = plt.subplots(len(rows), 1, figsize=(10, 1.6 + 1.5 * len(rows)), sharex=True, squeeze=False)
    t = np.asarray(t_s) - t_s[0]
    for ax, (child, a) in zip(axes[:, 0], rows):
        j = joints[child]
        ax.plot(t, _break_wraps(j.angles_ref[a]), lw=1.0, color="black", label="reference")
        ax.plot(t, _break_wraps(j.angles_imu[estimator][a]), lw=0.8, color="tab:orange", alpha=0.9,
                label=f"IMU ({estimator})")
        ax.set_ylabel(f"{child}\n{a} (deg)")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper left", fontsize=8, ncol=2)
    axes[0, 0].set_title(title or "joint angles: child relative to parent")
    axes[-1, 0].set_xlabel("time on the reference clock (s from its first sample)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return True


def _break_wraps(angle_deg: np.ndarray) -> np.ndarray:
    """The angle with a gap where it wraps past ±180° (no vertical line across the plot)."""
    y = np.array(angle_deg, dtype=np.float64)
    jump = np.flatnonzero(np.abs(np.diff(y)) > 180.0)
    y[jump + 1] = np.nan
    return y


def _fmt(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return ", ".join(_fmt(x) for x in v)
    if isinstance(v, dict):
        return ", ".join(f"{html.escape(str(k))} {_fmt(x)}" for k, x in v.items())
    return html.escape(str(v))


def _table(header: list[str], rows: list[list]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_fmt(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def calibration_html(metrics: dict) -> str:
    """The check's sensor-calibration section: what corrected each sensor, and the same trial's RMSEs
    uncalibrated and calibrated side by side (``metrics["calibration"]``, ``rig.check.calibration_effect``)."""
    cal = metrics.get("calibration")
    if not cal:
        return ""
    applied = ", ".join(f"{html.escape(str(s))}: {html.escape(str(v))}" for s, v in cal.get("applied", {}).items())
    source = f" (from <code>{html.escape(str(cal['source']))}</code>)" if cal.get("source") else ""
    out = f"<h2>Sensor calibration</h2><p>{applied or 'uncalibrated'}{source}.</p>"
    rows = cal.get("before_after")
    if rows:
        keys = ("rmse_total_deg", "rmse_heading_deg", "rmse_inclination_deg", "samples_scored")
        body = [[r["body"] or "–", r["sensor"], r["estimator"], *[v for k in keys for v in r[k]]] for r in rows]
        out += ("<p>The same trial scored on the raw samples and on the calibrated ones (RMSE, degrees, over the "
                "scored movement samples):</p>"
                + _table(["body", "sensor", "estimator", "total raw", "total calibrated", "heading raw",
                          "heading calibrated", "inclination raw", "inclination calibrated", "samples raw",
                          "samples calibrated"], body))
    if cal.get("uncalibrated_error"):
        out += f"<p>The uncalibrated check failed: {html.escape(str(cal['uncalibrated_error']))}</p>"
    return out


# file names (the first two columns) break inside their cells, so a table fits the page: the page does not scroll
# sideways in a 1280-px window (seen in Chromium)
_STYLE = ("<style>body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em}table{border-collapse:"
          "collapse;margin-bottom:1em}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}"
          "td:nth-child(-n+2){overflow-wrap:anywhere}img{max-width:100%}"
          "td:first-child,th:first-child{text-align:left}</style>")


def write_rig_html(path: str | Path, metrics: dict, images: list[Path], title: str) -> None:
    """A self-contained page for a rig check: per estimator the rig-wide errors, per body and per joint the
    primary estimator's, the warnings and the images."""
    m = jsonable(metrics)
    est = [[n, e["rmse_total_deg"], e["rmse_heading_deg"], e["rmse_inclination_deg"], e["max_total_deg"],
            e["samples_scored"]] for n, e in m["estimators"].items()]
    bodies = [[b, x["sensor"], x["time_offset_s"], x["misalignment_deg"], x["rmse_total_deg"],
               x["rmse_heading_deg"], x["rmse_inclination_deg"], x.get("time_sync_correlation")]
              for b, x in m["bodies"].items()]
    joints = [[c, j["parent"], j["rmse_deg"], j["angle_rmse_deg"], j["samples_scored"],
               _held(j.get("heading", {}).get(m["estimator"]))]
              for c, j in m["joints"].items()]
    warnings = "".join(f"<li>{html.escape(w)}</li>" for w in m.get("warnings", [])) or "<li>none</li>"
    page = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>{html.escape(title)}</title>{_STYLE}</head>
<body><h1>{html.escape(title)}</h1>
<p>Rig <code>{html.escape(str(m.get('rig', '')))}</code>, IMUs <code>{html.escape(str(m.get('imu', '')))}</code>,
reference <code>{html.escape(str(m.get('reference', '')))}</code> ({html.escape(str(m.get('reference_kind', '')))}).
Rig clock offset {_fmt(m['time_offset_s'])} s (correlation {_fmt(m.get('time_sync_correlation'))}).</p>
<h2>Estimators (RMSE pooled over the bodies, degrees)</h2>
{_table(['estimator', 'total', 'heading', 'inclination', 'max', 'samples'], est)}
<h2>Bodies ({html.escape(str(m['estimator']))})</h2>
{_table(['body', 'sensor', 'time offset s', 'misalignment °', 'total °', 'heading °', 'inclination °',
         'sync corr.'], bodies)}
<h2>Joints ({html.escape(str(m['estimator']))}): rotation error parent → child and angle RMSEs (degrees)</h2>
{_table(['joint (child)', 'parent', 'rotation RMSE °', 'angle RMSE °', 'samples', 'heading held by'], joints)}
{calibration_html(m)}
<h2>Warnings</h2><ul>{warnings}</ul>
<h2>Figures</h2>{''.join(_img(Path(p)) for p in images)}
</body></html>
"""
    Path(path).write_text(page)


def _held(heading: dict | None) -> str:
    """A joint's heading cell: the joint that held the child's heading, its mean rating (how well the motion
    determined it, 0–1) and the heading's final 1σ; ``its sensor`` where nothing held it."""
    if not heading:
        return "its sensor"
    return f"{heading['joint']} (rated {heading['rating_mean']:.2f}, ±{heading['sigma_end_deg']:.1f}°)"


def write_summary_html(path: str | Path, rows: list[dict], title: str = "imurig check: summary") -> None:
    """One row per log: its reference, the primary estimator's errors (pooled over a rig's bodies), the clock
    offset, its warnings or its error, and a link to its own report (``report`` relative to ``path``)."""
    header = ["log", "reference", "estimator", "total °", "heading °", "incl. °", "max °", "offset s", "warnings",
              "report"]
    cells = []
    for r in rows:
        link = f'<a href="{html.escape(r["report"])}">report</a>' if r.get("report") else ""
        issue = html.escape(r["error"]) if r.get("error") else "<br>".join(html.escape(w) for w in r["warnings"])
        values = [r["log"], r["reference"], r.get("estimator", ""), r.get("rmse_total_deg"),
                  r.get("rmse_heading_deg"), r.get("rmse_inclination_deg"), r.get("max_total_deg"),
                  r.get("time_offset_s")]
        style = ' style="background:#fdd"' if r.get("error") else ""
        cells.append(f"<tr{style}>" + "".join(f"<td>{_fmt(jsonable(v))}</td>" for v in values)
                     + f'<td style="text-align:left">{issue or "none"}</td><td>{link}</td></tr>')
    head = "".join(f"<th>{h}</th>" for h in header)
    Path(path).write_text(f"""<!doctype html>
<html><head><meta charset="utf-8"><title>{html.escape(title)}</title>{_STYLE}</head>
<body><h1>{html.escape(title)}</h1><p>{len(rows)} logs, {sum(1 for r in rows if r.get('error'))} failed.</p>
<table><tr>{head}</tr>{''.join(cells)}</table></body></html>
""")
