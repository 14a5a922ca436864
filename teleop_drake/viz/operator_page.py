"""The operator's page: the Meshcat view(s) framed by a local page that also takes the operator's
input and shows what they need to know.

`OperatorPage` serves one Meshcat (the default ``--views one``) or two (`viz.two_view`, the
study's workspace and wrist views) as iframes, and around them:
  - the keyboard and the gamepad: the page captures ``keydown``/``keyup`` (Meshcat reports key
    presses only) and reads the browser's Gamepad API, and POSTs the keys held and the pad's
    state to ``/input`` on every change plus a heartbeat every 40 ms, for the keyboard and gamepad
    sources (`operators.browser_input`); hidden or closed, it stops (a hidden page says so first);
  - a status line on top (the study's countdown: time left and task; `set_status`);
  - "input lost" across the view while the operator's source has had no fresh sample
    (`PageInputStatus` passes the source's ``input_lost`` port on);
  - a help panel: the controls of the device in use, the condition, and what the ghost's and the
    ray's colours mean ("?" shows or hides it).
The page polls ``/state`` every `poll_ms`.

Keyboard focus: Meshcat runs on another port, so another origin: the page cannot see key events
inside a Meshcat iframe, and a click in the view (to orbit the camera) gives the iframe the focus.
The page takes it back at once (the mouse drag still goes to the iframe and orbits), so keys keep
reaching the page. Should the iframe keep the focus anyway, Meshcat's own key bindings drive, as
they do in Meshcat's page opened on its own (`operators.keyboard`).
"""

from __future__ import annotations

import html
import json
import logging
import threading

from pydrake.systems.framework import LeafSystem

from teleop_drake.viz.ghosts import GHOST_COLORS, RAY_COLORS
from teleop_drake.viz.local_page import LocalPage

log = logging.getLogger(__name__)

VIEWS = ("workspace", "wrist")
INSET_FRACTION = 0.30  # the inset's width and height, as a fraction of the window's
INSET_MARGIN_PX = 16  # from the window's bottom-right corner
HEARTBEAT_MS = 40  # operators.browser_input.HEARTBEAT_S; well inside the 0.1 s silence timeout
GAMEPAD_POLL_MS = 20

CONDITION_TEXT = {
    "con": "con: no assistance",
    "exp": "exp: point the ray at a block (or where to place it), hold assist to go to the ghost",
    "imp": "imp: move toward a block (or where to place it), hold assist to go to the ghost",
}


def _css(rgba) -> str:
    return f"rgb({round(255 * rgba.r())}, {round(255 * rgba.g())}, {round(255 * rgba.b())})"


LEGEND = (
    (_css(GHOST_COLORS["plain"]), "green ghost: a grasp (or placement) searched around the aim"),
    (_css(GHOST_COLORS["snapped"]), "gold ghost: one snapped square to the block"),
    (_css(RAY_COLORS["ok"]), "yellow ray: something is on offer"),
    (_css(RAY_COLORS["nothing"]), "red ray: pointing at something with no collision-free grasp"),
    (_css(RAY_COLORS["unreachable"]),
     "violet ray: collision-free grasps exist, but the arm reaches none"),
)

_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>__TITLE__</title>
<style>
  html, body { margin: 0; width: 100%; height: 100%; overflow: hidden; background: #000; }
  body:focus { outline: none; }
  /* Both iframes stay in the DOM, always displayed: moving an iframe in the DOM reloads it, and
     Chromium stops rendering (requestAnimationFrame) in hidden frames. Only these classes swap. */
  iframe { position: fixed; border: 0; margin: 0; padding: 0; box-sizing: border-box;
           background: #fff; }
  iframe.fg { left: 0; top: 0; width: 100%; height: 100%; z-index: 1; }
  iframe.pip { right: __MARGIN__px; bottom: __MARGIN__px; width: __INSET__%; height: __INSET__%;
               z-index: 2; border: 3px solid #fff; border-radius: 4px;
               box-shadow: 0 0 0 1px #444, 0 4px 18px rgba(0, 0, 0, 0.55); }
  /* Labels, status and warnings never take the mouse: clicks and drags go through to Meshcat. */
  #pip-label { position: fixed; right: __MARGIN__px; bottom: calc(__INSET__% + __MARGIN__px + 2px);
               z-index: 3; pointer-events: none; font: 12px/1.4 sans-serif; color: #fff;
               background: rgba(0, 0, 0, 0.6); padding: 1px 6px; border-radius: 3px; }
  #pip-label:empty { display: none; }
  #status { position: fixed; top: 8px; left: 50%; transform: translateX(-50%); z-index: 3;
            pointer-events: none; max-width: 60%; white-space: nowrap; overflow: hidden;
            text-overflow: ellipsis; font: bold 18px/1.4 sans-serif; color: #fff;
            background: rgba(0, 0, 0, 0.65); padding: 4px 14px; border-radius: 6px; }
  #status:empty { display: none; }
  body.offline #status::after { content: " (view server not answering)"; color: #f88; }
  #lost { position: fixed; top: 40%; left: 50%; transform: translate(-50%, -50%); z-index: 4;
          pointer-events: none; display: none; font: bold 28px/1.4 sans-serif; color: #fff;
          background: rgba(180, 0, 0, 0.8); padding: 10px 24px; border-radius: 8px;
          text-align: center; }
  #lost small { display: block; font-size: 15px; font-weight: normal; }
  body.lost #lost { display: block; }
  #help { position: fixed; left: 12px; bottom: 12px; z-index: 3; max-width: 30em;
          max-height: calc(100% - 80px); overflow: auto; font: 12px/1.35 sans-serif; color: #eee;
          background: rgba(0, 0, 0, 0.72); padding: 6px 10px; border-radius: 6px; }
  #help h2 { font-size: 13px; margin: 0 0 4px; cursor: pointer; }
  #help table { border-collapse: collapse; }
  #help td { padding: 0 8px 0 0; vertical-align: top; }
  #help td:first-child { font-weight: bold; white-space: nowrap; }
  #help .swatch { display: inline-block; width: 10px; height: 10px; margin-right: 6px;
                  border-radius: 2px; }
  #help p { margin: 4px 0 0; }
  body.help-hidden #help > :not(h2) { display: none; }
