"""JSON over HTTP to the project's local pages, as their scripts send it (for the tests)."""

import json
import urllib.error
import urllib.request


def post(url: str, payload) -> tuple[int, dict]:
    """(status, decoded JSON answer) of POSTing `payload` as JSON to `url`, errors included."""
    request = urllib.request.Request(url, data=json.dumps(payload).encode(), method="POST",
                                     headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(request, timeout=5) as reply:
            return reply.status, json.loads(reply.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())
