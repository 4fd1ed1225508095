"""The live session (``imurig live``): serial sources through the rig stream into the ribbon view (a window, or
offscreen for a still), recorded while shown (the raw reads by the sources, the standard channels by a
:class:`~imurig.rig.channels.writer.StreamRecorder`) and optionally served to a Foxglove client; the recording keys
(``m``, ``r``) and the HUD's recording line."""
from __future__ import annotations

import sys
import time

from imurig.cli.signals import StopSignals
from imurig.errors import InputError

FRAME_S = 1.0 / 60.0


def run_live(args, stops: StopSignals, *, out, size: tuple[int, int], ports: dict[str, str], rig, baud: int | None,
             protocol: str, params) -> int:
    """Run ``imurig live`` once its options are checked (``args``; ``out`` the recording or None, ``size`` the
    view's pixels, ``ports`` {sensor id: port}, ``rig`` the rig file's rig or None, ``baud`` None to detect it,
    ``params`` the stream's settings): open and detect the ports, record, show until closed, ``--duration`` or a
    signal, say every source's summary; returns the exit status."""
    from imurig.cli.sessions.sources import close_sources, detect_sources, record_detections
    from imurig.drivers.read_loop import ReadLoop
    from imurig.drivers.recording import RecordingWriter
    from imurig.drivers.serial_source import SerialSource
    from imurig.viz.run import FramePacer

    pacer = FramePacer()
    read_loop = ReadLoop()       # one reader thread for every port: one wake-up per read interval, not one per port
    # no JSON copy of each sample: the raw reads hold them (replay, convert, check decode those) and the standard
    # channels carry them with their orientations (issue 29)
    sources = {sensor: SerialSource(port, baud, protocol, sensor_id=sensor, tap=pacer.notify, read_loop=read_loop,
                                    record_samples=False)
               for sensor, port in ports.items()}
    detect_sources(sources, read_loop, "live")
    settings = {sensor: (src.port, src.baud, src.protocol) for sensor, src in sources.items()}

    try:
        server = _start_server(args.serve) if args.serve is not None else None
    except BaseException:
        close_sources(sources, read_loop)
        raise
    stops.defer()                    # from here a signal only stops the loops, which then close the file
    writer = None
    if out is not None:
        from imurig.drivers.recording import recording_metadata, rig_metadata

        metadata = recording_metadata(list(settings.values()), sensors=",".join(settings),
                                      host_info=not args.no_host_info, **rig_metadata(args.rig))
        try:
            writer = RecordingWriter(out, metadata=metadata)
        except InputError:
            if server is not None:
                server.close()
            close_sources(sources, read_loop)
            raise
        record_detections(writer, sources)
    from imurig.cli.sessions.view_options import view_options
    from imurig.rig.model import default_rig, pointers_rig
    from imurig.viz.run import bind_live_keys, run_window
    from imurig.viz.scene import new_plotter
    from imurig.cli.sessions.streams import say_heading
    from imurig.viz.view import RibbonView

    offscreen = bool(args.screenshot)
    title = "imurig live" + (f" {rig.name}" if rig is not None and rig.name else "")   # the HUD names the ports
    options = view_options(args, offscreen=False, title=title)
    if rig is None:
        rig = default_rig(next(iter(sources))) if len(sources) == 1 else pointers_rig(list(sources))
    elif len(rig.sensors) == 1:
        sources = {rig.sensors[0]: next(iter(sources.values()))}
    reference = _reference(args, rig)
    stream, frames, recorder = live_stream(rig, sources, params, writer, server,
                                           setups=reference.setups() if reference is not None else None)
    if reference is not None:
        reference.bind(stream, sources)
        frames = reference.frames(frames)
    say_heading(stream, lambda text: print(f"imurig live: {text}", file=sys.stderr))
    if server is not None:
        _announce(server)
    stopped_by = "closed"
    plotter = None
    started = []
    finished = False
    try:
        plotter = new_plotter(offscreen, size, options.title, multi_samples=args.msaa)
        view = RibbonView(plotter, rig, options, frames=frames)
        for src in sources.values():
            src.start()
            started.append(src)
        said = _RecordingErrors(started, stream)
        keys = RecordingKeys(writer, started, out, file_sink(recorder))
        view.status_line = keys.status
        if reference is not None:
            keys.reference = reference
            sink = file_sink(recorder) or writer      # the r key pauses the reference's channels too
            reference.start(sink, writer.clock_offset_ns if writer is not None else 0)
            view.status_line = lambda: "\n".join(t for t in (keys.status(), reference.hud()) if t)
        if offscreen:
            _run_offscreen(view, args.duration, stops, said)
            if not stops.stopped:
                view.aim_camera()
                view.save_screenshot(args.screenshot)
                stopped_by = "duration"
        else:
            bind_live_keys(view, stream, keys if writer is not None else None)
            if reference is not None:
                from imurig.viz.keys import bind
                from imurig.viz.run import guarded

                bind(view.plotter, {"a": guarded(view, reference.tare)}, view.say)
            run_window(view, seconds=args.duration, pacer=pacer, on_frame=said, stop=stops)
            if view.quit_requested:
                stopped_by = "q"
        finished = True
    finally:
        for src in started:
            src.stop()
        read_loop.close()
        if reference is not None:
            reference.stop()
        if recorder is not None and finished:   # what came since the last frame, and what waits for an orientation
            recorder.step()
            recorder.close()
        if writer is not None:
            writer.close()
        if server is not None:
            server.close()
        if plotter is not None:
            plotter.close()
    stops.defer(False)
    if stops.stopped:
        stopped_by = stops.name
    for src in started:
        print(f"imurig live: {src.status.summary()}", file=sys.stderr)
    for line in reference.summary() if reference is not None else []:
        print(f"imurig live: {line}", file=sys.stderr)
    for st in stream.statuses():
        print(f"imurig live: {st.sensor_id}: {st.samples} samples posed by {st.estimator}, bias {st.bias}, "
              f"{st.calibration}", file=sys.stderr)
        if st.invalid:
            print(f"imurig live: warning: {st.sensor_id}: {stream.sensors[st.sensor_id].invalid_summary()}",
                  file=sys.stderr)
    for sensor, changes in stream.bias_changes().items():
        for change in changes:
            print(f"imurig live: {sensor}: {change.summary()}", file=sys.stderr)
    if args.screenshot:
        print(f"imurig live: wrote {args.screenshot}" if stopped_by == "duration" else
              f"imurig live: no screenshot ({stopped_by} came first)", file=sys.stderr)
    if out is not None:
        failed = writer.error_text or next((s.status.recording_error for s in started
                                            if s.status.recording_error), "")
        print(f"imurig live: {out}: " + (f"recording stopped early ({failed})" if failed else
                                          f"recording closed ({stopped_by})"), file=sys.stderr)
    return stops.exit_status or 0


