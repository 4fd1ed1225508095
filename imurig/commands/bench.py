"""``imurig bench [--quick] [--json] [--only PART ...]``: imurig against its peers, measured in the same run.

Each part's benchmark lives in ``imurig/bench/<part>.py`` with ``run(quick) -> dict``; this command runs them,
merges their figures into one object and prints a table with ratios against each peer.
"""
from __future__ import annotations

import importlib
import json
import os
import platform
import sys
import time

PARTS = ("integrate", "decode", "view", "live", "recording", "check")
PEERS_FASTER_IS_BETTER = ("integrate_samples_per_s", "check_frames_per_s")
PEERS_SMALLER_IS_BETTER = ("coning_final_error_deg", "check_time_offset_ms", "check_error_angles_ms")


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="benchmark imurig against its peers (integration, decoding, view, latency)",
                       description="Measure imurig and its peers in the same run: integration speed and coning "
                                   "accuracy, decoding throughput, view frame rate, live latency and capacity. "
                                   "Peers that are not installed are skipped with a note.")
    p.add_argument("--quick", action="store_true", help="small sizes and few repeats (a check that it works)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--only", nargs="+", choices=PARTS, metavar="PART", help=f"run only these parts: {PARTS}")
    p.set_defaults(run=run)


def machine() -> dict:
    """The facts a figure needs to be read with."""
    import numpy

    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "numpy": numpy.__version__,
            "platform": platform.platform(), "date": time.strftime("%Y-%m-%d")}


def run_parts(parts, quick: bool, progress=None) -> dict:
    """Run the parts' benchmarks; a part that fails is reported under ``errors`` and the others still run."""
    result: dict = {"machine": machine(), "quick": quick, "parts": {}, "errors": {}}
    for part in parts:
        if progress:
            progress(f"imurig bench: {part} …")
        t0 = time.perf_counter()
        try:
            module = importlib.import_module(f"imurig.bench.{part}")
            figures = module.run(quick=quick)
        except Exception as exc:  # a broken part must not hide the others' figures  # noqa: BLE001
            result["errors"][part] = f"{type(exc).__name__}: {exc}"
            continue
        figures["elapsed_s"] = round(time.perf_counter() - t0, 2)
        result["parts"][part] = figures
        for key, value in figures.items():     # headline keys at the top level
            if key not in ("elapsed_s",) and key not in result:
                result[key] = value
    return result


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def table(result: dict) -> str:
    """A text table: headline figures, then ratios of imurig against each peer."""
    lines = [f"machine: {result['machine']['cpu']} ({result['machine']['cores']} cores), "
             f"Python {result['machine']['python']}, numpy {result['machine']['numpy']}, {result['machine']['date']}"]
    for key in PEERS_FASTER_IS_BETTER + PEERS_SMALLER_IS_BETTER:
        figures = result.get(key)
        if not isinstance(figures, dict) or not isinstance(figures.get("imurig"), (int, float)):
            continue
        ours = figures["imurig"]
        lines.append(f"\n{key}")
        lines.append(f"  {'':22s} {'value':>12s} {'imurig advantage':>18s}")
        for name, value in figures.items():
            if not isinstance(value, (int, float)) or not value:
                lines.append(f"  {name:22s} {_fmt(value):>12s}")
                continue
            ratio = ours / value if key in PEERS_FASTER_IS_BETTER else value / ours if ours else float("inf")
            lines.append(f"  {name:22s} {_fmt(value):>12s} {ratio:>17.3g}x")
    for key in ("decode_mb_per_s", "decode_samples_per_s", "view_fps", "latency_ms", "sensors_1khz_no_loss"):
        if key in result:
            value = result[key]
            text = ", ".join(f"{k}: {_fmt(v)}" for k, v in value.items()) if isinstance(value, dict) else _fmt(value)
            lines.append(f"\n{key}: {text}")
    for part, err in result["errors"].items():
        lines.append(f"\n{part}: FAILED {err}")
    return "\n".join(lines)


def run(args) -> int:
    parts = args.only or PARTS
    result = run_parts(parts, args.quick, progress=lambda m: print(m, file=sys.stderr, flush=True))
    if args.json:
        print(json.dumps(result, indent=2, default=float))
    else:
        print(table(result))
    return 1 if result["errors"] else 0