</style>
</head>
<body data-foreground="" tabindex="-1">
<div id="status"></div>
<div id="lost">input lost<small>__LOST_HINT__</small></div>
<div id="pip-label"></div>
<div id="help">
<h2 title="show or hide: ?">Help (?)</h2>
<div id="condition"></div>
__CONTROLS__
__LEGEND__
<p>__FOCUS_NOTE__</p>
</div>
__FRAMES__
<script>
  "use strict";
  const POLL_MS = __POLL_MS__, HEARTBEAT_MS = __HEARTBEAT_MS__, GAMEPAD_POLL_MS = __GAMEPAD_MS__;
  const SENDS_INPUT = __SENDS_INPUT__;
  const CONDITIONS = __CONDITIONS__;
  const LABELS = {workspace: "workspace camera", wrist: "wrist camera"};
  const frames = Object.fromEntries([...document.querySelectorAll("iframe")].map(
    f => [f.id.replace("view-", ""), f]));
  function apply(state) {
    const fg = state.foreground;
    if (fg in frames && fg !== document.body.dataset.foreground) {
      for (const [name, frame] of Object.entries(frames)) {
        frame.className = name === fg ? "fg" : "pip";
        if (name !== fg) document.getElementById("pip-label").textContent = LABELS[name];
      }
      document.body.dataset.foreground = fg;
    }
    const status = document.getElementById("status");
    if (status.textContent !== state.status) status.textContent = state.status;  // text, not HTML
    document.body.classList.toggle("lost", state.input_lost);
    const condition = CONDITIONS[state.condition] || state.condition;
    const line = document.getElementById("condition");
    if (line.textContent !== condition) line.textContent = condition ? "Condition " + condition : "";
    document.getElementById("legend").hidden = state.condition === "con";
  }
  async function poll() {
    try {
      const reply = await fetch("/state", {cache: "no-store"});
      apply(await reply.json());
      document.body.classList.remove("offline");
    } catch (e) {
      document.body.classList.add("offline");
    }
    setTimeout(poll, POLL_MS);  // after the answer, so slow answers never pile up
  }

  // -- input: the keys held and the gamepad, on every change and every HEARTBEAT_MS ----------
  const held = new Set();
  let pad = null, sentAt = 0, sentBody = "", inFlight = false, again = false;
  function readGamepad() {
    const pads = navigator.getGamepads ? [...navigator.getGamepads()].filter(p => p && p.connected)
                                       : [];
    if (!pads.length) return null;
    const p = pads[0];
    return {axes: p.axes.map(v => Math.round(v * 1000) / 1000),
            buttons: p.buttons.map(b => Math.round(b.value * 1000) / 1000), mapping: p.mapping};
  }
  function report(visible) {
    return JSON.stringify({keys: [...held], gamepad: visible ? pad : null, visible: visible});
  }
  function send() {
    if (inFlight) { again = true; return; }  // one at a time, the latest state next
    const body = report(true);
    inFlight = true; sentAt = performance.now(); sentBody = body;
    fetch("/input", {method: "POST", body: body, cache: "no-store",
                     headers: {"Content-Type": "application/json"},
                     signal: AbortSignal.timeout(1000)})
      .catch(() => {})
      .finally(() => { inFlight = false; if (again) { again = false; send(); } });
  }
  function tick() {
    if (document.visibilityState !== "visible") return;  // hidden: silence (said once, below)
    pad = readGamepad();
    if (report(true) !== sentBody || performance.now() - sentAt >= HEARTBEAT_MS) send();
  }
  function releaseAll() {
    if (held.size) { held.clear(); send(); }
  }
  if (SENDS_INPUT) {
    window.addEventListener("keydown", e => {
      if (e.ctrlKey || e.altKey || e.metaKey) return;  // the browser's shortcuts stay its own
      if (e.key === "?") { document.body.classList.toggle("help-hidden"); return; }
      e.preventDefault();  // Space would scroll, and so on
      if (!held.has(e.code)) { held.add(e.code); send(); }
    });
    window.addEventListener("keyup", e => {
      if (held.delete(e.code)) send();
    });
    // Keys released while the page had no focus never send their keyup.
    window.addEventListener("blur", () => {
      releaseAll();
      // A click in a Meshcat view gave it the focus: take it back, so keys keep coming here
      // (the drag still goes to the view and orbits its camera).
      setTimeout(() => {
        if (document.activeElement && document.activeElement.tagName === "IFRAME") {
          document.body.focus();
        }
      }, 0);
    });
    document.addEventListener("visibilitychange", () => {
      if (document.visibilityState === "visible") { send(); return; }
      held.clear();
      navigator.sendBeacon("/input", report(false));
    });
    window.addEventListener("pagehide", () => navigator.sendBeacon("/input", report(false)));
    setInterval(tick, Math.min(HEARTBEAT_MS, GAMEPAD_POLL_MS));
  }
  document.querySelector("#help h2").addEventListener("click", () => {
    document.body.classList.toggle("help-hidden");
    document.body.focus();
  });
  apply(__STATE__);  // right from the first paint, before the first poll answers
  document.body.focus();
  if (SENDS_INPUT) send();
  poll();