def live_stream(rig, sources: dict, params, writer=None, server=None, setups=None):
    """What ``imurig live`` poses the sources with: ``(stream, frames, recorder)``. With a recording ``writer``
    or a ``server``, a :class:`~imurig.rig.channels.writer.StreamRecorder` whose every frame also writes the standard
    channels of what it posed (``frames`` is its ``step``; ``recorder`` it, to close at the end); with neither,
    a plain :class:`~imurig.rig.stream.RigStream` (``recorder`` None). The capacity bench builds its stream here
    too, so that it measures what live runs."""
    from imurig.rig.stream import RigStream

    sinks = [sink for sink in (writer, server) if sink is not None]
    if not sinks:
        stream = RigStream(rig, sources, params, setups)
        return stream, stream.step, None
    from imurig.rig.channels.writer import PausableSink, RigChannels, StreamRecorder

    offset_ns = writer.clock_offset_ns if writer is not None else time.time_ns() - time.monotonic_ns()
    if writer is not None:     # the r key pauses the file's standard channels with its reads (RecordingKeys)
        sinks[0] = PausableSink(writer, lambda: writer.log_time_ns(time.monotonic()))
    channels = RigChannels(rig, sinks)
    recorder = StreamRecorder(rig, sources, params, channels, offset_ns, setups=setups)
    if server is not None:           # every channel made before a client can know the address (serve.declare)
        server.declare(channels.topics())
    return recorder.stream, recorder.step, recorder


def _reference(args, rig):
    """The session's optical reference (``--reference``; None without), its names checked against the rig."""
    url = getattr(args, "reference", None)
    if not url:
        return None
    from imurig.cli.sessions.live_reference import LiveReferenceSession
    from imurig.cli.sessions.view_options import ERROR_COLOURS

    return LiveReferenceSession(url, rig, kind=ERROR_COLOURS.get(args.colour or "error", "total"),
                                check_folder=getattr(args, "from_check", None))


def _start_server(address: str):
    """The live web view's server (``--serve``), started before anything else so that a busy port is said first."""
    from imurig.cli.serve import FoxgloveServer, parse_address

    host, port = parse_address(address)
    return FoxgloveServer(host, port)


def _announce(server) -> None:
    """Say where the server is, once its channels exist."""
    from imurig.cli.serve import is_loopback

    reach = "" if is_loopback(server.host) else " (anyone who can reach this machine on that port can watch)"
    print(f"imurig live: serving the standard channels at {server.url}{reach}: in Foxglove, Open connection -> "
          f"Foxglove WebSocket -> {server.url}", file=sys.stderr, flush=True)


