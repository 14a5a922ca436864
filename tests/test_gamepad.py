"""`--input gamepad`: the standard mapping from a pad to the twist and buttons, the dead band, the
page's reports (`BrowserInput`) and their silence, and in Chromium a pad injected in place of
the Gamepad API read by the operator's page."""

import json
import math
import urllib.error
import urllib.request

import browser
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from teleop_drake.messages import NUM_BUTTONS, Button
from teleop_drake.operators.base import SILENCE_TIMEOUT
from teleop_drake.operators.browser_input import BrowserInput, Gamepad
from teleop_drake.operators.gamepad import DEAD_BAND, GamepadSource, gamepad_sample
from teleop_drake.viz.operator_page import OperatorPage, show_input_status

PERIOD = 0.01
REST = {"axes": [0.0] * 4, "buttons": [0.0] * 17, "mapping": "standard"}


def pad(axes=(), buttons=None, **pressed) -> dict:
    """A standard-mapping pad at rest but for `axes` {index: value} and `buttons` {index: value}."""
    state = json.loads(json.dumps(REST))
    for i, v in dict(axes).items():
        state["axes"][i] = v
    for i, v in (buttons or {}).items():
        state["buttons"][i] = v
    return state


def scaled(v):  # the dead band, rescaled so the output is continuous
    return math.copysign(max(abs(v) - DEAD_BAND, 0.0) / (1 - DEAD_BAND), v)


# (pad, expected twist [wx, wy, wz, vx, vy, vz], expected buttons held)
CASES = [
    (pad({0: 1.0}), [0, 0, 0, 1, 0, 0], []),  # left stick right: move right
    (pad({1: -1.0}), [0, 0, 0, 0, 1, 0], []),  # left stick forward (its y is +1 pulled back)
    (pad({1: 0.6}), [0, 0, 0, 0, scaled(-0.6), 0], []),
    (pad(buttons={7: 1.0}), [0, 0, 0, 0, 0, 1], []),  # right trigger: up
    (pad(buttons={6: 0.6}), [0, 0, 0, 0, 0, scaled(-0.6)], []),  # left trigger: down
    (pad({2: 0.5}), [0, 0, scaled(-0.5), 0, 0, 0], []),  # right stick right: yaw right
    (pad({3: -1.0}), [1, 0, 0, 0, 0, 0], []),  # right stick forward: pitch down
    (pad(buttons={5: 1.0}), [0, 1, 0, 0, 0, 0], []),  # right bumper: roll right
    (pad(buttons={4: 1.0}), [0, -1, 0, 0, 0, 0], []),
    (pad({0: 0.1, 1: -0.14, 2: 0.12, 3: 0.05}), [0] * 6, []),  # a drifting pad: dead band
    (pad(buttons={0: 1.0}), [0] * 6, [Button.GRIPPER]),  # A
    (pad(buttons={1: 1.0}), [0] * 6, [Button.ASSIST]),  # B, held
    (pad(buttons={2: 1.0}), [0] * 6, [Button.VIEW]),  # X
    (pad(buttons={3: 1.0}), [0] * 6, [Button.VIEW]),  # Y
    (pad(buttons={9: 1.0}), [0] * 6, [Button.HOME]),  # Start
    (pad(buttons={8: 1.0}), [0] * 6, [Button.HOME]),  # Back
]


def expected_buttons(held) -> list[float]:
    out = [0.0] * NUM_BUTTONS
    for b in held:
        out[b] = 1.0
    return out


class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def source_diagram(source, page=None):
    builder = DiagramBuilder()
    builder.AddSystem(source)
    if page is not None:
        show_input_status(builder, page, source, PERIOD)
    simulator = Simulator(builder.Build())
    return simulator, source.GetMyContextFromRoot(simulator.get_mutable_context())


def outputs(source, context):
    return (source.GetOutputPort("twist").Eval(context).copy(),
            source.GetOutputPort("buttons").Eval(context).copy(),
            source.GetOutputPort("input_lost").Eval(context)[0])


def test_standard_mapping_without_the_dead_band():
    twist, buttons = gamepad_sample(Gamepad((0.3, -0.4, 0.5, -0.6), (0,) * 4 + (1, 0, 0.2, 0.7)))
    np.testing.assert_allclose(twist, [0.6, -1.0, -0.5, 0.3, 0.4, 0.5])
    assert not buttons.any()
    twist, buttons = gamepad_sample(Gamepad((), ()))  # a pad without axes or buttons: at rest
    assert not twist.any() and not buttons.any()


@pytest.mark.parametrize("state, twist, held", CASES)
def test_gamepad_source_maps_the_standard_pad(state, twist, held):
    clock = FakeClock()
    source = GamepadSource(BrowserInput(clock), PERIOD)
    simulator, context = source_diagram(source)
    source.browser_input.report({"keys": [], "gamepad": state, "visible": True})
    simulator.AdvanceTo(PERIOD / 2)
    got_twist, got_buttons, lost = outputs(source, context)
    np.testing.assert_allclose(got_twist, twist, atol=1e-12)
    np.testing.assert_array_equal(got_buttons, expected_buttons(held))
    assert lost == 0.0


