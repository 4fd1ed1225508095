"""``imurig bench [--quick] [--json | --markdown] [--only PART ...] [--from RUN.json]``: imurig against its
peers, measured in the same run.

Each part's benchmark lives in ``cli/bench/<part>.py`` with ``run(quick) -> dict``; this command runs them,
merges their figures into one object (headline keys at the top level; a dict several parts add to is merged) and
prints a table with ratios against each peer, the JSON, or the README's section (``cli/bench/markdown.py``).
"""
from __future__ import annotations

import contextlib
import importlib
import json
import sys
import time
from pathlib import Path

PARTS = ("integrate", "accuracy", "decode", "view", "pipeline", "live", "recording", "check", "check_qmt", "allan",
         "joint_heading", "check_batch", "reference")
PEERS_FASTER_IS_BETTER = ("integrate_samples_per_s", "check_frames_per_s")
PEERS_SMALLER_IS_BETTER = ("coning_final_error_deg", "check_time_offset_ms", "check_error_angles_ms")


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="benchmark imurig against its peers (integration, accuracy, decoding, view, "
                                     "latency, live capacity)",
                       description="Measure imurig and its peers in the same run: integration speed (batch, per "
                                   "sample, per read) and coning accuracy, accuracy on the BROAD trials, the check "
                                   "against qmt, decoding throughput (and agreement with x-io's parser), view frame "
                                   "rate, latency offscreen and in the real window, the whole live pipeline's "
                                   "capacity and the readers'. Peers that are not installed are skipped with a note; "
                                   "the window figures need a display or Xvfb. The full run takes about 22 minutes "
                                   "on a 2-core machine.")
    p.add_argument("--quick", action="store_true", help="small sizes and few repeats (a check that it works)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    out.add_argument("--markdown", action="store_true",
                     help="print the README's benchmark section (every ratio with its scope) instead of the table")
    p.add_argument("--only", nargs="+", choices=PARTS, metavar="PART", help=f"run only these parts: {', '.join(PARTS)}")
    p.add_argument("--from", dest="from_json", metavar="RUN.json",
                   help="measure nothing: print the table or --markdown of a saved --json run")
    p.add_argument("--data", metavar="CHECKOUT",
                   help="the imurig repository folder whose replay_logs/ most parts read (default: found from the "
                        "installed package, else the current folder)")
    p.set_defaults(run=run)


def run_parts(parts, quick: bool, progress=None) -> dict:
    """Run the parts' benchmarks; a part that fails is reported under ``errors`` and the others still run."""
    from imurig.cli.bench.machine import machine

    result: dict = {"machine": machine(), "quick": quick, "parts": {}, "errors": {}}
    for part in parts:
        if progress:
            progress(f"imurig bench: {part} …")
        t0 = time.perf_counter()
        try:
            module = importlib.import_module(f"imurig.cli.bench.{part}")
            figures = module.run(quick=quick)
        except Exception as exc:  # a broken part must not hide the others' figures  # noqa: BLE001
            result["errors"][part] = f"{type(exc).__name__}: {exc}"
            if progress:        # said at once, so that a log without the JSON still tells what broke
                progress(f"imurig bench: {part} FAILED: {result['errors'][part]}")
            continue
        figures["elapsed_s"] = round(time.perf_counter() - t0, 2)
        if progress:
            progress(f"imurig bench: {part} done in {figures['elapsed_s']:.0f} s")
        result["parts"][part] = figures
        for key, value in figures.items():     # headline keys at the top level
            if key == "elapsed_s":
                continue
            if key not in result:
                result[key] = value
            elif isinstance(result[key], dict) and isinstance(value, dict):   # several parts add to one key
                result[key] = {**result[key], **value}
    if "integrate" in result["parts"]:
        result["kernels"] = result["parts"]["integrate"]["kernels"]
    else:
        from imurig.rig.estimate.integrate import have_numba

        result["kernels"] = "numba" if have_numba() else "numpy (no numba)"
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
    for key in ("decode_mb_per_s", "decode_samples_per_s", "view_fps", "latency_ms", "latency_ms_window",
                "sensors_1khz_no_loss", "reader_sensors_1khz_no_loss", "live_cpu_us_per_sample", "broad_rmse_deg",
                "check_vs_qmt", "streaming_us_per_sample", "udp_sensors_1khz_no_loss", "reference_live"):
        if key in result:
            value = result[key]
            text = ", ".join(f"{k}: {_fmt(v)}" for k, v in value.items()) if isinstance(value, dict) else _fmt(value)
            lines.append(f"\n{key}: {text}")
    allan = result.get("allan_vs_allantools")
    if allan:
        lines.append(f"\nallan_vs_allantools: imurig {allan['worst_speedup']}x allantools' speed at worst "
                     f"(largest relative difference {allan['max_rel_diff']:.1e}; {allan['scope']})")
    joint = result.get("joint_heading")
    if joint:
        h = {k: v["rel_heading_rms_deg"] for k, v in joint["hinge"].items() if isinstance(v, dict)}
        peer = (f", qmt {h['qmt']}°; imurig {joint['hinge']['imurig_speedup_vs_qmt']}x qmt's speed" if "qmt" in h
                else "")
        lines.append(f"\njoint_heading: hinge relative heading RMS 6D {h['6d']}°, imurig offline {h['offline']}° / "
                     f"causal {h['causal']}°{peer} ({joint['scope']})")
    lines.append(f"\nintegrator kernels: {result.get('kernels')}")
    for part, err in result["errors"].items():
        lines.append(f"\n{part}: FAILED {err}")
    return "\n".join(lines)


def run(args) -> int:
    from imurig.cli.bench.markdown import markdown

    if args.from_json:
        from imurig.errors import InputError

        try:
            with open(args.from_json) as f:
                result = json.load(f)
            missing = [k for k in ("cpu", "cores", "python", "numpy", "date") if k not in result["machine"]]
            if missing or not isinstance(result["errors"], dict):
                raise ValueError(f"machine lacks {missing}" if missing else "errors is not a mapping")
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise InputError(f"{args.from_json}: not a saved `imurig bench --json` run ({exc})") from None
    else:
        from imurig.cli.bench import _data

        parts = args.only or PARTS
        if args.data is not None:
            _data.data_root = Path(args.data)
        if any(part in _data.NEEDS_DATA for part in parts):
            _data.bundled_file("replay_logs/broad07_xsens.mcap")   # said in one line before anything is measured
        # a peer that prints its warnings (qmt's alignOptImu) must not land in the --json or --markdown output
        with contextlib.redirect_stdout(sys.stderr):
            result = run_parts(parts, args.quick, progress=lambda m: print(m, file=sys.stderr, flush=True))
    if args.json:
        print(json.dumps(result, indent=2, default=float))
    elif args.markdown:
        print(markdown(result), end="")
    else:
        print(table(result))
    return 1 if result["errors"] else 0
