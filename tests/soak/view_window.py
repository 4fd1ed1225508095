"""What the legible scene costs a frame: the real view (offscreen EGL, 800×600, MSAA off, --lean, 1 kHz input,
17 new samples a frame) holding a long trail, drawn everything (as before) or in a time window whose older part is
faded and cut (``ViewOptions.trail_s``; the fading repaints the whole trail at most every ``hud_interval_s``),
with and without the labels. Median frame time (update + render + WaitForCompletion) of ``--frames`` frames after
three warm-up ones, wall clock, with the process's CPU time.

    python3 tests/soak/view_window.py                 # 100 000 samples of trail, 60 frames each way
    python3 tests/soak/view_window.py --samples 20000 --frames 20 --json
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from imurig.cli.bench.view import RATE_HZ, motion  # noqa: E402


def frame_times(n: int, frames: int, trail_s: float | None, labels: bool) -> dict:
    from imurig import quat
    from imurig.drivers.sample import Sample
    from imurig.rig.estimate.bias import BiasSpec
    from imurig.rig.estimate.integrate import integrate
    from imurig.rig.model import default_rig
    from imurig.rig.stream import RigStream, SensorSetup, StreamParams
    from imurig.viz.ribbon import pointer_tip_path
    from imurig.viz.scene import new_plotter
    from imurig.viz.view import RibbonView, ViewOptions

    per_frame = 17
    t, gyro = motion(n + per_frame * (frames + 3))
    batch = slice(0, n)
    samples = [Sample("s", float(ti), gyro_rad_s=tuple(map(float, wi))) for ti, wi in zip(t[n:], gyro[n:])]

    class Source:
        status = None
        i = 0

        def drain(self):
            self.i += per_frame
            return samples[self.i - per_frame:self.i]

    rig = default_rig("s")
    q, _ = integrate(t[batch], gyro[batch], method="zoh")
    stream = RigStream(rig, {"s": Source()}, StreamParams(bias=BiasSpec("none")),
                       {"s": SensorSetup(rate_hz=RATE_HZ, q0=q[-1])})
    plotter = new_plotter(True, (800, 600))
    view = RibbonView(plotter, rig, ViewOptions(lean=True, trail_s=trail_s, labels=labels), frames=stream.step)
    sweep = next(iter(view.rig_scene.sweeps.values()))
    for a in range(0, n, 65536):                    # the trail so far, through the trail code
        b = min(a + 65536, n)
        sweep.append(pointer_tip_path(q[a:b]), quat.as_matrix(q[a:b]), t[a:b], times=t[a:b])
    view._t_zero, view._t_last, view._value_max = 0.0, float(t[n - 1]), float(t[n - 1])
    rw = plotter.render_window
    wall, cpu = [], []
    for k in range(frames + 3):
        t0, c0 = time.perf_counter(), time.process_time()
        view.step()
        rw.Render()
        rw.WaitForCompletion()
        if k >= 3:
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    drawn = sweep.drawn_rings
    plotter.close()
    return {"median_ms": round(statistics.median(wall) * 1e3, 2), "max_ms": round(max(wall) * 1e3, 2),
            "cpu_median_ms": round(statistics.median(cpu) * 1e3, 2), "drawn_rings": drawn}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=100_000, help="trail length (default 100000)")
    parser.add_argument("--frames", type=int, default=60, help="frames timed each way (default 60)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    from imurig.viz.offscreen import prefer_offscreen

    prefer_offscreen()
    out = {}
    for name, trail_s, labels in (("everything", None, False), ("everything + labels", None, True),
                                  ("6 s window, faded", 6.0, False), ("6 s window + labels", 6.0, True)):
        out[name] = frame_times(args.samples, args.frames, trail_s, labels)
    if args.json:
        print(json.dumps(out))
    else:
        for name, r in out.items():
            print(f"{name:<22} {r['median_ms']:7.2f} ms (max {r['max_ms']:.1f}, CPU {r['cpu_median_ms']:.1f}), "
                  f"{r['drawn_rings']} rings drawn")
    return 0


if __name__ == "__main__":
    sys.exit(main())
