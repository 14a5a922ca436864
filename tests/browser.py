"""Screenshots of a localhost web page (e.g. Drake's Meshcat) in headless Chromium.

Why CDP: Chromium's one-shot ``--screenshot`` mode captures as soon as the page "loads"
(or after a *virtual* time budget), but Meshcat opens a websocket after load and then
receives and parses large meshes asynchronously, so that capture is usually a blank page.
Driving the browser over the Chrome DevTools Protocol lets us navigate, wait for the load
event, then wait real wall-clock seconds for the WebGL scene, and only then capture.

Why these flags:

* ``--headless=new`` - the full browser in headless mode (the old one renders differently).
* ``--use-angle=swiftshader --enable-unsafe-swiftshader`` - render WebGL in software
  (SwiftShader), since there is usually no GPU; without ``--enable-unsafe-swiftshader``
  recent Chromium refuses WebGL on SwiftShader and Meshcat shows nothing.
* ``--no-sandbox --disable-gpu-sandbox`` - run as root / in containers.
* ``--disable-background-networking --disable-component-update --disable-sync
  --disable-quic --no-first-run`` - no calls home; the machine's network is closed and
  those requests would only stall or log errors.
* ``--remote-debugging-port=0`` - pick a free port; Chromium prints the DevTools websocket
  URL ("DevTools listening on ws://...") on stderr, which is where we read it.
* ``--user-data-dir=<fresh tempdir>`` - no shared profile, no lock files, removed afterwards.
"""

from __future__ import annotations

import collections
import contextlib
import json
import os
import pathlib
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from base64 import b64decode
from collections.abc import Iterator

import numpy as np

_CANDIDATES = ("chromium", "chromium-browser", "google-chrome")


def find_chromium() -> str | None:
    """Path of a Chromium/Chrome executable on PATH (or /usr/bin/chromium), else None."""
    for name in _CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return "/usr/bin/chromium" if pathlib.Path("/usr/bin/chromium").exists() else None


