"""A headless Chromium on a page, driven over the DevTools protocol: screenshots for the tests and
the browser client that ``meshmimic view --record`` renders through.

WebGL without a GPU runs on a software rasteriser: Mesa's llvmpipe through ANGLE's EGL backend
(``--use-gl=angle --use-angle=gl-egl``) where Mesa's EGL is installed, else Chromium's own
SwiftShader (``--use-angle=swiftshader``). llvmpipe draws the viewer's first frame with less than
half of SwiftShader's CPU time (docs/benchmarks.md, "Viewer"). ``MESHMIMIC_VIEW_GL=swiftshader``
(or ``llvmpipe``) picks one. The protocol is spoken with ``websockets`` (its sync client): one
request at a time, which is all a screenshot needs.
"""

from __future__ import annotations

import base64
import ctypes.util
import io
import itertools
import json
import os
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np

from meshmimic_envs.errors import MeshMimicError


class BrowserUnavailable(MeshMimicError):
    """No Chromium to run, or it did not start."""


CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--ignore-gpu-blocklist",
    "--no-first-run",
    "--no-default-browser-check",
    "--hide-scrollbars",
    "--mute-audio",
    "--disable-dev-shm-usage",
    "--disable-background-timer-throttling",
    "--disable-renderer-backgrounding",
    "--disable-backgrounding-occluded-windows",
)
"""Flags for a headless Chromium with timers that are not throttled (the WebGL backend's flags
are :data:`GL_FLAGS`)."""

GL_FLAGS: dict[str, tuple[str, ...]] = {
    "llvmpipe": ("--use-gl=angle", "--use-angle=gl-egl"),
    "swiftshader": ("--use-angle=swiftshader", "--enable-unsafe-swiftshader"),
}
"""WebGL without a GPU: Mesa's llvmpipe (ANGLE on Mesa's EGL) or Chromium's SwiftShader."""


def software_gl() -> str:
    """``"llvmpipe"`` where Mesa's EGL is installed, else ``"swiftshader"``; the environment
    variable ``MESHMIMIC_VIEW_GL`` overrides (one of :data:`GL_FLAGS`)."""
    choice = os.environ.get("MESHMIMIC_VIEW_GL", "")
    if choice:
        if choice not in GL_FLAGS:
            raise BrowserUnavailable(
                f"MESHMIMIC_VIEW_GL={choice!r} is not valid; valid choices: {', '.join(GL_FLAGS)}"
            )
        return choice
    return "llvmpipe" if ctypes.util.find_library("EGL_mesa") else "swiftshader"


def find_chromium() -> str:
    """The path of a Chromium executable, or raise with the install command."""
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    raise BrowserUnavailable(
        "no Chromium found (looked for " + ", ".join(CHROMIUM_NAMES) + "); install it with "
        "`apt-get install -y chromium` (Debian)"
    )


class HeadlessBrowser:
    """``HeadlessBrowser(url)`` opens ``url`` in a fresh headless Chromium profile; use it as a
    context manager or call :meth:`close`. ``url="about:blank"`` starts a browser that
    :meth:`navigate` sends somewhere later (a browser that is already open when a page is
    served). ``gl`` is the WebGL backend (:data:`GL_FLAGS`; default :func:`software_gl`)."""

    def __init__(
        self,
        url: str,
        *,
        width: int = 1024,
        height: int = 768,
        timeout: float = 60.0,
        gl: str | None = None,
    ):
        from websockets.sync.client import connect

        self.gl = gl or software_gl()
        if self.gl not in GL_FLAGS:
            raise BrowserUnavailable(
                f"gl={self.gl!r} is not valid; valid choices: {', '.join(GL_FLAGS)}"
            )
        self._profile = Path(tempfile.mkdtemp(prefix="meshmimic-chromium-"))
        self._log = open(self._profile / "chromium.log", "wb")  # noqa: SIM115 (closed in close())
        self.proc = subprocess.Popen(
            [
                find_chromium(),
                *CHROMIUM_FLAGS,
                *GL_FLAGS[self.gl],
                f"--window-size={width},{height}",
                "--remote-debugging-port=0",
                f"--user-data-dir={self._profile}",
                url,
            ],
            stdout=subprocess.DEVNULL,
            stderr=self._log,
        )
        self._ids = itertools.count(1)
        try:
            port = self._devtools_port(timeout)
            page = self._page_target(port, timeout)
            self._ws = connect(page, max_size=None, open_timeout=timeout)
        except Exception:
            self.close()
            raise

    def _devtools_port(self, timeout: float) -> int:
        marker = self._profile / "DevToolsActivePort"
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise BrowserUnavailable(
                    f"chromium exited with {self.proc.returncode}; log: {self._profile}"
                )
            if marker.is_file() and marker.read_text().strip():
                return int(marker.read_text().split()[0])
            time.sleep(0.05)
        raise BrowserUnavailable(f"chromium did not open its DevTools port in {timeout:.0f} s")

    @staticmethod
    def _page_target(port: int, timeout: float) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
            if pages:
                return pages[0]["webSocketDebuggerUrl"]
            time.sleep(0.05)
        raise BrowserUnavailable("chromium shows no page")

    def navigate(self, url: str) -> None:
        """Open ``url`` in the page."""
        self.call("Page.navigate", url=url)

    def call(self, method: str, **params) -> dict:
        """One DevTools command; its ``result``."""
        msg_id = next(self._ids)
        self._ws.send(json.dumps({"id": msg_id, "method": method, "params": params}))
        while True:
            reply = json.loads(self._ws.recv())
            if reply.get("id") == msg_id:
                if "error" in reply:
                    raise BrowserUnavailable(f"{method}: {reply['error']}")
                return reply.get("result", {})

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page."""
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return result.get("result", {}).get("value")

    def screenshot(self, path: str | Path | None = None) -> np.ndarray:
        """The page as it is on screen, ``(H, W, 3)`` uint8 (also written to ``path`` as PNG)."""
        from PIL import Image

        for attempt in range(50):
            try:
                png = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
                break
            except BrowserUnavailable as exc:  # between two documents while a page navigates
                if "active page" not in str(exc) or attempt == 49:
                    raise
                time.sleep(0.1)
        if path is not None:
            Path(path).write_bytes(png)
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))

    def close(self) -> None:
        ws = getattr(self, "_ws", None)
        if ws is not None:
            ws.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> HeadlessBrowser:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
