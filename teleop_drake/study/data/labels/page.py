"""The replay page's coding view: the trial's Meshcat on top, its labels on a timeline below, one
lane per code family, and a coder's file saved beside the log.

The page (a `LocalPage`) starts from the automatic labels, or from the coder's file once their
name is given and Load pressed. Click the timeline to go to a time (the scene follows), click a
label to select it; drag it, or type its time, to move it; pick another code to relabel it;
Delete removes it; Add puts the code chosen beside the button at the cursor. Play runs the
replay in real time. Save writes ``LOG_STEM.coder-NAME.json`` (`files.write_coder_json`).

The scene is posed by the thread that made the Meshcat (Drake's Meshcat takes calls from that
thread only): the page's ``POST /seek`` only records the time asked for, and that thread takes it
with `take_seek`.
"""

from __future__ import annotations

import html
import json
import math
import os
import threading
from pathlib import Path

from teleop_drake.study.data.labels.codes import FAMILIES, FAMILY_OF, OTHER, Label, family_of, sort_labels
from teleop_drake.study.data.labels.files import (
    LabelsError,
    checked_labels,
    coder_path,
    read_coder_file,
    write_coder_json,
)
from teleop_drake.viz.local_page import LocalPage

LANE_ROWS, ROW_PX = 3, 14  # a lane's rows of labels, so that labels close in time stay readable

