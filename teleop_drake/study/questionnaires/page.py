"""The questionnaire in a browser: one page of questions at a time, served on localhost.

``GET /`` the current page (a form: radio buttons for the 7-point scales and the system choices,
text boxes for open questions), pre-filled from the store, so a refresh or a restarted server
shows what was already entered; ``POST /save`` (JSON {code: value}) stores partial answers
(non-final rows; the page sends them on every change); ``POST /submit`` validates: 400 with
``{"error": "Please answer: Q1, Q3", "missing": [...], "errors": [...]}``, or stores final rows
and moves to the next page; ``GET /state`` is ``{"page": index, "pages": n, "done": bool}``.

Only system names ("System A/B/C") reach the browser, never condition names.
"""

from __future__ import annotations

import html
import threading

from teleop_drake.study.questionnaires.items import (
    CHOICE,
    OPEN,
    SCALE_MAX,
    SCALE_MIN,
    AnswerStore,
    Page,
    missing_codes,
    validate,
)
from teleop_drake.viz.local_page import LocalPage

_SCRIPT = """
const form = document.getElementById('q');
function collect() {
  const out = {};
  for (const el of form.elements) {
    if (!el.name) continue;
    if (el.type === 'radio') { if (el.checked) out[el.name] = el.value; }
    else if (el.tagName === 'TEXTAREA') out[el.name] = el.value;
  }
  return out;
}
async function post(path) {
  const r = await fetch(path, {method: 'POST', headers: {'Content-Type': 'application/json'},
                               body: JSON.stringify(collect())});
  return [r.status, await r.json()];
}
let saveTimer = null;
function scheduleSave() { clearTimeout(saveTimer); saveTimer = setTimeout(() => post('/save'), 300); }
form.addEventListener('change', scheduleSave);
form.addEventListener('input', scheduleSave);
window.submitPage = async function () {
  clearTimeout(saveTimer);
  const [status, reply] = await post('/submit');
  if (status === 200) { location.reload(); return reply; }
  document.getElementById('errors').textContent = reply.error;
  return reply;
};
form.addEventListener('submit', (e) => { e.preventDefault(); window.submitPage(); });
"""

_STYLE = """
body { font-family: sans-serif; max-width: 50em; margin: 2em auto; }
fieldset { margin: 1em 0; border: 1px solid #ccc; }
.scale label { display: inline-block; text-align: center; width: 3em; }
.anchor { font-size: 85%; color: #555; }
#errors { color: #b00; font-weight: bold; }
"""


