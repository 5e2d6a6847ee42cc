"""Headless Chromium driven through the DevTools protocol: load a snapshot, screenshot it.

Used by :mod:`lumptrack.viz.video` (a snapshot rendered frame by frame) and by the
tests (the page loads without script errors, the robot is drawn, the animation plays).
The protocol is spoken over a websocket with tornado's client (tornado comes with
meshcat), so nothing else is needed.

Chromium runs in its own process group with a fresh profile folder, and is killed with
the whole group when the :class:`HeadlessChromium` context closes (Debian's crashpad
handlers put themselves in groups of their own; they end by themselves with Chromium).
"""

from __future__ import annotations

import asyncio
import base64
import itertools
import json
import os
import re
import select
import shutil
import subprocess
import tempfile
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

from lumptrack.errors import VisualizationError
from lumptrack.viz._processes import kill_process_group

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--enable-unsafe-swiftshader",  # WebGL on the CPU: there is no GPU in CI
    "--hide-scrollbars",
    "--mute-audio",
)


def find_chromium() -> str | None:
    """Path of a Chromium/Chrome executable, or ``None`` (env ``LUMPTRACK_CHROMIUM`` first)."""
    candidates = [os.environ.get("LUMPTRACK_CHROMIUM", "")]
    candidates += [shutil.which(n) or "" for n in ("chromium", "chromium-browser", "chrome")]
    candidates += ["/usr/bin/chromium", "/usr/bin/google-chrome"]
    return next((c for c in candidates if c and os.access(c, os.X_OK)), None)


@dataclass
class PageReport:
    """What a page did while it loaded.

    Attributes:
        errors: Uncaught exceptions and console/log messages of level error, as text.
        console: Every console message, as ``"level: text"``.
    """

    errors: list[str] = field(default_factory=list)
    console: list[str] = field(default_factory=list)