</script>
</body>
</html>
"""


class OperatorPage(LocalPage):
    """A local web page framing one Meshcat page, or two (`wrist_url`: the foreground one fills
    the window, the other is an inset in the bottom-right corner), with the operator's input,
    a status line, "input lost" and a help panel (see the module docstring).

    ``GET /`` is the page, ``GET /state`` its JSON state, e.g. ``{"foreground": "workspace",
    "status": "7:00 left", "input_lost": false, "condition": "exp"}``, which the page polls every
    `poll_ms`; ``POST /input`` takes the page's input reports, handed to `browser_input` (its
    `report(payload)`; with none, the page sends nothing). `controls` are the help panel's
    (control, action) rows. Served by `LocalPage` between `start` and `stop`; the setters may be
    called from any thread.
    """

    def __init__(self, workspace_url: str, wrist_url: str | None = None, host: str = "localhost",
                 port: int = 0, *, foreground: str = "workspace", status: str = "",
                 poll_ms: int = 100, browser_input=None, controls=(), condition: str = "",
                 thread_name: str = "operator-page"):
        super().__init__(host, port, thread_name=thread_name)
        self.workspace_url = workspace_url
        self.wrist_url = wrist_url
        self.browser_input = browser_input
        self.controls = tuple((str(a), str(b)) for a, b in controls)
        self._poll_ms = int(poll_ms)
        self._lock = threading.Lock()
        self._foreground = _check_view(foreground)
        self._status = str(status)
        self._condition = str(condition)
        self._input_lost = False

    # -- state ------------------------------------------------------------------------------

    def set_foreground(self, view: str) -> None:
        """Bring "workspace" or "wrist" to the foreground (the page follows within a poll)."""
        view = _check_view(view)
        with self._lock:
            self._foreground = view

    def set_status(self, text: str) -> None:
        """The line shown on top of the view(s) ("" hides it)."""
        with self._lock:
            self._status = str(text)

    def set_input_lost(self, lost: bool) -> None:
        """Whether the page says "input lost"."""
        with self._lock:
            self._input_lost = bool(lost)

    @property
    def foreground(self) -> str:
        with self._lock:
            return self._foreground

    @property
    def status(self) -> str:
        with self._lock:
            return self._status

    def state(self) -> dict:
        """What ``/state`` answers now."""
        with self._lock:
            return {"foreground": self._foreground, "status": self._status,
                    "input_lost": self._input_lost, "condition": self._condition}

    def post(self, path: str, payload: dict):
        if path != "/input" or self.browser_input is None:
            return None
        try:
            self.browser_input.report(payload)
        except ValueError as e:
            return 400, {"error": f"bad input report: {e}"}
        return 200, {}

    # -- the page -------------------------------------------------------------------------

    def html(self) -> str:
        """The page itself, with the current state baked in for its first paint."""
        frames = [("workspace", "workspace camera", self.workspace_url)]
        if self.wrist_url is not None:
            frames.append(("wrist", "wrist camera", self.wrist_url))
        frames_html = "\n".join(
            f'<iframe id="view-{name}" title="{title}" src="{html.escape(url, quote=True)}">'
            "</iframe>"
            for name, title, url in frames)
        rows = "".join(f"<tr><td>{html.escape(a)}</td><td>{html.escape(b)}</td></tr>"
                       for a, b in self.controls)
        controls = f'<table id="controls">{rows}</table>' if rows else \
            '<p id="controls">A computed operator drives: nothing to press.</p>'
        legend = "".join(f'<div><span class="swatch" style="background: {colour}"></span>'
                         f"{html.escape(text)}</div>" for colour, text in LEGEND)
        sends_input = self.browser_input is not None
        focus_note = ("Keys and the gamepad work while this page is in front; drag in the view "
                      "to turn the camera." if sends_input else
                      "Drag in the view to turn the camera.")
        lost_hint = ("the robot holds still; keep this page open and in front" if sends_input
                     else "the robot holds still until the device answers again")
        replacements = {
            "__TITLE__": "teleop_drake: workspace and wrist views" if self.wrist_url
            else "teleop_drake",
            "__FRAMES__": frames_html,
            "__CONTROLS__": controls,
            "__LEGEND__": f'<div id="legend">{legend}</div>',
            "__FOCUS_NOTE__": focus_note,
            "__LOST_HINT__": lost_hint,
            "__POLL_MS__": str(self._poll_ms),
            "__HEARTBEAT_MS__": str(HEARTBEAT_MS),
            "__GAMEPAD_MS__": str(GAMEPAD_POLL_MS),
            "__SENDS_INPUT__": json.dumps(sends_input),
            "__CONDITIONS__": json.dumps(CONDITION_TEXT),
            "__INSET__": f"{100 * INSET_FRACTION:g}",
            "__MARGIN__": str(INSET_MARGIN_PX),
            "__STATE__": json.dumps(self.state()).replace("</", "<\\/"),  # safe inside <script>
        }
        text = _PAGE
        for key, value in replacements.items():
            text = text.replace(key, value)
        return text


def _check_view(view: str) -> str:
    if view not in VIEWS:
        raise ValueError(f"view must be one of {VIEWS}, not {view!r}")
    return view


class PageInputStatus(LeafSystem):
    """Shows the operator source's ``input_lost`` on an `OperatorPage` ("input lost"), from a
    periodic publish (and ForcedPublish).

    Input ports: input_lost (1): the operator source's.
    State: none.
    """

    def __init__(self, page: OperatorPage, period: float):
        super().__init__()
        self._page = page
        self.DeclareVectorInputPort("input_lost", 1)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._show)
        self.DeclareForcedPublishEvent(self._show)

    def _show(self, context):
        self._page.set_input_lost(self.GetInputPort("input_lost").Eval(context)[0] > 0.5)


def page_options(operator, condition: str) -> dict:
    """An `OperatorPage`'s input, help rows and condition for the operator source `operator` (an
    OperatorSource: its `browser_input` when it reads the page, its `help_rows()`)."""
    return {"browser_input": getattr(operator, "browser_input", None),
            "controls": operator.help_rows(), "condition": condition}


def show_input_status(builder, page: OperatorPage, operator, period: float) -> None:
    """Adds the `PageInputStatus` ("page_input_status") showing `operator`'s ``input_lost``."""
    shown = builder.AddNamedSystem("page_input_status", PageInputStatus(page, period))
    builder.Connect(operator.GetOutputPort("input_lost"), shown.GetInputPort("input_lost"))


def add_operator_page(builder, meshcat, operator, condition: str, publish_period: float, *,
                      host: str = "localhost", port: int = 0, start: bool = True) -> OperatorPage:
    """The one-view `OperatorPage` framing `meshcat`, for the operator source `operator` (already
    in `builder`) in `condition`; started (unless `start` is False) on `port`, or on a free port
    when that one is taken (the session's ports are checked before, so only a server started
    since takes it; the URL to open is `page.url`). Adds the `PageInputStatus`."""
    options = page_options(operator, condition)
    page = OperatorPage(meshcat.web_url(), host=host, port=port, **options)
    if start:
        try:
            page.start()
        except OSError as e:
            log.warning("the operator page's port %d is taken (%s); serving it on a free one.",
                        port, e)
            page = OperatorPage(meshcat.web_url(), host=host, port=0, **options).start()
    show_input_status(builder, page, operator, publish_period)
    return page
