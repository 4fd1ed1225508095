"""Soak test of the live path: 4 simulated Xsens sensors at 1 kHz through ptys for N minutes.

    python3 tests/soak/soak.py --minutes 10          # the full soak (run it with nice: it loads the machine)
    python3 tests/soak/soak.py --minutes 0.2 --json  # the short version a test runs in CI

Prints samples sent / received / lost, counter breaks, gaps, queue drops, RSS (now and peak) at the start and the
end, and CPU per sensor (reader thread and whole process). Exit status 0 when nothing was lost, 1 otherwise.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from imurig.cli.bench.live import no_loss, run_load  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="duration (default 10)")
    parser.add_argument("--sensors", type=int, default=4, help="simulated sensors (default 4)")
    parser.add_argument("--rate-hz", type=float, default=1000.0, help="sample rate of each sensor (default 1000)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    figures = run_load(args.sensors, args.minutes * 60.0, rate_hz=args.rate_hz,
                       progress=lambda m: print(f"soak: {m}", file=sys.stderr, flush=True))
    figures["no_loss"] = no_loss(figures)
    if args.json:
        print(json.dumps(figures))
    else:
        for key, value in figures.items():
            print(f"{key:28s} {value}")
    return 0 if figures["no_loss"] else 1


if __name__ == "__main__":
    sys.exit(main())