def test_gamepad_is_lost_without_a_pad_or_reports_and_back_with_them():
    clock = FakeClock()
    source = GamepadSource(BrowserInput(clock), PERIOD)
    simulator, context = source_diagram(source)
    simulator.AdvanceTo(0.05)
    assert outputs(source, context)[2] == 1.0  # no page yet
    source.browser_input.report({"keys": [], "gamepad": None})
    simulator.AdvanceTo(0.1)
    assert outputs(source, context)[2] == 1.0  # a page, but no pad on it
    source.browser_input.report({"gamepad": pad({1: -1.0})})
    simulator.AdvanceTo(0.15)
    twist, _, lost = outputs(source, context)
    assert twist[4] == 1.0 and lost == 0.0
    clock.now += SILENCE_TIMEOUT  # the page goes quiet (its tab closed, say)
    simulator.AdvanceTo(0.2)
    twist, _, lost = outputs(source, context)
    assert not twist.any() and lost == 1.0
    source.browser_input.report({"gamepad": pad({1: -1.0})})
    simulator.AdvanceTo(0.25)
    assert outputs(source, context)[0][4] == 1.0
    source.browser_input.report({"gamepad": pad({1: -1.0}), "visible": False})  # hidden
    simulator.AdvanceTo(0.3)
    twist, _, lost = outputs(source, context)
    assert not twist.any() and lost == 1.0


def test_a_button_tapped_between_two_ticks_is_not_lost():
    source_input = BrowserInput(FakeClock())
    source_input.report({"gamepad": pad(buttons={0: 1.0})})
    source_input.report({"gamepad": pad()})  # released before the next drain
    assert source_input.drain().gamepad.buttons[0] == 1.0
    assert source_input.drain().gamepad.buttons[0] == 0.0  # reported once


def test_page_rejects_malformed_input_reports():
    page = OperatorPage("about:blank", browser_input=BrowserInput())
    with page:
        for body in ({"keys": "KeyW"}, {"keys": [1]}, {"gamepad": {"axes": ["x"]}},
                     {"gamepad": {"axes": [float("nan")]}}, {"visible": "yes"},
                     {"keys": ["K"] * 100}):
            request = urllib.request.Request(page.url + "input", method="POST",
                                             data=json.dumps(body).encode())
            with pytest.raises(urllib.error.HTTPError) as e:
                urllib.request.urlopen(request, timeout=5)
            assert e.value.code == 400 and "bad input report" in e.value.read().decode()
    assert page.browser_input.drain().heard is False  # none of them counted


# A gamepad in place of the browser's Gamepad API: `window.testPad` (null: none connected).
INJECT_PAD = """
window.testPad = null;
Object.defineProperty(navigator, "getGamepads", {value: () => window.testPad === null ? [null] : [{
  connected: true, id: "test pad", mapping: window.testPad.mapping, axes: window.testPad.axes,
  buttons: window.testPad.buttons.map(v => ({value: v, pressed: v > 0.5, touched: v > 0}))}]});
"""


@pytest.mark.browser
def test_gamepad_in_chromium(chromium):
    source = GamepadSource(BrowserInput(), PERIOD)
    page = OperatorPage("about:blank", browser_input=source.browser_input,
                        controls=source.help_rows(), condition="exp")
    simulator, context = source_diagram(source, page)
    with page, browser.open_page(page.url, width=800, height=500, timeout_s=30,
                                 init_script=INJECT_PAD) as tab:
        assert browser.advance_until(simulator, lambda: page.state()["input_lost"])  # no pad yet...
        assert browser.advance_until(simulator, lambda: tab.evaluate(
            "document.body.classList.contains('lost')"))  # ...and the page says so
        assert "input lost" in tab.evaluate("document.getElementById('lost').innerText")
        help_text = tab.evaluate("document.getElementById('help').innerText")
        assert "B, hold" in help_text and "Start or Back" in help_text
        assert "violet ray" in help_text and "Condition exp" in help_text
        for state, twist, held in CASES:
            tab.evaluate(f"window.testPad = {json.dumps(state)}; 0")

            def shows(twist=twist, held=held):
                got_twist, got_buttons, lost = outputs(source, context)
                return (lost == 0.0 and np.allclose(got_twist, twist, atol=1e-9)
                        and np.array_equal(got_buttons, expected_buttons(held)))

            assert browser.advance_until(simulator, shows), (state, outputs(source, context))
        assert browser.advance_until(simulator, lambda: not tab.evaluate(
            "document.body.classList.contains('lost')"))
        tab.evaluate("window.testPad = null; 0")  # unplugged
        assert browser.advance_until(simulator, lambda: outputs(source, context)[2] == 1.0)
        assert not outputs(source, context)[0].any()


def test_input_gamepad_is_chosen_and_built_with_its_dead_band(scenario):
    from teleop_drake.errors import UsageError
    from teleop_drake.operators.registry import choose_input, make_source_factory

    with pytest.raises(UsageError, match="--input gamepad needs the browser"):
        choose_input("gamepad", headless=True)
    choice = choose_input("gamepad", headless=False)
    source = make_source_factory(choice)(scenario, None)
    assert isinstance(source, GamepadSource) and source.browser_input is not None
    assert dict(source.help_rows())["B, hold"].startswith("assist")
    simulator, context = source_diagram(source)
    source.browser_input.report({"gamepad": pad({0: 0.14, 1: -0.5})})  # the scenario's 0.08 < 0.14
    simulator.AdvanceTo(PERIOD / 2)
    np.testing.assert_allclose(outputs(source, context)[0], [0, 0, 0, 0, scaled(0.5), 0])