class _Chromium:
    """A headless Chromium process, its stderr tail, and one CDP session on its page."""

    def __init__(self, exe: str, width: int, height: int, timeout_s: float):
        self.deadline = time.monotonic() + timeout_s
        self.tmp = tempfile.mkdtemp(prefix="teleop-chromium-")
        self.stderr: collections.deque[str] = collections.deque(maxlen=30)
        self.ws_url: str | None = None
        self._got_url = threading.Event()
        self.ws = None
        self.session: str | None = None
        self._next_id = 0
        args = [
            exe, "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader", "--disable-gpu-sandbox", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--disable-quic", "--remote-debugging-port=0", f"--user-data-dir={self.tmp}",
            f"--window-size={width},{height}", "about:blank",
        ]  # fmt: skip
        try:
            self.proc = subprocess.Popen(
                args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE, text=True, errors="replace", start_new_session=True,
            )  # fmt: skip
        except OSError as e:
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise RuntimeError(f"headless chromium: cannot start {exe!r}: {e}") from e
        threading.Thread(target=self._read_stderr, daemon=True).start()

    def _read_stderr(self) -> None:
        for line in self.proc.stderr:
            if "dbus" not in line:  # no D-Bus in containers: harmless, noisy
                self.stderr.append(line.rstrip())
            if self.ws_url is None and line.startswith("DevTools listening on "):
                self.ws_url = line.split(" on ", 1)[1].strip()
                self._got_url.set()
        self._got_url.set()  # stderr closed: chromium exited

    def fail(self, problem: str) -> RuntimeError:
        code = self.proc.poll()
        state = "running" if code is None else f"exited with code {code}"
        tail = "\n".join(self.stderr) or "(nothing)"
        return RuntimeError(f"headless chromium: {problem} (chromium {state}); stderr:\n{tail}")

    def remaining(self, what: str) -> float:
        left = self.deadline - time.monotonic()
        if left <= 0:
            raise self.fail(f"timed out {what}")
        return left

    def connect(self) -> None:
        import websocket  # websocket-client

        self._got_url.wait(self.remaining("starting"))
        if self.ws_url is None:
            raise self.fail("no 'DevTools listening on ws://...' line on stderr")
        try:
            self.ws = websocket.create_connection(self.ws_url, timeout=self.remaining("connecting"))
        except (websocket.WebSocketException, OSError) as e:
            raise self.fail(f"cannot connect to {self.ws_url}: {e}") from e
        targets = self.call("Target.getTargets")["targetInfos"]
        pages = [t for t in targets if t["type"] == "page"]
        if not pages:
            raise self.fail(f"no page target among {targets}")
        attached = self.call("Target.attachToTarget", targetId=pages[0]["targetId"], flatten=True)
        self.session = attached["sessionId"]

    def _recv(self, what: str) -> dict:
        import websocket

        while True:
            self.ws.settimeout(min(1.0, self.remaining(what)))
            try:
                return json.loads(self.ws.recv())
            except websocket.WebSocketTimeoutException:
                if self.proc.poll() is not None:
                    raise self.fail(f"crashed while {what}") from None
            except (websocket.WebSocketException, OSError) as e:
                raise self.fail(f"DevTools connection lost while {what}: {e}") from e

    def call(self, method: str, **params) -> dict:
        """Send one CDP command (on the page session once attached) and return its result."""
        self._next_id += 1
        msg = {"id": self._next_id, "method": method, "params": params}
        if self.session:
            msg["sessionId"] = self.session
        self.ws.send(json.dumps(msg))
        while True:
            reply = self._recv(f"waiting for {method}")
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise self.fail(f"{method} failed: {reply['error']}")
                return reply.get("result", {})

    def wait_event(self, method: str) -> None:
        while True:
            msg = self._recv(f"waiting for {method}")
            if msg.get("method") == method and msg.get("sessionId") == self.session:
                return

    def close(self) -> None:
        """Close the browser politely, then kill its whole process group (the GPU, network
        and renderer children too: they could otherwise write into the profile after it was
        removed), and remove the profile."""
        if self.ws is not None:
            try:
                self.ws.send(json.dumps({"id": 0, "method": "Browser.close"}))
                self.proc.wait(timeout=5)
                self.ws.close()
            except Exception:  # best effort; killed below
                pass
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(timeout=10)
        shutil.rmtree(self.tmp, ignore_errors=True)


_KEY_CODES = {
    "Space": 32, "Escape": 27, "Enter": 13, "Tab": 9, "Backspace": 8,
    "ArrowLeft": 37, "ArrowUp": 38, "ArrowRight": 39, "ArrowDown": 40,
}  # fmt: skip


def _key_fields(code: str, key: str) -> dict:
    vk = _KEY_CODES.get(code) or ord(code[-1].upper())  # KeyW -> 87, Digit1 -> 49
    return {"code": code, "key": key, "windowsVirtualKeyCode": vk, "nativeVirtualKeyCode": vk}


