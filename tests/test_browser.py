"""End to end in a real browser: `teleop-drake run --input keyboard` draws the scene in Meshcat,
W pressed in the page drives the operator twist (seen in the --record log), and the page's
"Condition" buttons switch the assistance within the session."""

import json
import math
import os
import pathlib
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time

import browser
import numpy as np
import pytest
from PIL import Image

REPO = pathlib.Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def start_session(port: int, log: pathlib.Path):
    """The CLI as a subprocess, its stderr lines (read by a thread) and the Meshcat URL."""
    cmd = [sys.executable, "-m", "teleop_drake.cli", "run", "--input", "keyboard",
           "--port", str(port), "--record", str(log), "--duration", "60"]  # fmt: skip
    # SIGINT back to its default in the child: a suite started in the background (`cmd &` in a
    # script) ignores SIGINT, the child would inherit that, and the test's Ctrl-C would do nothing.
    proc = subprocess.Popen(cmd, cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # fmt: skip
    lines: list[str] = []

    def read_stderr():
        for line in proc.stderr:
            lines.append(line)

    threading.Thread(target=read_stderr, daemon=True).start()
    deadline = time.monotonic() + 120
    while not any("Meshcat at" in line for line in lines):
        if proc.poll() is not None or time.monotonic() > deadline:
            time.sleep(0.5)  # the rest of stderr
            state = f"exited with {proc.returncode}" if proc.poll() is not None else "timed out"
            proc.kill()
            proc.wait()
            pytest.fail(f"teleop-drake {state} before 'Meshcat at'; stderr:\n{''.join(lines)}")
        time.sleep(0.1)
    return proc, lines, f"http://localhost:{port}"


def colour_masks(png) -> dict[str, np.ndarray]:
    """Pixels of the scene's colours, with room for shading (calibrated on 1280x800 shots)."""
    px = np.asarray(Image.open(png).convert("RGB")).astype(int)
    r, g, b = px[..., 0], px[..., 1], px[..., 2]
    return {
        "blue": (b > 140) & (b - r > 80) & (b - g > 60),  # lit (56,101,228), shaded (76,100,186)
        "pink": (r > 150) & (r - g > 60) & (b - g > 30) & (r > b),  # (252,133,205), (204,108,165)
        "brown": (r - g >= 20) & (g - b >= 20) & (r > 90) & (r < 230),  # table, ~(185,148,108)
        # Robot: neutral and brighter than the grey blocks (<= ~195); the background gradient
        # is bluish (b - r ~ 10), so not neutral.
        "robot": (px.max(-1) - px.min(-1) <= 4) & (px.min(-1) >= 200),
    }


def extent(indices) -> int:
    return int(indices.max() - indices.min()) if len(indices) else 0


def scene_problems(png) -> list[str]:
    m = colour_masks(png)
    h, w = m["blue"].shape
    problems = []
    if m["blue"].sum() < 100:
        problems.append(f"blue pixels: {m['blue'].sum()} < 100")
    if m["pink"].sum() < 50:
        problems.append(f"pink pixels: {m['pink'].sum()} < 50")
    brown_xs = np.nonzero(m["brown"].any(axis=0))[0]
    if m["brown"].mean() < 0.10 or extent(brown_xs) < 0.5 * w:
        problems.append(f"brown table: {m['brown'].mean():.3f} of the image (< 0.10) or narrow")
    # The robot: a tall white shape (the camera looks past its shoulder). A blank white page
    # would pass this, but not the coloured blocks and the table above.
    below_bar = m["robot"][int(0.08 * h) :]
    rows = np.nonzero(below_bar.any(axis=1))[0]
    if not (below_bar.mean() > 0.03 and extent(rows) > 0.3 * h):
        problems.append(f"robot: {below_bar.mean():.3f} of the image (<= 0.03), "
                        f"{extent(rows)} px tall (<= 30% of the height)")  # fmt: skip
    return problems


def samples(log: pathlib.Path) -> list[dict]:
    lines = log.read_text().splitlines()
    assert json.loads(lines[0])["format"] == "teleop_drake.operator_log"
    return [json.loads(line) for line in lines[1:] if line.endswith("}")]  # skip a partial line


@pytest.mark.slow
@pytest.mark.browser
@pytest.mark.integration  # the CLI end to end
def test_keyboard_session_in_browser(tmp_path, chromium):
    log = tmp_path / "op.jsonl"
    proc, stderr, url = start_session(free_port(), log)
    try:
        with browser.open_page(url, width=1280, height=800, timeout_s=60) as page:
            png = tmp_path / "meshcat.png"
            deadline = time.monotonic() + 40  # meshes take a few seconds with SwiftShader
            while scene_problems(page.screenshot(png)) and time.monotonic() < deadline:
                page.wait(1.0)
            assert not scene_problems(png), (scene_problems(png), png)
            if os.environ.get("TELEOP_SAVE_SCREENSHOT") == "1":
                (REPO / "docs").mkdir(exist_ok=True)
                shutil.copy(png, REPO / "docs" / "screenshot_meshcat.png")

            before = samples(log)
            assert before and all(s["twist"][4] == 0 for s in before)
            page.press_key("KeyW", "w", repeat=15)
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                forward = [s for s in samples(log)[len(before) :] if s["twist"][4] > 0]
                if forward:
                    break
                page.wait(0.2)
            assert forward, f"no twist[4] > 0 after pressing W; stderr:\n{''.join(stderr)}"
            assert forward[0]["t"] > before[-1]["t"]

            # Meshcat's control panel has a button per other condition; clicking one rebuilds
            # the diagram with the blocks where they lie.
            click = """(() => { const b = [...document.querySelectorAll('*')].filter(
                e => e.children.length === 0 && e.textContent.trim() === 'Condition: con');
                if (!b.length) return false; b[0].click(); return true; })()"""
            deadline = time.monotonic() + 10
            while not page.evaluate(click) and time.monotonic() < deadline:
                page.wait(0.5)
            deadline = time.monotonic() + 60
            while not any("condition con;" in line for line in stderr):
                assert time.monotonic() < deadline, "".join(stderr)
                page.wait(0.5)
            assert any("switching to condition con" in line for line in stderr)

        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0, "".join(stderr)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


PERIOD = 0.01


def keyboard_and_page(iframe_url="about:blank", condition="con"):
    """A KeyboardSource and the operator's page taking its keys, showing its input_lost."""
    from pydrake.geometry import Meshcat, MeshcatParams
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from teleop_drake.operators.keyboard import KeyboardSource
    from teleop_drake.viz.operator_page import OperatorPage, show_input_status

    meshcat = Meshcat(MeshcatParams(host="localhost"))  # for the fallback bindings only
    source = KeyboardSource(meshcat, PERIOD, hold_time=0.3)
    page = OperatorPage(iframe_url, browser_input=source.browser_input,
                        controls=source.help_rows(), condition=condition)
    builder = DiagramBuilder()
    builder.AddSystem(source)
    show_input_status(builder, page, source, PERIOD)
    simulator = Simulator(builder.Build())
    return source, page, simulator, source.GetMyContextFromRoot(simulator.get_mutable_context())


def twist_and_lost(source, context):
    return (source.GetOutputPort("twist").Eval(context).copy(),
            source.GetOutputPort("input_lost").Eval(context)[0])


@pytest.mark.browser
@pytest.mark.parametrize("how", ["closed", "hung"])
def test_a_page_that_closes_or_hangs_stops_the_keys_and_says_input_lost(chromium, how):
    """A key held on the page drives; the tab closed (it says so as it goes) or hung (its
    scripts stopped: the heartbeat stops, nothing said): zero twist and "input lost" (on /state,
    which every page polls); the help panel lists the keys."""
    source, page, simulator, context = keyboard_and_page()
    with page, browser.open_page(page.url, width=640, height=400, timeout_s=30) as tab:
        assert "W / S" in tab.evaluate("document.getElementById('help').innerText")
        assert tab.evaluate("document.getElementById('legend').hidden")  # con: no ghost, no ray
        assert browser.advance_until(simulator, lambda: source.browser_input.drain().heard)
        tab.key_down("KeyW", "w")
        assert browser.advance_until(simulator, lambda: twist_and_lost(source, context)[0][4] > 0)
        assert browser.advance_until(simulator, lambda: not page.state()["input_lost"])
        if how == "closed":
            tab.close_tab()
        else:
            tab.pause_scripts()
        assert browser.advance_until(simulator, lambda: twist_and_lost(source, context)[1] == 1.0)
        assert not twist_and_lost(source, context)[0].any()
        assert browser.advance_until(simulator, lambda: page.state()["input_lost"])
        if how == "hung":  # going on, it reports again (W still held): the keys drive again
            tab.resume_scripts()
            assert browser.advance_until(simulator, lambda: twist_and_lost(source, context)[0][4] > 0)


@pytest.mark.slow
@pytest.mark.browser
def test_a_drag_in_the_view_orbits_its_camera_and_the_keys_stay_on_the_page(chromium):
    """Meshcat (another origin) takes the keyboard focus when clicked; the page takes it back,
    the drag still orbits Meshcat's camera, and the next key reaches the page, not Meshcat."""
    source, page, simulator, context = keyboard_and_page()
    meshcat = source._meshcats[0]
    page.workspace_url = meshcat.web_url() + "/?tracked_camera=on"  # Meshcat reports its camera
    with page, browser.open_page(page.url, width=640, height=400, timeout_s=30) as tab:
        deadline = time.monotonic() + 30
        while meshcat.GetNumActiveConnections() == 0:
            assert time.monotonic() < deadline, "the Meshcat view never connected"
            tab.wait(0.2)
        tab.wait(1.0)  # the view's first frames
        before = meshcat.GetTrackedCameraPose()
        tab.drag((480, 100), (600, 130))  # clear of the help panel (bottom left)
        deadline = time.monotonic() + 10
        while True:
            after = meshcat.GetTrackedCameraPose()
            if after is not None and (before is None or not after.IsExactlyEqualTo(before)):
                break
            assert time.monotonic() < deadline, "the drag did not orbit Meshcat's camera"
            tab.wait(0.1)
        assert tab.evaluate("document.activeElement === document.body && document.hasFocus()")
        tab.key_down("KeyA", "a")
        assert browser.advance_until(simulator, lambda: twist_and_lost(source, context)[0][3] < 0)
        tab.key_up("KeyA", "a")
        assert browser.advance_until(simulator, lambda: not twist_and_lost(source, context)[0].any())
        assert meshcat.GetButtonClicks("left (A)") == 0  # Meshcat never saw the key


def gripper_speeds(rows):
    """[(t, speed)] over each step of `rows` [(t, p_WG, twist, input_lost)]."""
    return [(t1, float(np.linalg.norm(p1 - p0) / (t1 - t0)))
            for (t0, p0, *_), (t1, p1, *_) in zip(rows, rows[1:])]


@pytest.mark.slow
@pytest.mark.browser
@pytest.mark.integration  # the whole diagram, driven from the page
def test_a_key_held_on_the_page_drives_steadily_and_stops_when_released(
        chromium, scenario, settled_blocks_config1):
    """W held on the operator's page (the one `run` prints) for 1 s, with the OS's auto-repeat
    after 660 ms as X11 sends it, then released: the operator's twist holds through the repeat
    delay (wherever the page was heard), is zero at the first tick after the keyup, and the
    gripper comes to rest (below 5 mm/s) within 0.1 s of it: the servo's stop on release.
    Then the shortest tap moves the gripper a few millimetres, not Meshcat's 5.8 cm.
    Simulated time throughout: this machine may run the diagram well below real time; the keys
    are sent between simulation steps, at known simulated times."""
    from pydrake.geometry import Meshcat, MeshcatParams

    from teleop_drake.diagram import build_teleop
    from teleop_drake.operators.browser_input import BrowserInput
    from teleop_drake.operators.keyboard import KeyboardSource

    blocks = settled_blocks_config1
    meshcat = Meshcat(MeshcatParams(host="localhost"))
    class PageInput(BrowserInput):
        """The page's input stamped in simulated time, remembering when (wall clock) the page
        last reported."""

        reported_at = -math.inf

        def report(self, payload):
            super().report(payload)
            self.reported_at = time.monotonic()

    # A loaded machine runs the diagram well below real time, and the page is another process:
    # the page's reports are stamped in simulated time, and each step waits until the page has
    # reported lately, so the page and the simulation keep pace as they would at real time (on
    # the wall clock its heartbeat would often count as silence and stop the arm mid-hold; the
    # silence tests measure that).
    now = [0.0]
    page_input = PageInput(clock=lambda: now[0])
    teleop = build_teleop(scenario, blocks, lambda s, m: KeyboardSource(
        m, s.control.period, hold_time=s.input.keyboard_hold_time, browser_input=page_input),
        meshcat)
    source, page = teleop.source, teleop.page
    try:
        simulator = teleop.create_simulator()
        simulator.set_target_realtime_rate(1.0)
        context = simulator.get_context()
        source_context = source.GetMyContextFromRoot(context)
        rows = []

        def run_until(t_end, each=lambda t: None):
            while context.get_time() < t_end - 1e-9:
                deadline = time.monotonic() + 30
                while (page_input.reported_at > -math.inf  # once it has reported at all
                       and time.monotonic() - page_input.reported_at > 0.05):
                    assert time.monotonic() < deadline, "the page stopped reporting"
                    time.sleep(0.005)
                simulator.AdvanceTo(context.get_time() + PERIOD)
                t = now[0] = context.get_time()
                rows.append((t, teleop.X_WG(context).translation().copy(),
                             source.GetOutputPort("twist").Eval(source_context).copy(),
                             source.GetOutputPort("input_lost").Eval(source_context)[0]))
                each(t)

        with browser.open_page(page.url, width=480, height=320, timeout_s=60) as tab:
            deadline = time.monotonic() + 60
            while not source.browser_input.drain().heard:
                assert time.monotonic() < deadline, "the page never reported"
                run_until(context.get_time() + 0.05)
            run_until(context.get_time() + 0.3)
            t_down = context.get_time()
            tab.key_down("KeyW", "w")

            def auto_repeat(t):
                if t - t_down > 0.66:
                    tab.key_down("KeyW", "w", auto_repeat=True)

            run_until(t_down + 1.0, auto_repeat)
            t_up = context.get_time()
            tab.key_up("KeyW", "w")
            # The page reports the keyup in a POST from another process: hold the simulation
            # until it has arrived (at real time, within a tick), so the keyup has its time in
            # the log.
            deadline = time.monotonic() + 30
            while "KeyW" in source.browser_input.drain().keys:
                assert time.monotonic() < deadline, "the page never reported the keyup"
                tab.wait(0.005)
            run_until(t_up + 0.8)
            tap_from = teleop.X_WG(context).translation().copy()
            tab.press_key("KeyW", "w")  # the shortest tap: down and up at once
            run_until(context.get_time() + 0.8)
            tap = float(np.linalg.norm(teleop.X_WG(context).translation() - tap_from))

        held = [(t, twist, lost) for t, _, twist, lost in rows if t_down + 0.1 < t <= t_up]
        heard = [twist[4] for _, twist, lost in held if not lost]
        assert heard and min(heard) > 0, "the twist dropped while W was held and the page heard"
        t_zero = next(t for t, _, twist, _ in rows if t > t_up and not twist.any())
        assert t_zero - t_up <= 0.1, f"the twist went to zero {t_zero - t_up:.3f} s after the keyup"
        speeds = gripper_speeds([row for row in rows if row[0] <= t_up + 0.8])  # before the tap
        assert max(v for t, v in speeds if t_down < t <= t_up) > 0.05  # W drove the gripper
        # The last step at 5 mm/s or more after the keyup (none: the input was lost at the end of
        # the hold and the arm had stopped already).
        t_moving = max((t for t, v in speeds if t > t_up and v >= 0.005), default=t_up)
        settle = t_moving + PERIOD - t_up
        lost_ticks = sum(1 for *_, lost in held if lost)
        print(f"keyup -> twist zero: {t_zero - t_up:.3f} s; keyup -> gripper below 5 mm/s: "
              f"{settle:.3f} s (simulated); ticks of the hold with the input lost "
              f"(the page's heartbeat late): {lost_ticks} of {len(held)}; the shortest tap moved "
              f"{1000 * tap:.1f} mm; "
              f"real-time rate {simulator.get_actual_realtime_rate():.2f}")
        # Issue #12: below 5 mm/s within 0.1 s of the keyup (the stop on release: 0.06 s, the
        # goal's lead and the filter's lag carried it 0.12 to 0.19 s before).
        assert settle < 0.1, f"the gripper still moved at 5 mm/s {settle:.2f} s after the keyup"
        # Meshcat's bindings: 5.8 cm. The tap's keydown and keyup reach the server as two POSTs, so
        # how many ticks lie between them depends on the page's latency on this machine (1 mm on
        # a quiet machine, 7 mm seen in a loaded full run): the bound keeps it far below 5.8 cm.
        assert 0 < tap < 0.02
    finally:
        page.stop()
