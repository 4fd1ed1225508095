"""``imurig devices``: list serial ports with their USB ids."""
from __future__ import annotations

import json
import sys

from imurig.drivers.ports import list_ports


def add_parser(sub) -> None:
    p = sub.add_parser("devices", help="list serial ports with their USB ids",
                       description="List the serial ports of this machine: device path, USB VID:PID, USB serial "
                                   "number (what 'imurig record' uses to find a device again after an unplug), "
                                   "manufacturer and description.")
    p.add_argument("--json", action="store_true", help="one JSON object per port instead of a table")
    p.set_defaults(run=run)


def run(args) -> int:
    ports = list_ports()
    if args.json:
        for info in ports:
            print(json.dumps({"device": info.device, "usb_id": info.usb_id, "serial_number": info.serial_number,
                              "manufacturer": info.manufacturer, "product": info.product,
                              "description": info.description, "location": info.location, "hwid": info.hwid}))
        return 0
    if not ports:
        print("imurig devices: no serial ports found (a USB adapter shows up as /dev/ttyUSB* or /dev/ttyACM*; "
              "check the cable and 'dmesg')", file=sys.stderr)
        return 0
    rows = [("device", "usb id", "serial number", "manufacturer", "description")]
    rows += [(p.device, p.usb_id or "-", p.serial_number or "-", p.manufacturer or "-", p.description or "-")
             for p in ports]
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for row in rows:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip())
    return 0