class QuestionnaireServer(LocalPage):
    """Serve `pages` (see `questionnaire.session_pages`) one at a time, storing answers in
    `store`. Resumes at the first page the store has not seen submitted. Served by `LocalPage`
    between `start` and `stop` (or ``with``)."""

    def __init__(self, store: AnswerStore, participant, pages: list[Page], host: str = "localhost",
                 port: int = 0):
        super().__init__(host, port, thread_name="questionnaire-page")
        self.store = store
        self.participant = participant
        self.pages = list(pages)
        self._lock = threading.Lock()
        self._done = threading.Event()
        self._index = self._first_open_page()
        if self._index >= len(self.pages):
            self._done.set()

    def _first_open_page(self) -> int:
        for i, page in enumerate(self.pages):
            if not self.store.submitted(page):
                return i
        return len(self.pages)

    # -- state and actions (also usable without HTTP) ---------------------------------------

    def state(self) -> dict:
        with self._lock:
            return {"page": self._index, "pages": len(self.pages), "done": self._index >= len(self.pages)}

    def current_page(self) -> Page | None:
        with self._lock:
            return self.pages[self._index] if self._index < len(self.pages) else None

    def save(self, answers: dict) -> tuple[int, dict]:
        with self._lock:
            page = self.pages[self._index] if self._index < len(self.pages) else None
            if page is None:
                return 409, {"error": "The questionnaire is finished."}
            known = {item.code for item in page.items}
            partial = {k: v for k, v in answers.items() if k in known}
            self.store.save(self.participant, page, partial, final=False)
            return 200, {"saved": sorted(partial)}

    def submit(self, answers: dict) -> tuple[int, dict]:
        with self._lock:
            if self._index >= len(self.pages):
                return 409, {"error": "The questionnaire is finished."}
            page = self.pages[self._index]
            known = {item.code for item in page.items}
            answers = {k: v for k, v in answers.items() if k in known}
            errors = validate(page, answers)
            if errors:
                # Keep what was entered, even though the page is not accepted.
                self.store.save(self.participant, page, answers, final=False)
                missing = missing_codes(errors)
                others = [e for e in errors if e.split(":", 1)[0] not in missing]
                message = " ".join(
                    ([f"Please answer: {', '.join(missing)}."] if missing else []) + others)
                return 400, {"error": message, "missing": missing, "errors": errors}
            self.store.save(self.participant, page, answers, final=True)
            self._index += 1
            if self._index >= len(self.pages):
                self._done.set()
            return 200, {"page": self._index, "done": self._index >= len(self.pages)}

    def wait_done(self, timeout: float | None = None) -> bool:
        """Block until the last page is submitted (True) or `timeout` seconds pass (False)."""
        return self._done.wait(timeout)

    # -- HTML ---------------------------------------------------------------------------------

    def html(self) -> str:
        with self._lock:
            index = self._index
            page = self.pages[index] if index < len(self.pages) else None
        if page is None:
            body = "<h1>Thank you!</h1><p>The questionnaire is complete.</p>"
            return _document("Questionnaire complete", body, script=False)
        saved = self.store.values(page)
        parts = [f"<h1>{html.escape(page.title)}</h1>",
                 f'<p class="progress">Page {index + 1} of {len(self.pages)}</p>']
        if page.system:
            parts.append(f'<p>Please answer about <strong class="system">{html.escape(page.system)}'
                         "</strong>, the system you just used.</p>")
        parts.append('<form id="q">')
        for item in page.items:
            parts.append(_item_html(item, saved.get(item.code), page.options))
        parts.append('<p id="errors" role="alert"></p><button type="submit" id="submit">Next</button>')
        parts.append("</form>")
        return _document(page.title, "\n".join(parts))

    def post(self, path: str, payload: dict) -> tuple[int, dict] | None:
        routes = {"/save": self.save, "/submit": self.submit}
        return routes[path](payload) if path in routes else None

def _item_html(item, saved: str | None, options) -> str:
    code = html.escape(item.code)
    label = f'<legend><span class="code">{code}</span> {html.escape(item.text)}' + (
        "" if item.required else ' <span class="anchor">(optional)</span>') + "</legend>"
    if item.kind == OPEN:
        text = html.escape(saved or "")
        return (f'<fieldset id="item-{code}">{label}<textarea name="{code}" rows="4" cols="70">'
                f"{text}</textarea></fieldset>")
    if item.kind == CHOICE:
        choices = options
        labels = options
    else:
        choices = [str(v) for v in range(SCALE_MIN, SCALE_MAX + 1)]
        labels = choices
    buttons = []
    for value, text in zip(choices, labels):
        checked = " checked" if saved is not None and saved == value else ""
        buttons.append(f'<label><input type="radio" name="{code}" value="{html.escape(value, quote=True)}"'
                       f"{checked}><br>{html.escape(text)}</label>")
    low, high = (html.escape(a) for a in item.anchors)
    scale = "".join(buttons)
    if item.kind != CHOICE:
        scale = f'<span class="anchor">{low}</span> {scale} <span class="anchor">{high}</span>'
    return f'<fieldset id="item-{code}" class="scale">{label}{scale}</fieldset>'


def _document(title: str, body: str, script: bool = True) -> str:
    js = f"<script>{_SCRIPT}</script>" if script else ""
    return (f'<!doctype html>\n<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}'
            f"</title><style>{_STYLE}</style></head>\n<body>\n{body}\n{js}\n</body></html>\n")
