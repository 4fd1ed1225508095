"""The optical reference of a live session (``imurig live --reference qtm://HOST[:PORT]``): the source opened and
drained once per view frame (before the IMU stream's step, so that each new sample finds the frames received with
it), one :class:`~imurig.rig.check.live_alignment.LiveAlignment` per sensor whose body has a reference (the stream's
``SensorSetup.reference``: the error of every sample), the HUD's reference lines, the align key (``a``), the fields
a mark adds, the recording of the frames, and what is said on stderr (a server absent or gone: one line each time
its state changes; the IMU view goes on)."""
from __future__ import annotations

import math
import sys
import time

from imurig.errors import InputError


class LiveReferenceSession:
    """``url`` the reference, ``rig`` the rig (bodies with ``markers``/``reference``), ``kind`` the error kind,
    ``check_folder`` a previous check's output (its mount), ``say`` a line on stderr."""

    def __init__(self, url: str, rig, *, kind: str = "total", check_folder: str | None = None, source=None,
                 say=lambda text: print(f"imurig live: {text}", file=sys.stderr, flush=True)) -> None:
        from imurig.drivers.reference.base import open_reference
        from imurig.rig.check.live_alignment import LiveAlignment
        from imurig.rig.check.reference_stream import ReferenceStream

        self.say = say
        self.source = source if source is not None else open_reference(url)
        self.stream = ReferenceStream.for_rig(self.source, rig)
        mount, mount_source = None, "online"
        if check_folder:
            from imurig.rig.check.replay_reference import read_check_folder

            checked = read_check_folder(check_folder)
            if checked.get("q_cluster_sensor") is None:
                raise InputError(f"{check_folder}: metrics.json has no q_cluster_sensor (a check of one sensor "
                                 f"against markers writes it)", param="from_check")
            mount, mount_source = checked["q_cluster_sensor"], f"from {check_folder}"
        by_body = {b.name: b for b in rig.bodies}
        self.alignments: dict[str, LiveAlignment] = {}
        for name, track in self.stream.tracks.items():
            sensor = by_body[name].sensor
            if sensor is None:
                raise InputError(f"body {name}: a reference needs the body's sensor", param="rig")
            self.alignments[sensor] = LiveAlignment(track, kind, self._lab_up(), mount, mount_source)
        self.recorder = None
        self._said = ""

    def _lab_up(self) -> str:
        up = str(getattr(self.source, "lab_up", "") or "z").lower().lstrip("+-")
        return up if up in ("x", "y", "z") else "z"

    def setups(self) -> dict:
        """``SensorSetup`` per sensor with a reference, for the rig stream."""
        from imurig.rig.stream import SensorSetup

        return {s: SensorSetup(reference=a) for s, a in self.alignments.items()}

    def bind(self, stream, sources: dict) -> None:
        """Once the stream exists: each alignment maps its sensor's device times through its source's clock map."""
        for sensor, a in self.alignments.items():
            src = sources[sensor]
            a.bind(lambda t, src=src: src.clock_map.to_host(t),
                   lambda s=sensor: stream.sensors[s].t_first_s)

    def start(self, sink=None, log_offset_ns: int = 0) -> None:
        """Connect in the background; with a ``sink`` (the recording's), its frames are written there too
        (:class:`~imurig.rig.channels.reference_channels.ReferenceRecorder`, on the recording's log clock)."""
        if sink is not None:
            from imurig.rig.channels.reference_channels import ReferenceRecorder

            self.recorder = ReferenceRecorder([sink], log_offset_ns, self.source.url)
        self.source.start()

    def stop(self) -> None:
        self.source.stop()
        try:
            self.update()                      # what came since the last frame, to the recording
        except InputError:
            pass                               # said already (a name not streamed)

    def frames(self, step):
        """``step`` (the IMU stream's) wrapped: the reference drained first, then the stream stepped."""
        def frame():
            self.update()
            return step()

        return frame

    def update(self) -> None:
        drained = self.stream.update()
        if self.recorder is not None and drained:       # the recording gets every frame as received
            try:
                self.recorder.write(drained)
            except Exception as exc:  # noqa: BLE001 - a failing recording stops recording, not the view
                self.say(f"the reference's recording stopped: {exc}; the view goes on")
                self.recorder = None
        for a in self.alignments.values():
            a.maybe_refit()
        self._say_status()

    def _say_status(self) -> None:
        st = self.source.status
        text = st.last_error if not st.connected else ""
        if st.connected and self._said:
            self.say(f"{self.source.url}: connected; the reference is back")
        elif text and text != self._said:
            self.say(f"{text}; the IMU view goes on")
        self._said = text

    # ------------------------------------------------------------------ HUD, keys, marks
    def hud(self) -> str:
        """The HUD's reference lines: the stream's health, then per body its occlusion and alignment."""
        st = self.source.status
        if st.connected:
            rate = "-" if math.isnan(st.rate_hz) else f"{st.rate_hz:.0f} Hz"
            lat = "-" if math.isnan(st.latency_ms) else f"{st.latency_ms:.1f} ms"
            head = (f"ref {self.source.url}: {rate}, latency {lat}, {st.dropped} dropped, "
                    f"{st.out_of_order + self.stream.late} out of order")
        else:
            head = f"ref {self.source.url}: not connected" + (f" ({st.last_error})" if st.last_error else "")
        f = self.stream.latest
        quiet_s = time.monotonic() - f.host_time_ns * 1e-9 if f is not None else math.nan
        if st.connected and quiet_s > 0.5:          # a stream that stopped: its bodies' error is a gap meanwhile
            head += f"; no frame for {quiet_s:.1f} s"
        lines = [head]
        for sensor, a in self.alignments.items():
            occ = a.track.occluded
            occluded = "-" if math.isnan(occ) else f"{occ * 100:.0f}%"
            err = "" if math.isnan(a.last_error_rad) else f", error {math.degrees(a.last_error_rad):.1f}°"
            lines.append(f"  {a.track.body}: occluded {occluded}{err}; {a.describe()}")
        return "\n".join(lines)

    def tare(self) -> str:
        """The ``a`` key: every sensor's IMU world turned onto the mocap's now."""
        return "; ".join(f"{s}: {a.tare()}" for s, a in self.alignments.items())

    def mark_fields(self) -> dict:
        """What a mark adds: the IMU side's host time and the newest mocap frame's number and times."""
        f = self.stream.latest
        out = {"host_time_ns": time.monotonic_ns(), "reference": self.source.url}
        if f is not None:
            out.update(reference_frame=int(f.frame_number), reference_mocap_time_s=float(f.mocap_time_s),
                       reference_host_time_ns=int(f.host_time_ns))
        return out

    def summary(self) -> list[str]:
        lines = [self.source.status.summary()]
        for sensor, a in self.alignments.items():
            q = a.q_cluster_sensor
            mount = "no mount" if q is None else "q_cluster_sensor [" + " ".join(f"{x:+.4f}" for x in q) + "]"
            lines.append(f"{sensor} against {a.track.body}: {a.describe()}; {mount}")
        return lines