_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>teleop_drake: coding __LOG__</title>
<style>
  html, body { margin: 0; height: 100%; font: 13px/1.4 sans-serif; background: #f4f4f4; }
  body { display: flex; flex-direction: column; }
  #scene { flex: 1 1 60%; border: 0; width: 100%; min-height: 200px; background: #fff; }
  .bar { display: flex; gap: 8px; align-items: center; padding: 4px 8px; flex-wrap: wrap; }
  #timeline { position: relative; margin: 0 8px 0 70px; background: #fff; border: 1px solid #bbb;
              cursor: crosshair; user-select: none; }
  .lane { position: relative; height: __LANE_PX__px; border-bottom: 1px solid #e4e4e4; }
  .lane-name { position: absolute; left: -64px; width: 58px; text-align: right; top: 12px;
               color: #555; }
  .marker { position: absolute; height: __ROW_PX__px; line-height: __ROW_PX__px;
            border-left: 2px solid #246;
            padding-left: 2px; font-size: 11px; white-space: nowrap; cursor: grab; color: #123;
            background: rgba(255, 255, 255, 0.7); }
  .marker.selected { border-left-color: #d40; color: #d40; font-weight: bold; z-index: 2; }
  #cursor { position: absolute; top: 0; bottom: 0; width: 0; border-left: 2px solid #c00;
            pointer-events: none; z-index: 3; }
  #list { margin: 4px 8px 8px; max-height: 18vh; overflow: auto; background: #fff;
          border: 1px solid #bbb; }
  #list div { padding: 0 6px; cursor: pointer; }
  #list div.selected { background: #fde3d6; }
  #message { color: #246; }
  #message.error { color: #c00; }
</style>
</head>
<body>
<iframe id="scene" title="the trial's scene" src="__MESHCAT_URL__"></iframe>
<div class="bar">
  <button id="play">Play</button>
  <span id="time"></span>
  <label>add <select id="add-code"></select></label><button id="add">Add at cursor</button>
  <span>selected:</span>
  <input id="sel-time" type="number" step="0.05" min="0" size="7" disabled>
  <select id="sel-code" disabled></select>
  <button id="delete" disabled>Delete</button>
  <label>coder <input id="coder" size="10" placeholder="name"></label>
  <button id="load">Load</button><button id="save">Save</button>
  <span id="message"></span>
</div>
<div id="timeline"><div id="cursor"></div></div>
<div id="list"></div>
<script>
  "use strict";
  const INIT = __STATE__;
  const ROWS = __ROWS__, ROW_PX = __ROW_PX__, MARKER_PX = 64;
  const FAMILIES = INIT.families;  // [[family, [codes...]], ...]
  const FAMILY_OF = Object.fromEntries(FAMILIES.flatMap(([f, codes]) => codes.map(c => [c, f])));
  const duration = Math.max(INIT.duration, 1e-3);
  let labels = [], nextId = 0, selected = null, cursorT = 0, playing = null, dirty = false;
  const $ = id => document.getElementById(id);
  const timeline = $("timeline");

  function setLabels(list) {
    labels = list.map(l => ({id: nextId++, t: l.t, code: l.code}));
    selected = null;
    render();
  }
  function familyOf(code) { return FAMILY_OF[code] || "__OTHER__"; }
  function fmt(t) { return t.toFixed(2); }
  function say(text, error) {
    $("message").textContent = text;
    $("message").className = error ? "error" : "";
  }
  function changed() { dirty = true; say("unsaved changes"); render(); }
  function xOf(t) { return 100 * t / duration + "%"; }
  function tOf(clientX) {
    const r = timeline.getBoundingClientRect();
    return Math.min(duration, Math.max(0, (clientX - r.left) / r.width * duration));
  }

  function render() {
    labels.sort((a, b) => a.t - b.t);
    timeline.querySelectorAll(".marker").forEach(m => m.remove());
    // Close labels of a lane go on the next of its rows, so that none hides another.
    const labelWidth = 100 * MARKER_PX / Math.max(timeline.clientWidth, 1), rowEnds = {};
    for (const l of labels) {
      const m = document.createElement("div");
      m.className = "marker" + (l === selected ? " selected" : "");
      m.dataset.id = l.id;
      m.dataset.code = l.code;
      m.style.left = xOf(l.t);
      const ends = rowEnds[familyOf(l.code)] ||= [];
      const x = 100 * l.t / duration;
      let row = ends.findIndex(end => end <= x);
      if (row < 0) row = Math.min(ends.length, ROWS - 1);
      ends[row] = x + labelWidth;
      m.style.top = 1 + row * ROW_PX + "px";
      m.textContent = l.code;  // text, never HTML
      m.title = fmt(l.t) + " s " + l.code;
      $("lane-" + familyOf(l.code)).appendChild(m);
    }
    const list = $("list");
    list.replaceChildren(...labels.map(l => {
      const row = document.createElement("div");
      row.textContent = fmt(l.t) + " s  " + l.code;
      row.dataset.id = l.id;
      if (l === selected) row.className = "selected";
      row.onclick = () => select(l);
      return row;
    }));
    for (const id of ["sel-time", "sel-code", "delete"]) $(id).disabled = !selected;
    if (selected) {
      $("sel-time").value = fmt(selected.t);
      $("sel-code").value = selected.code;
    }
    $("cursor").style.left = xOf(cursorT);
    $("time").textContent = fmt(cursorT) + " / " + fmt(INIT.duration) + " s";
  }

  let seekBusy = false, seekNext = null;
  async function seek(t) {  // the latest time wins; one request in flight
    cursorT = t;
    render();
    seekNext = t;
    if (seekBusy) return;
    seekBusy = true;
    while (seekNext !== null) {
      const body = JSON.stringify({t: seekNext});
      seekNext = null;
      try { await fetch("/seek", {method: "POST", body}); } catch (e) { say("replay not answering", true); }
    }
    seekBusy = false;
  }
  function select(l) { selected = l; seek(l.t); }

  async function post(path, payload) {
    const reply = await fetch(path, {method: "POST", body: JSON.stringify(payload)});
    const answer = await reply.json();
    if (!reply.ok) throw new Error(answer.error);
    return answer;
  }

  function build() {
    for (const [family] of FAMILIES) {
      const lane = document.createElement("div");
      lane.className = "lane";
      lane.id = "lane-" + family;
      const name = document.createElement("span");
      name.className = "lane-name";
      name.textContent = family;
      lane.appendChild(name);
      timeline.appendChild(lane);
    }
    for (const id of ["add-code", "sel-code"]) {
      for (const [family, codes] of FAMILIES) {
        const group = document.createElement("optgroup");
        group.label = family;
        for (const code of codes) group.appendChild(new Option(code, code));
        $(id).appendChild(group);
      }
    }
  }

  let drag = null;
  timeline.addEventListener("pointerdown", ev => {
    const marker = ev.target.closest(".marker");
    if (marker) {
      const l = labels.find(x => String(x.id) === marker.dataset.id);
      select(l);
      drag = {label: l, x: ev.clientX, t: l.t, moved: false};  // moves by the pointer's travel
      timeline.setPointerCapture(ev.pointerId);
    } else {
      seek(tOf(ev.clientX));
    }
  });
  timeline.addEventListener("pointermove", ev => {
    if (!drag || (!drag.moved && Math.abs(ev.clientX - drag.x) < 3)) return;
    drag.moved = true;
    const travel = (ev.clientX - drag.x) / timeline.getBoundingClientRect().width * duration;
    drag.label.t = Math.min(INIT.duration, Math.max(0, drag.t + travel));
    seek(drag.label.t);
  });
  timeline.addEventListener("pointerup", () => {
    if (drag && drag.moved) changed();
    drag = null;
  });
  $("sel-time").addEventListener("change", () => {
    const t = parseFloat($("sel-time").value);
    if (!selected || !(t >= 0)) return;
    selected.t = Math.min(t, INIT.duration);
    seek(selected.t);
    changed();
  });
  $("sel-code").addEventListener("change", () => {
    if (!selected) return;
    selected.code = $("sel-code").value;
    changed();
  });
  $("delete").addEventListener("click", () => {
    if (!selected) return;
    labels = labels.filter(l => l !== selected);
    selected = null;
    changed();
  });
  $("add").addEventListener("click", () => {
    const l = {id: nextId++, t: cursorT, code: $("add-code").value};
    labels.push(l);
    selected = l;
    changed();
  });
  $("play").addEventListener("click", () => {
    if (playing) { clearInterval(playing); playing = null; $("play").textContent = "Play"; return; }
    let last = performance.now();
    playing = setInterval(() => {
      const now = performance.now();
      const t = cursorT + (now - last) / 1000;
      last = now;
      seek(Math.min(t, INIT.duration));
      if (t >= INIT.duration) $("play").click();
    }, 100);
    $("play").textContent = "Pause";
  });
  $("save").addEventListener("click", async () => {
    try {
      const answer = await post("/save", {coder: $("coder").value,
                                          labels: labels.map(l => ({t: l.t, code: l.code}))});
      dirty = false;
      say("saved " + answer.path);
    } catch (e) { say(e.message, true); }
  });
  $("load").addEventListener("click", async () => {
    if (dirty && !confirm("Discard the unsaved changes?")) return;
    try {
      const answer = await post("/load", {coder: $("coder").value});
      setLabels(answer.labels);
      dirty = false;
      say("loaded " + answer.source);
    } catch (e) { say(e.message, true); }
  });
  window.addEventListener("beforeunload", ev => { if (dirty) ev.preventDefault(); });

  build();
  setLabels(INIT.labels);
  say("automatic labels of " + INIT.log);
</script>
</body>
</html>
"""


class CodingPage(LocalPage):
    """The coding view of the trial log `log_path` (see the module docstring), around the Meshcat
    page at `meshcat_url` that shows the trial, lasting `duration` seconds, its automatic labels
    `labels`.

    ``POST /seek {"t"}`` asks for a time (`take_seek` hands it over); ``POST /save {"coder",
    "labels"}`` writes the coder's file and answers its path; ``POST /load {"coder"}`` answers the
    coder's labels (their .json, else their .eaf) or, without a file, the automatic ones."""

    def __init__(self, log_path: str | os.PathLike[str], meshcat_url: str, duration: float,
                 labels: list[Label], host: str = "localhost", port: int = 0):
        super().__init__(host, port, thread_name="coding-page")
        self.log_path = Path(log_path)
        self.meshcat_url = meshcat_url
        self.duration = float(duration)
        self.labels = sort_labels(labels)
        self.known = set(FAMILY_OF) | {label["code"] for label in self.labels}
        self._seek = threading.Condition()
        self._wanted: float | None = None

    def families(self) -> list[tuple[str, list[str]]]:
        """The page's lanes and code menus: FAMILIES, and "other" for the log's codes outside them."""
        other = sorted(code for code in self.known if family_of(code) == OTHER)
        lanes = [(family, list(codes)) for family, codes in FAMILIES.items()]
        return lanes + ([(OTHER, other)] if other else [])

    def state(self) -> dict:
        return {"log": self.log_path.name, "duration": self.duration, "labels": self.labels,
                "families": self.families()}

    def html(self) -> str:
        state = json.dumps(self.state()).replace("</", "<\\/")  # safe inside <script>
        return (_PAGE.replace("__MESHCAT_URL__", html.escape(self.meshcat_url, quote=True))
                .replace("__LOG__", html.escape(self.log_path.name))
                .replace("__OTHER__", OTHER).replace("__ROWS__", str(LANE_ROWS))
                .replace("__LANE_PX__", str(LANE_ROWS * ROW_PX + 2)).replace("__ROW_PX__", str(ROW_PX))
                .replace("__STATE__", state))

    def post(self, path: str, payload: dict) -> tuple[int, dict] | None:
        try:
            if path == "/seek":
                return 200, {"t": self.request_seek(payload.get("t"))}
            if path == "/save":
                coder = payload.get("coder", "")
                labels = checked_labels(payload.get("labels"), "the page's labels", self.known)
                written = write_coder_json(coder_path(self.log_path, coder), self.log_path, coder, labels)
                return 200, {"path": str(written)}
            if path == "/load":
                return 200, self.load(payload.get("coder", ""))
        except LabelsError as e:
            return 400, {"error": str(e)}
        return None

    def load(self, coder: str) -> dict:
        for suffix in (".json", ".eaf"):
            path = coder_path(self.log_path, coder, suffix)
            if path.is_file():
                return {"labels": read_coder_file(path, self.known), "source": str(path)}
        return {"labels": self.labels, "source": f"the automatic labels (no file of {coder} yet)"}

    def request_seek(self, t) -> float:
        if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t):
            raise LabelsError(f"/seek needs a time in seconds, not {t!r}.")
        with self._seek:
            self._wanted = min(max(float(t), 0.0), self.duration)
            self._seek.notify_all()
            return self._wanted

    def take_seek(self, timeout: float | None = None) -> float | None:
        """The latest time the page asked for since the last call, waiting up to `timeout` seconds
        for one (None: none came)."""
        with self._seek:
            self._seek.wait_for(lambda: self._wanted is not None, timeout)
            t, self._wanted = self._wanted, None
            return t