def _run_offscreen(view, duration_s: float, stop=None, on_frame=None) -> None:
    """Drain and update at 60 frames/s for ``duration_s`` or until ``stop()`` (no rendering until the picture)."""
    t_end = time.monotonic() + duration_s
    next_frame = time.monotonic()
    while time.monotonic() < t_end and not (stop is not None and stop()):
        view.step()
        if on_frame is not None:
            on_frame(view)
        next_frame += FRAME_S
        pause = next_frame - time.monotonic()
        if pause > 0:
            time.sleep(pause)
    view.step()


def file_sink(recorder):
    """The recording's :class:`~imurig.rig.channels.writer.PausableSink` among a live stream's sinks (None without)."""
    from imurig.rig.channels.writer import PausableSink

    sinks = recorder.channels.sinks if recorder is not None else []
    return next((s for s in sinks if isinstance(s, PausableSink)), None)


class RecordingKeys:
    """What the recording keys of a live window do (``m``, ``r``; ``imurig.viz.keys``), and the HUD's recording line.

    ``m`` writes a ``mark`` event numbered 1, 2, … through the writer (also while recording is paused: events are
    always written); ``r`` pauses or resumes everything written to the file: the reads and samples at every source
    (``SerialSource.pause_recording``) and the standard channels (``channels``, the recording's
    :class:`~imurig.rig.channels.writer.PausableSink`: /imu, /mag and /tf stamped inside the pause are dropped), with
    ``record_paused`` / ``record_resumed`` events saying where. The live web view (``--serve``) goes on. Each says
    so on stderr as well as in the window.
    """

    def __init__(self, writer, sources, path, channels=None) -> None:
        self.writer = writer
        self.sources = sources
        self.path = path
        self.channels = channels
        self.marks = 0
        self.reference = None             # a LiveReferenceSession: a mark also names the newest mocap frame
        self.paused = False
        self.t0 = time.monotonic()

    def mark(self) -> str:
        if self.writer is None:
            return "not recording (--no-record): no mark"
        if self.writer.error is not None:
            return "the recording has stopped: no mark"
        self.marks += 1
        elapsed = time.monotonic() - self.t0
        self.writer.write_event("mark", number=self.marks, text=f"mark {self.marks}",
                                elapsed_s=round(elapsed, 3),
                                **(self.reference.mark_fields() if self.reference is not None else {}))
        print(f"imurig live: mark {self.marks} at {elapsed:.1f} s", file=sys.stderr)
        return f"mark {self.marks} written"

    def toggle_pause(self) -> str:
        if self.writer is None:
            return "not recording (--no-record)"
        if self.paused:
            done = [s.resume_recording() for s in self.sources]
            if self.channels is not None:     # last, so that the channels' hole ends at the sources' event
                self.channels.resume()
            self.paused = False
            text = "recording resumed"
        else:
            if self.channels is not None:     # first, so that the channels' hole starts at the sources' event
                self.channels.pause()
            done = [s.pause_recording() for s in self.sources]
            self.paused = True
            text = "recording paused (r resumes)"
        if not any(done):
            return "the recording has stopped: nothing to pause"
        print(f"imurig live: {text} at {time.monotonic() - self.t0:.1f} s", file=sys.stderr)
        return text

    def status(self) -> str:
        if self.writer is None:
            return "not recording"
        if self.writer.error is not None:
            return "recording STOPPED"
        marks = f", {self.marks} mark{'s' if self.marks != 1 else ''}" if self.marks else ""
        return f"{'REC PAUSED' if self.paused else 'REC'} {self.path.name}{marks}"


class _RecordingErrors:
    """Called once a frame: prints each source's ``recording stopped: <file>: <reason>`` once (sources sharing the
    failed writer say the same line) while the view goes on, and each note the stream's heading stage adds once the
    sensors have started (a joint whose sensor has no accelerometer)."""

    def __init__(self, sources, stream=None) -> None:
        self.sources = sources
        self.said: set[str] = set()
        self.stream = stream
        self.notes_said = len(stream.heading.notes) if stream is not None else 0   # the first ones: said already

    def __call__(self, view=None) -> None:
        notes = self.stream.heading.notes if self.stream is not None else []
        for note in notes[self.notes_said:]:
            print(f"imurig live: {note}", file=sys.stderr)
        self.notes_said = len(notes)
        for src in self.sources:
            text = src.status.recording_error
            if text and text not in self.said:
                self.said.add(text)
                print(f"imurig live: {text}; the view goes on", file=sys.stderr)
