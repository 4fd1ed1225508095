"""Headless Chromium driven over its DevTools protocol (CDP) with the websockets package: open a page, collect
what its console and the browser log say, read the page with JavaScript, take a screenshot. A few dozen lines
instead of a browser-automation library: only Debian's ``chromium`` is needed."""
from __future__ import annotations

import base64
import contextlib
import json
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

from websockets.sync.client import connect

#: as root on a machine without a network: no sandbox (root), no GPU, nothing fetched in the background (each
#: connection Chromium tries on its own is refused here, and logged)
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--hide-scrollbars",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-default-apps", "--disable-extensions", "--mute-audio"]


def chromium_path() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


class Chromium:
    """One headless Chromium with its own empty profile; ``open(url)`` gives a :class:`Page`. Use as a context
    manager (the browser and its profile are gone after)."""

    def __init__(self, timeout_s: float = 60.0) -> None:
        self.timeout_s = timeout_s
        self._ws = None
        self._stack = contextlib.ExitStack()
        self._profile = tempfile.TemporaryDirectory(prefix="imurig-chromium-")
        self._proc = subprocess.Popen([chromium_path(), *FLAGS, f"--user-data-dir={self._profile.name}",
                                       "--remote-debugging-port=0", "about:blank"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        said = []
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:          # it prints its DevTools address on stderr when it listens
            line = self._proc.stderr.readline()
            if not line and self._proc.poll() is not None:
                break
            said.append(line)
            found = re.search(r"DevTools listening on (ws://\S+)", line)
            if found:
                self._ws = self._stack.enter_context(connect(found.group(1), max_size=None,
                                                             open_timeout=timeout_s))
                self._next_id = 0
                return
        self.close()
        raise RuntimeError("chromium did not start:\n" + "".join(said))

    def call(self, method: str, session: str | None = None, events: list | None = None, **params) -> dict:
        """Send one command (to ``session``'s page, else the browser) and wait for its answer; the events that
        come meanwhile go to ``events``. Raises RuntimeError on an error answer."""
        self._next_id += 1
        msg = {"id": self._next_id, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        self._ws.send(json.dumps(msg))
        while True:
            reply = json.loads(self._ws.recv(self.timeout_s))
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]
            if events is not None and "method" in reply:
                events.append(reply)

    def wait_for(self, method: str, session: str, events: list) -> None:
        """Read events (into ``events``) until ``method`` comes from ``session``."""
        if any(e["method"] == method and e.get("sessionId") == session for e in events):
            return
        while True:
            event = json.loads(self._ws.recv(self.timeout_s))
            if "method" in event:
                events.append(event)
                if event["method"] == method and event.get("sessionId") == session:
                    return

    def open(self, url: str, width: int = 1280, height: int = 900) -> Page:
        """A new tab that has loaded ``url`` (its load event fired), with its console and log recorded."""
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        page = Page(self, session)
        for domain in ("Page", "Runtime", "Log"):
            self.call(f"{domain}.enable", session, page.events)
        self.call("Emulation.setDeviceMetricsOverride", session, page.events, width=width, height=height,
                  deviceScaleFactor=1, mobile=False)
        self.call("Page.navigate", session, page.events, url=url)
        self.wait_for("Page.loadEventFired", session, page.events)
        return page

    def close(self) -> None:
        if self._ws is not None:
            try:
                self.call("Browser.close")
            except Exception:  # noqa: BLE001 - the browser closes the socket as it goes
                pass
            self._ws = None
        self._stack.close()
        try:
            self._proc.wait(10)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(10)
        self._profile.cleanup()

    def __enter__(self) -> Chromium:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Page:
    """A loaded tab: :meth:`evaluate` JavaScript, :meth:`problems` (console errors, uncaught exceptions, the
    browser's error log: a failed load, a refused resource), :meth:`screenshot`."""

    def __init__(self, browser: Chromium, session: str) -> None:
        self.browser = browser
        self.session = session
        self.events: list[dict] = []

    def evaluate(self, expression: str):
        """The value of a JavaScript expression (awaited if it is a promise), as JSON gives it."""
        result = self.browser.call("Runtime.evaluate", self.session, self.events, expression=expression,
                                   returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def problems(self) -> list[str]:
        """Everything the page and the browser reported as an error or a warning, one line each."""
        out = []
        for e in self.events:
            if e.get("sessionId") != self.session:
                continue
            p = e.get("params", {})
            if e["method"] == "Runtime.consoleAPICalled" and p["type"] in ("error", "warning", "assert"):
                out.append(f"console.{p['type']}: " + " ".join(str(a.get("value", a.get("description")))
                                                             for a in p["args"]))
            elif e["method"] == "Runtime.exceptionThrown":
                out.append("uncaught: " + p["exceptionDetails"].get("text", "") + " "
                           + str(p["exceptionDetails"].get("exception", {}).get("description", "")))
            elif e["method"] == "Log.entryAdded" and p["entry"]["level"] in ("error", "warning"):
                entry = p["entry"]
                out.append(f"log {entry['level']} ({entry['source']}): {entry['text']} {entry.get('url', '')}")
        return out

    def screenshot(self, path: Path) -> tuple[int, int]:
        """A PNG of the whole page (not only the window), written to ``path``; its (width, height) in px."""
        metrics = self.browser.call("Page.getLayoutMetrics", self.session, self.events)
        size = metrics["cssContentSize"]
        w, h = int(size["width"]), int(size["height"])
        shot = self.browser.call("Page.captureScreenshot", self.session, self.events, format="png",
                                 captureBeyondViewport=True,
                                 clip={"x": 0, "y": 0, "width": w, "height": h, "scale": 1})
        Path(path).write_bytes(base64.b64decode(shot["data"]))
        return w, h
