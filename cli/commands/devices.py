"""``imurig devices``: list serial ports with their USB ids; with ``--ble`` / ``--network``, the Bluetooth LE IMUs in
range and the x-IMU3s announcing themselves on the network, with the ``--port`` that opens each."""
from __future__ import annotations

import json
import sys

from imurig.drivers.ports import list_ports


def add_parser(sub) -> None:
    p = sub.add_parser("devices", help="list serial ports with their USB ids (--ble, --network: wireless IMUs)",
                       description="List the serial ports of this machine: device path, USB VID:PID, USB serial "
                                   "number (what 'imurig record' uses to find a device again after an unplug), "
                                   "manufacturer and description. With --ble and/or --network, list instead the "
                                   "Bluetooth LE devices in range that imurig can read and the x-IMU3s announcing "
                                   "themselves on the network, each with the --port that opens it.")
    p.add_argument("--json", action="store_true", help="one JSON object per port or device instead of a table")
    p.add_argument("--ble", action="store_true",
                   help="scan for Bluetooth LE IMUs imurig can read (name, address, RSSI, protocol, --port ble://...)")
    p.add_argument("--network", action="store_true",
                   help="listen for x-IMU3 network announcements (UDP broadcast): --port tcp://... / udp://...")
    p.add_argument("--seconds", type=float, default=4.0, metavar="S",
                   help="how long to scan and listen (default 4; x-IMU3s announce once a second)")
    p.add_argument("--all", action="store_true", help="with --ble: every BLE device seen, not only the IMUs")
    p.add_argument("--announce-port", type=int, default=10000, metavar="P",
                   help="the UDP port x-IMU3 announcements arrive on (default 10000)")
    p.set_defaults(run=run)


def _table(rows: list[tuple[str, ...]]) -> None:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for row in rows:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip())


def run(args) -> int:
    if args.ble or args.network:
        return _run_wireless(args)
    ports = list_ports()
    if args.json:
        for info in ports:
            print(json.dumps({"device": info.device, "usb_id": info.usb_id, "serial_number": info.serial_number,
                              "manufacturer": info.manufacturer, "product": info.product,
                              "description": info.description, "location": info.location, "hwid": info.hwid}))
        return 0
    if not ports:
        print("imurig devices: no serial ports found (a USB adapter shows up as /dev/ttyUSB* or /dev/ttyACM*; "
              "check the cable and 'dmesg'); --ble and --network list wireless IMUs", file=sys.stderr)
        return 0
    rows = [("device", "usb id", "serial number", "manufacturer", "description")]
    rows += [(p.device, p.usb_id or "-", p.serial_number or "-", p.manufacturer or "-", p.description or "-")
             for p in ports]
    _table(rows)
    return 0


def _run_wireless(args) -> int:
    """--ble / --network. Exit 0 whatever was found: a part that could not run (no Bluetooth here, the port taken)
    says why in one line on stderr, as 'no serial ports found' does."""
    from imurig.drivers.links.discovery import discover

    found = discover(ble=args.ble, network=args.network, seconds=args.seconds, announce_port=args.announce_port)
    if found.ble_error:
        print(f"imurig devices: {found.ble_error}", file=sys.stderr)
    if found.network_error:
        print(f"imurig devices: {found.network_error}", file=sys.stderr)
    ble = [s for s in found.ble or () if args.all or s.profile is not None]
    ximu3 = found.network.devices if found.network is not None else []
    if args.json:
        for item in [*ble, *ximu3]:
            print(json.dumps(item.as_json()))
    else:
        if ble:
            rows = [("name", "address", "rssi", "looks like", "open with")]
            rows += [(s.name or "-", s.address, "-" if s.rssi is None else f"{s.rssi} dBm",
                      s.profile.label if s.profile else "-",
                      f"--port {s.url}" if s.readable else ("no decoder in imurig" if s.profile else "-"))
                     for s in ble]
            _table(rows)
        if ximu3:
            if ble:
                print()
            rows = [("x-IMU3", "serial number", "ip", "wi-fi", "battery", "open with (tcp)", "or (udp)")]
            rows += [(d.name or "-", d.serial_number or "-", d.ip or "-", f"{d.rssi}%" if d.rssi >= 0 else "-",
                      f"{d.battery}%" + (f" {d.charging}" if d.charging else "") if d.battery >= 0 else "-",
                      f"--port {d.tcp_url}" if d.tcp_url else "-", f"--port {d.udp_url}" if d.udp_url else "-")
                     for d in ximu3]
            _table(rows)
    if found.ble is not None and not ble:
        others = len(found.ble)
        print(f"imurig devices: no BLE device imurig can read seen in {args.seconds:g} s"
              + (f" ({others} other device{'s' if others != 1 else ''} seen; --all lists them)" if others else "")
              + " (is it on, and not connected to another host such as a phone app?)", file=sys.stderr)
    if found.network is not None and not ximu3:
        ignored = found.network.ignored
        print(f"imurig devices: no x-IMU3 announced itself on UDP port {args.announce_port} in {args.seconds:g} s"
              + (f" ({ignored} other datagram{'s' if ignored != 1 else ''} ignored)" if ignored else "")
              + " (is it on, and on this machine's network? a firewall may drop broadcasts)", file=sys.stderr)
    return 0