class Page:
    """A page loaded in headless Chromium (see `open_page`). Each method's CDP calls get
    ``timeout_s`` afresh."""

    def __init__(self, browser: _Chromium, timeout_s: float):
        self._browser = browser
        self._timeout_s = timeout_s

    def _call(self, method: str, **params) -> dict:
        self._browser.deadline = time.monotonic() + self._timeout_s
        return self._browser.call(method, **params)

    def wait(self, seconds: float) -> None:
        """Sleep ``seconds`` of real time (the page keeps running, e.g. loading meshes)."""
        time.sleep(seconds)

    def evaluate(self, js: str):
        """The value of the JavaScript expression ``js`` (awaited if it is a promise)."""
        reply = self._call("Runtime.evaluate", expression=js, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in reply:
            raise self._browser.fail(f"JavaScript error in {js!r}: {reply['exceptionDetails']}")
        return reply["result"].get("value")

    def click(self, x: float, y: float) -> None:
        """A left click at viewport pixel (x, y); also gives the page the keyboard focus."""
        for kind in ("mousePressed", "mouseReleased"):
            self._call("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1)

    def drag(self, start: tuple[float, float], end: tuple[float, float], steps: int = 10) -> None:
        """A left-button drag from viewport pixel `start` to `end` (the first press also gives
        what is under it the focus, e.g. an iframe)."""
        self._call("Input.dispatchMouseEvent", type="mousePressed", x=start[0], y=start[1],
                   button="left", buttons=1, clickCount=1)
        for k in range(1, steps + 1):
            x = start[0] + (end[0] - start[0]) * k / steps
            y = start[1] + (end[1] - start[1]) * k / steps
            self._call("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=y, button="left",
                       buttons=1)
            time.sleep(0.02)
        self._call("Input.dispatchMouseEvent", type="mouseReleased", x=end[0], y=end[1],
                   button="left", buttons=0, clickCount=1)

    def press_key(self, code: str, key: str, repeat: int = 1, interval_s: float = 0.03) -> None:
        """Press and release a key: ``code`` as in KeyboardEvent.code ("KeyW", "Space"), ``key``
        as in KeyboardEvent.key ("w", " "). ``repeat`` > 1 holds it with that many keydowns
        (the later ones flagged as auto-repeat), ``interval_s`` apart, like a held key."""
        for i in range(repeat):
            if i:
                time.sleep(interval_s)
            self.key_down(code, key, auto_repeat=i > 0)
        self.key_up(code, key)

    def key_down(self, code: str, key: str, auto_repeat: bool = False) -> None:
        """One keydown (see `press_key`), flagged as the OS's auto-repeat with `auto_repeat`."""
        text = key if len(key) == 1 else ""
        self._call("Input.dispatchKeyEvent", type="keyDown" if text else "rawKeyDown",
                   text=text, autoRepeat=auto_repeat, **_key_fields(code, key))  # fmt: skip

    def key_up(self, code: str, key: str) -> None:
        """The keyup of a key held with `key_down`."""
        self._call("Input.dispatchKeyEvent", type="keyUp", **_key_fields(code, key))

    def pause_scripts(self) -> None:
        """Stop the page's JavaScript at its next statement (timers included), as a page hung
        in a long task would be; `resume_scripts` lets it go on."""
        self._call("Debugger.enable")
        self._call("Debugger.pause")

    def resume_scripts(self) -> None:
        self._call("Debugger.resume")

    def close_tab(self) -> None:
        """Close the page's tab, as the user would (unload events run); the browser stays up
        until `open_page` ends, and this Page can do nothing more."""
        self._call("Page.close")

    def screenshot(self, png_path) -> pathlib.Path:
        """Save the viewport as a PNG at ``png_path`` (returned as a Path)."""
        shot = self._call("Page.captureScreenshot", format="png")
        out = pathlib.Path(png_path)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(b64decode(shot["data"]))
        return out


@contextlib.contextmanager
def open_page(
    url: str,
    *,
    width: int = 1280,
    height: int = 800,
    timeout_s: float = 60.0,
    chromium: str | None = None,
    init_script: str | None = None,
) -> Iterator[Page]:
    """``with open_page(url) as page:`` - ``url`` loaded (load event fired) in a fresh headless
    Chromium with a ``width`` x ``height`` viewport; the browser is closed on exit.

    ``init_script`` (JavaScript) runs in the page before any of its own scripts, e.g. to stand
    in for a browser API (``navigator.getGamepads``) with a test's.
    ``timeout_s`` bounds start-up plus navigation, then each `Page` call.
    Raises RuntimeError, with Chromium's last stderr lines, on timeout, crash or load error.
    """
    exe = chromium or find_chromium()
    if exe is None:
        raise RuntimeError("no chromium found; install Debian's chromium: apt-get install chromium")
    browser = _Chromium(exe, width, height, timeout_s)
    try:
        browser.connect()
        # --window-size includes headless window decorations (the viewport came out ~140 px
        # short), so pin the viewport itself to width x height.
        browser.call(
            "Emulation.setDeviceMetricsOverride",
            width=width, height=height, deviceScaleFactor=1, mobile=False,
        )  # fmt: skip
        # Input.dispatchKeyEvent reaches window keydown listeners (Meshcat's) even so, but
        # make the page behave as focused (document.hasFocus()), as if the user clicked in it.
        browser.call("Emulation.setFocusEmulationEnabled", enabled=True)
        browser.call("Page.enable")
        if init_script is not None:
            browser.call("Page.addScriptToEvaluateOnNewDocument", source=init_script)
        nav = browser.call("Page.navigate", url=url)
        if nav.get("errorText"):
            raise browser.fail(f"could not load {url}: {nav['errorText']}")
        browser.wait_event("Page.loadEventFired")
        yield Page(browser, timeout_s)
    finally:
        browser.close()


def screenshot(
    url: str,
    png_path,
    *,
    width: int = 1280,
    height: int = 800,
    wait_s: float = 8.0,
    timeout_s: float = 60.0,
    chromium: str | None = None,
) -> pathlib.Path:
    """Load ``url`` in headless Chromium, wait ``wait_s`` real seconds after the load event,
    and save a ``width`` x ``height`` PNG screenshot to ``png_path`` (returned as a Path).

    ``timeout_s`` bounds start-up plus navigation, and the capture (not counting ``wait_s``).
    Raises RuntimeError, with Chromium's last stderr lines, on timeout, crash or load error.
    """
    with open_page(url, width=width, height=height, timeout_s=timeout_s, chromium=chromium) as page:
        page.wait(wait_s)
        return page.screenshot(png_path)


def _pixels(png_path) -> np.ndarray:
    from PIL import Image

    with Image.open(png_path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.int16)


def _differing(px: np.ndarray, background: np.ndarray, threshold: int = 30) -> np.ndarray:
    return (np.abs(px - background) > threshold).any(axis=-1)


def _background(px: np.ndarray) -> np.ndarray:
    colours, counts = np.unique(px.reshape(-1, 3), axis=0, return_counts=True)
    return colours[counts.argmax()]


def image_stats(png_path) -> dict:
    """Mean, std, distinct colours, background colour (the most common one) and the fraction
    of pixels differing from it by more than 30 in any channel.

    For Meshcat, hide ``/Background`` (and ``/Grid``, ``/Axes``) first, e.g.
    ``meshcat.SetProperty("/Background", "visible", False)``: the default background is a
    gradient, so its "most common colour" may be anything (at 640x480 it was the black
    "Open Controls" bar) and an empty scene then already "differs" on ~45-98% of pixels."""
    px = _pixels(png_path)
    flat = px.reshape(-1, 3)
    bg = _background(px)
    return {
        "width": px.shape[1],
        "height": px.shape[0],
        "mean": float(px.mean()),
        "std": float(px.std()),
        "distinct_colours": len(np.unique(flat, axis=0)),
        "background": tuple(int(c) for c in bg),
        "fraction_differing": float(_differing(px, bg).mean()),
    }


def region_fraction_differing(png_path, box=(0.0, 0.0, 1.0, 1.0)) -> float:
    """Fraction of pixels inside ``box`` = (x0, y0, x1, y1), given as fractions of the image
    width/height, that differ from the whole image's most common colour by more than 30."""
    px = _pixels(png_path)
    h, w = px.shape[:2]
    x0, y0, x1, y1 = box
    region = px[int(y0 * h) : max(int(y1 * h), int(y0 * h) + 1),
                int(x0 * w) : max(int(x1 * w), int(x0 * w) + 1)]  # fmt: skip
    return float(_differing(region, _background(px)).mean())


def advance_until(simulator, condition, period: float = 0.01, timeout: float = 10.0) -> bool:
    """Simulates on, `period` at a time, while the browser (another process) catches up; True once
    `condition()` holds, False after `timeout` wall seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        simulator.AdvanceTo(simulator.get_context().get_time() + period)
        if condition():
            return True
        time.sleep(0.005)
    return False
