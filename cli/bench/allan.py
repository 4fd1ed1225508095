"""The Allan deviation against its peer, allantools, on real static stretches: time and agreement.

The arrays are the rest phases of the bundled BROAD trials (the first and the last still stretch of each, found by
:func:`imurig.rig.calibration.noise.still_stretches`; gyro and accelerometer, 6 columns, 285.7 Hz), and the longest
of them repeated end to end to one long column (a length no bundled rest has; the curve of a repeated series is not
a sensor's, only the timing is looked at). Both tools get the same array, the same octave τ set and the overlapping
estimator (allantools' ``oadev(data_type="freq")``, one call per column; imurig's ``overlapping_adev``, one call for
all columns); each run is ``CALLS`` calls, the two tools alternate, and the worst of ``RUNS`` runs is kept.

Run ``python -m imurig.cli.bench.allan`` for a table (allantools is in the ``test`` and ``bench`` extras).
"""
from __future__ import annotations

import sys
import time

import numpy as np

from imurig.cli.bench._data import bundled_file

TRIALS = ("02_undisturbed_slow_rotation_B", "07_undisturbed_fast_rotation_B", "10_undisturbed_slow_translation_A",
          "24_disturbed_tapping_A", "33_disturbed_attached_magnet_2cm")
RUNS = 3
CALLS = 5
LONG_SAMPLES = 1_000_000


def arrays() -> list[tuple[str, np.ndarray, float]]:
    """``(name, array (N, k), rate_hz)``: each trial's longest rest, and one long column."""
    from imurig.drivers.broad import read_broad
    from imurig.rig.calibration.noise import still_stretches

    out = []
    for name in TRIALS:
        trial = read_broad(bundled_file(f"replay_logs/broad/{name}.hdf5"))
        t0, t1 = still_stretches(trial.block)[0]
        rows = (trial.t_s >= t0) & (trial.t_s <= t1)
        out.append((f"{name[:2]} rest {t0:.0f}-{t1:.0f} s",
                    np.column_stack([trial.block.gyro_rad_s[rows], trial.block.accel_m_s2[rows]]), trial.rate_hz))
    longest = max(out, key=lambda a: len(a[1]))
    column = np.resize(longest[1][:, 0], LONG_SAMPLES)[:, None]
    out.append((f"{longest[0][:2]} gyro x repeated", column, longest[2]))
    return out


def measure(array: np.ndarray, rate_hz: float) -> dict:
    """Worst-of-runs wall time of both tools on ``array``, and their largest relative difference."""
    import allantools

    from imurig.rig.calibration.allan import octave_m, overlapping_adev

    m = octave_m(len(array))
    tau = m / rate_hz
    columns = [np.ascontiguousarray(array[:, j]) for j in range(array.shape[1])]

    def theirs():
        return [allantools.oadev(c, rate=rate_hz, data_type="freq", taus=tau)[1] for c in columns]

    def ours():
        return overlapping_adev(array, rate_hz, m)[0]

    times = {"allantools": [], "imurig": []}
    for k in range(RUNS):
        order = (("allantools", theirs), ("imurig", ours))
        for name, fn in (order if k % 2 == 0 else order[::-1]):      # the order alternates run by run
            start = time.perf_counter()
            for _ in range(CALLS):
                fn()
            times[name].append((time.perf_counter() - start) / CALLS)
    diff = float(np.max(np.abs(ours() / np.column_stack(theirs()) - 1)))
    worst = {k: max(v) for k, v in times.items()}
    return {"samples": len(array), "columns": array.shape[1], "taus": len(m),
            "allantools_s": worst["allantools"], "imurig_s": worst["imurig"],
            "speedup": worst["allantools"] / worst["imurig"], "max_rel_diff": diff}


def rows(quick: bool = False) -> list[dict]:
    """One row per array (:func:`arrays`; ``quick``: the first trial's rest only)."""
    chosen = arrays()[:1] if quick else arrays()
    return [{"array": name, **measure(a, rate)} for name, a, rate in chosen]


def run(quick: bool = False) -> dict:
    """The ``allan`` part of ``imurig bench``: the rows, and the worst speed-up over them (offline, real rests)."""
    measured = rows(quick)
    return {"allan_vs_allantools": {
        "scope": "offline Allan deviation curve only (overlapping, octave τ), same array, same τ; "
                 + ("one real BROAD rest" if quick else "real BROAD rests and one long repeated column")
                 + f", worst of {RUNS} runs alternating",
        "worst_speedup": round(min(r["speedup"] for r in measured), 2),
        "max_rel_diff": max(r["max_rel_diff"] for r in measured),
        "rows": measured}}


def main() -> int:
    measured = rows()
    print("| array | samples × columns | τ | allantools ms | imurig ms | speed-up | max rel. diff |")
    print("|---|---|---|---|---|---|---|")
    for r in measured:
        print(f"| {r['array']} | {r['samples']} × {r['columns']} | {r['taus']} | {r['allantools_s'] * 1e3:.2f} | "
              f"{r['imurig_s'] * 1e3:.2f} | {r['speedup']:.1f}× | {r['max_rel_diff']:.1e} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
