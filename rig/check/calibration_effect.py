"""The check's proof of a sensor calibration: the same trial scored uncalibrated and calibrated, side by side.

A check given a calibration (a rig's ``[sensor.ID]`` tables, or ``CheckParams.calibration`` for one sensor) runs
twice: once on the raw samples, once on the corrected ones (each a whole check: its own clock sync, mount and
alignment). :func:`before_after` puts the two results' RMSEs in one table, per body (its sensor) and estimator;
the metrics carry it as ``calibration.before_after`` (``metrics.json``), the report as a table and the command
line as :func:`before_after_text`.
"""
from __future__ import annotations

import math

#: the RMSEs compared (degrees), as the metrics name them
RMSE_KEYS = ("rmse_total_deg", "rmse_heading_deg", "rmse_inclination_deg")


def _row(body: str, sensor: str, estimator: str, before: dict, after: dict, calibration: str) -> dict:
    return {"body": body, "sensor": sensor, "estimator": estimator, "calibration": calibration,
            "samples_scored": [before.get("samples_scored"), after.get("samples_scored")],
            **{k: [before.get(k), after.get(k)] for k in RMSE_KEYS}}


def before_after(before: dict, after: dict, calibrations: dict[str, str]) -> list[dict]:
    """Rows of the side-by-side table from the metrics of an uncalibrated and a calibrated check of the same trial
    (both one-sensor checks, or both rig checks). Each row: ``body``, ``sensor``, ``estimator``, ``calibration``
    (what corrected that sensor, ``SensorCalibration.describe()``), and for each of :data:`RMSE_KEYS` and
    ``samples_scored`` the pair ``[uncalibrated, calibrated]``. ``calibrations``: sensor id -> that description
    (a one-sensor check: its one entry)."""
    rows = []
    if "bodies" in after:                                  # a rig check: per body, its sensor
        for name in after["estimators"]:
            for body, a in after["estimators"][name]["bodies"].items():
                b = before["estimators"].get(name, {}).get("bodies", {}).get(body, {})
                sensor = after["bodies"][body]["sensor"]
                rows.append(_row(body, sensor, name, b, a, calibrations.get(sensor, "uncalibrated")))
        return rows
    sensor, what = next(iter(calibrations.items()))
    for name, a in after["estimators"].items():
        rows.append(_row("", sensor, name, before["estimators"].get(name, {}), a, what))
    return rows


def _deg(v) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{v:.3f}"


def before_after_text(rows: list[dict]) -> str:
    """The table as text (one line per row): body/sensor, estimator, then total, heading and inclination RMSE
    (degrees) uncalibrated → calibrated."""
    head = ["body/sensor", "estimator", "calibration", "total° raw", "cal", "heading° raw", "cal",
            "inclination° raw", "cal"]
    lines = [[f"{r['body']}/{r['sensor']}" if r["body"] else r["sensor"], r["estimator"], r["calibration"],
              *[_deg(v) for k in RMSE_KEYS for v in r[k]]] for r in rows]
    widths = [max(len(str(x)) for x in col) for col in zip(head, *lines)]
    return "\n".join("  ".join(f"{x:<{w}}" if i < 3 else f"{x:>{w}}" for i, (x, w) in enumerate(zip(line, widths)))
                     for line in [head, *lines])


__all__ = ["RMSE_KEYS", "before_after", "before_after_text"]