class HeadlessChromium:
    """One headless Chromium with one page, driven by the DevTools protocol.

    Example::

        with HeadlessChromium(width=800, height=600) as browser:
            report = browser.load("snapshot.html")
            png = browser.screenshot()
    """

    def __init__(self, *, width: int = 800, height: int = 600, timeout: float = 60.0):
        """Prepare a browser (started by ``with``).

        Args:
            width: Viewport width [px].
            height: Viewport height [px].
            timeout: Longest wait for Chromium to start and for any protocol answer [s].
        """
        self.executable = find_chromium()
        if self.executable is None:
            raise VisualizationError(
                "no Chromium found: install it (Debian: 'apt-get install chromium') or set "
                "LUMPTRACK_CHROMIUM to its path"
            )
        self._size = (int(width), int(height))
        self._timeout = float(timeout)
        self._proc: subprocess.Popen | None = None
        self._profile: tempfile.TemporaryDirectory | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._ws = None
        self._ids = itertools.count(1)
        self._events: list[dict] = []

    # -- lifetime --------------------------------------------------------------------------

    def __enter__(self) -> HeadlessChromium:
        self._profile = tempfile.TemporaryDirectory(prefix="lumptrack-chromium-")
        width, height = self._size
        self._proc = subprocess.Popen(
            [
                self.executable,
                *CHROMIUM_FLAGS,
                f"--user-data-dir={self._profile.name}",
                f"--window-size={width},{height}",
                "--remote-debugging-port=0",
                "about:blank",
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            bufsize=0,
            start_new_session=True,
        )
        try:
            port = self._devtools_port()
            ws_url = self._page_websocket(port)
            self._loop = asyncio.new_event_loop()
            self._loop.run_until_complete(self._connect(ws_url))
            for domain in ("Page", "Runtime", "Log"):
                self._call(f"{domain}.enable")
            self._call(
                "Emulation.setDeviceMetricsOverride",
                width=width, height=height, deviceScaleFactor=1, mobile=False,
            )  # fmt: skip
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def close(self) -> None:
        """Kill Chromium's process group and remove its profile folder."""
        if self._ws is not None:
            self._ws.close()
            self._ws = None
        if self._loop is not None:
            self._loop.close()
            self._loop = None
        proc, self._proc = self._proc, None
        if proc is not None:
            kill_process_group(proc)
            if proc.stderr is not None:
                proc.stderr.close()
        if self._profile is not None:
            self._profile.cleanup()
            self._profile = None

    def _devtools_port(self) -> int:
        assert self._proc is not None and self._proc.stderr is not None
        fd = self._proc.stderr.fileno()
        text = b""
        deadline = time.monotonic() + self._timeout
        while time.monotonic() < deadline:
            ready, _, _ = select.select([fd], [], [], max(deadline - time.monotonic(), 0.0))
            if not ready:
                break
            chunk = os.read(fd, 65536)
            if not chunk:
                break
            text += chunk
            match = re.search(rb"DevTools listening on ws://[^:]+:(\d+)/", text)
            if match:
                return int(match.group(1))
        raise VisualizationError(
            f"Chromium did not open its DevTools port within {self._timeout:g} s: "
            f"{text.decode(errors='replace')[-2000:]}"
        )

    def _page_websocket(self, port: int) -> str:
        deadline = time.monotonic() + self._timeout
        while time.monotonic() < deadline:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as r:
                targets = json.loads(r.read())
            pages = [t for t in targets if t.get("type") == "page"]
            if pages:
                return pages[0]["webSocketDebuggerUrl"]
            time.sleep(0.1)
        raise VisualizationError("Chromium opened no page to drive")

    # -- protocol --------------------------------------------------------------------------

    async def _connect(self, ws_url: str) -> None:
        from tornado.websocket import websocket_connect

        self._ws = await asyncio.wait_for(
            websocket_connect(ws_url, max_message_size=1 << 28), self._timeout
        )

    async def _request(self, method: str, params: dict) -> dict:
        ident = next(self._ids)
        await self._ws.write_message(json.dumps({"id": ident, "method": method, "params": params}))
        while True:
            raw = await asyncio.wait_for(self._ws.read_message(), self._timeout)
            if raw is None:
                raise VisualizationError(f"Chromium closed the connection during {method}")
            message = json.loads(raw)
            if message.get("id") == ident:
                if "error" in message:
                    raise VisualizationError(f"DevTools {method} failed: {message['error']}")
                return message.get("result", {})
            if "method" in message:
                self._events.append(message)

    async def _drain(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (remaining := end - time.monotonic()) > 0:
            try:
                raw = await asyncio.wait_for(self._ws.read_message(), remaining)
            except TimeoutError:
                return
            if raw is None:
                return
            message = json.loads(raw)
            if "method" in message:
                self._events.append(message)

    def _call(self, method: str, **params) -> dict:
        if self._loop is None:
            raise VisualizationError("the browser is not started: use 'with HeadlessChromium()'")
        return self._loop.run_until_complete(self._request(method, params))

    # -- pages -----------------------------------------------------------------------------

    def load(self, path: str | os.PathLike[str], *, settle: float = 2.0) -> PageReport:
        """Open a local HTML file and wait for it to load and render.

        Args:
            path: The HTML file.
            settle: Extra wait after the load event, for scripts and WebGL [s].

        Returns:
            The script errors and console messages of the page.
        """
        url = Path(path).resolve().as_uri()
        self._events.clear()
        self._call("Page.navigate", url=url)
        deadline = time.monotonic() + self._timeout
        while not any(e["method"] == "Page.loadEventFired" for e in self._events):
            if time.monotonic() > deadline:
                raise VisualizationError(f"'{path}' did not load within {self._timeout:g} s")
            self._loop.run_until_complete(self._drain(0.2))
        self._loop.run_until_complete(self._drain(settle))
        return self.report()

    def report(self) -> PageReport:
        """Script errors and console messages of the page since it was loaded."""
        report = PageReport()
        for event in self._events:
            params = event.get("params", {})
            if event["method"] == "Runtime.exceptionThrown":
                details = params.get("exceptionDetails", {})
                text = details.get("exception", {}).get("description") or details.get("text")
                report.errors.append(f"uncaught: {text}")
            elif event["method"] == "Runtime.consoleAPICalled":
                text = " ".join(
                    str(a.get("value", a.get("description", ""))) for a in params.get("args", [])
                )
                report.console.append(f"{params.get('type')}: {text}")
                if params.get("type") in ("error", "assert"):
                    report.errors.append(f"console.error: {text}")
            elif event["method"] == "Log.entryAdded":
                entry = params.get("entry", {})
                report.console.append(f"{entry.get('level')}: {entry.get('text')}")
                if entry.get("level") == "error":
                    report.errors.append(f"log: {entry.get('text')} ({entry.get('url', '')})")
        return report

    def evaluate(self, expression: str):
        """Evaluate JavaScript in the page and return its (JSON) value.

        Raises:
            VisualizationError: The expression threw.
        """
        result = self._call("Runtime.evaluate", expression=expression, returnByValue=True)
        if "exceptionDetails" in result:
            details = result["exceptionDetails"]
            text = details.get("exception", {}).get("description") or details.get("text")
            raise VisualizationError(f"JavaScript failed: {text}")
        return result.get("result", {}).get("value")

    def wait_for(self, expression: str, *, timeout: float | None = None) -> None:
        """Poll a JavaScript expression until it is truthy.

        Raises:
            VisualizationError: Still falsy after ``timeout`` [s] (default: the browser's).
        """
        deadline = time.monotonic() + (self._timeout if timeout is None else timeout)
        while not self.evaluate(f"Boolean({expression})"):
            if time.monotonic() > deadline:
                raise VisualizationError(f"'{expression}' is still false after waiting")
            self._loop.run_until_complete(self._drain(0.1))

    def screenshot(self) -> bytes:
        """A PNG of the viewport."""
        return base64.b64decode(self._call("Page.captureScreenshot", format="png")["data"])

    def show_snapshot_time(self, t: float) -> None:
        """Pause a meshcat snapshot's animation at time ``t`` [s] and render that frame."""
        self.wait_for("window.viewer && viewer.animator.actions.length > 0")
        self.evaluate(
            f"viewer.animator.pause(); viewer.animator.seek({float(t)!r}); viewer.render(); true"
        )
