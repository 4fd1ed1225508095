"""Ctrl-C (SIGINT) and SIGTERM for the commands that hold a recording open (``record``, ``live``).

Python turns SIGINT into ``KeyboardInterrupt`` only when the process did not inherit SIGINT as ignored, and a
background job of a non-interactive shell (``imurig record ... &`` in a script, many schedulers) inherits it
ignored: Ctrl-C and ``kill -INT`` then did nothing at all. SIGTERM has no Python handler. :class:`StopSignals`
installs its own handler for both, whatever the process inherited.

Before the recording exists a signal raises :class:`Interrupted` (a ``KeyboardInterrupt``: nothing to lose yet).
Once :meth:`StopSignals.defer` is called, a signal only sets a flag that the command's loops check at least every
50 ms, so it can never land at a random bytecode inside ``writer.close()``; the command stops its sources, writes
the footer and returns :attr:`StopSignals.exit_status`: 130 after SIGINT, 143 after SIGTERM (128 + the signal
number, what a shell reports for a process ended by that signal). :meth:`StopSignals.end` then ends the process at
once, without Python's teardown of what the command leaves behind.
"""
from __future__ import annotations

import os
import signal
import sys
import threading

#: the signals a command stops on, and its exit status after each (128 + signal number, as shells report it)
EXIT_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}


class Interrupted(KeyboardInterrupt):
    """A stop signal before the command deferred signals; ``exit_code`` is the status to exit with."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.exit_code = EXIT_STATUS.get(signum, 128 + signum)


class StopSignals:
    """Context manager: handle SIGINT and SIGTERM while a command runs, then put the previous handlers back.

    Call the object (or read :attr:`stopped`) to know whether a signal came: it is the ``stop`` callable of
    ``imurig.viz.run.run_window``. Only the main thread can install handlers; elsewhere (a command run from a
    thread) nothing is installed and :attr:`stopped` stays False.

    Example::

        with StopSignals() as stops:
            ...                      # set-up: Ctrl-C raises KeyboardInterrupt
            stops.defer()            # the file is about to exist: from now on Ctrl-C only sets the flag
            writer = RecordingWriter(path)
            try:
                while not stops.stopped:
                    time.sleep(0.05)
            finally:
                writer.close()
        return stops.end(0)
    """

    def __init__(self) -> None:
        self.signum: int | None = None          # the first stop signal received
        self._deferred = False
        self._previous: dict[int, object] = {}

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            for signum in EXIT_STATUS:
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for signum, previous in self._previous.items():
            signal.signal(signum, previous if previous is not None else signal.SIG_DFL)
        self._previous.clear()

    def _handle(self, signum: int, frame) -> None:
        if self.signum is None:
            self.signum = signum
        if not self._deferred:
            raise Interrupted(signum)

    def defer(self, deferred: bool = True) -> None:
        """From now on a signal only sets :attr:`stopped` (``deferred=False``: it raises again, e.g. once the
        file is closed)."""
        self._deferred = deferred

    @property
    def stopped(self) -> bool:
        """True once SIGINT or SIGTERM has come."""
        return self.signum is not None

    def __call__(self) -> bool:
        return self.stopped

    @property
    def name(self) -> str:
        """``"SIGINT"`` or ``"SIGTERM"`` (empty before a signal)."""
        return signal.Signals(self.signum).name if self.signum is not None else ""

    @property
    def exit_status(self) -> int | None:
        """130 after SIGINT, 143 after SIGTERM, None when no signal came."""
        return EXIT_STATUS[self.signum] if self.signum is not None else None

    def end(self, status: int) -> int:
        """Return ``status`` when no signal came; after one, flush stdout and stderr and end the process now with
        :attr:`exit_status`.

        Call it once the command has closed every file it wrote. What is left is Python's teardown of the
        command's objects: for ``live`` the VTK scene, 0.3 s on an idle machine and over 1 s on a loaded one,
        while a signal (a scheduler, a script, Ctrl-C) asks for the end now.
        """
        if self.signum is None:
            return status
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):       # a closed or broken pipe: nothing more can be said
                pass
        os._exit(EXIT_STATUS[self.signum])
