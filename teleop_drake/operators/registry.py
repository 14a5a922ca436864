"""The one table of operators: what `--input SPEC` names, and the source factory that builds it.

Every command (run, study), the synthetic study and the tests choose operators here, so a spec
means the same everywhere: ``auto`` (the SpaceMouse if present, else the keyboard, or the scripted
demo when headless), ``spacemouse``, ``keyboard``, ``gamepad`` (read by the operator's page),
``scripted``, ``scripted:stack``, ``synthetic[:SKILL]`` and ``replay:FILE``.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass

from teleop_drake.errors import UsageError


@dataclass(frozen=True)
class InputChoice:
    """A chosen operator. `device` is an opened SpaceMouse (kind "spacemouse"), or None for a
    reader that opens it itself."""

    kind: str  # "spacemouse", "keyboard", "gamepad", "scripted", "scripted:stack", "synthetic", "replay"
    replay_path: str | None = None
    skill: str = "intermediate"  # the synthetic operator's
    device: object = None

    def without_device(self) -> InputChoice:
        """This choice once a finished run's reader has closed the SpaceMouse: the next reader
        opens it again."""
        return dataclasses.replace(self, device=None)


def choose_input(spec: str, headless: bool) -> InputChoice:
    """The operator `spec` names (see the module docstring); opens the SpaceMouse when it is
    chosen. Raises UsageError naming the valid specs, or why the device cannot be used."""
    from teleop_drake.operators.spacemouse import SpaceMouseUnavailableError, open_spacemouse

    if spec.startswith("replay:"):
        return InputChoice("replay", replay_path=spec.split(":", 1)[1])
    if spec == "synthetic" or spec.startswith("synthetic:"):
        from teleop_drake.operators.person import parse_skill

        skill = spec.split(":", 1)[1] if ":" in spec else "intermediate"
        try:
            parse_skill(skill)
        except ValueError as e:
            raise UsageError(f"{e}.") from None
        return InputChoice("synthetic", skill=skill)
    if spec in ("scripted", "scripted:stack", "keyboard", "gamepad"):
        if spec in ("keyboard", "gamepad") and headless:
            raise UsageError(f"--input {spec} needs the browser; drop --headless, or use "
                             "--input scripted or --input replay:FILE.")
        return InputChoice(spec)
    if spec == "spacemouse":
        try:
            return InputChoice("spacemouse", device=open_spacemouse())
        except SpaceMouseUnavailableError as e:
            raise UsageError(str(e)) from None
    if spec == "auto":
        try:
            device = open_spacemouse()
            print("teleop-drake: input: SpaceMouse found.", file=sys.stderr)
            return InputChoice("spacemouse", device=device)
        except SpaceMouseUnavailableError:
            fallback = "scripted" if headless else "keyboard"
            print(f"teleop-drake: input: no SpaceMouse found, using the {fallback}.",
                  file=sys.stderr)
            return InputChoice(fallback)
    raise UsageError(
        f"unknown --input '{spec}'; use auto, spacemouse, keyboard, gamepad, scripted, scripted:stack, "
        "synthetic[:SKILL[,FIELD=VALUE...]] or replay:FILE."
    )


def make_source_factory(choice: InputChoice, blocks=None, seed: int = 0, practice: int = 0):
    """The SourceFactory (scenario, meshcat) -> operator source for `choice`. `scripted:stack` and
    `synthetic` work from `blocks` (the settled clutter) and the scenario's condition; `seed` is
    the synthetic operator's, `practice` the number of trials it has done before in its session.
    A replay file is read now, so a bad one fails before anything is built (UsageError)."""
    from teleop_drake.operators.browser_input import BrowserInput
    from teleop_drake.operators.gamepad import DEAD_BAND, GamepadSource
    from teleop_drake.operators.keyboard import KeyboardSource
    from teleop_drake.operators.replay import OperatorLogError, ReplaySource
    from teleop_drake.operators.scripted import ScriptedSource, demo_script
    from teleop_drake.operators.spacemouse import SpaceMouseReader, SpaceMouseSource

    if choice.kind == "replay":
        try:
            ReplaySource(choice.replay_path)
        except OperatorLogError as e:
            raise UsageError(str(e)) from None

    def factory(scenario, meshcat):
        period = scenario.control.period
        i = scenario.input
        if choice.kind == "scripted":
            return ScriptedSource(demo_script, period)
        if choice.kind == "synthetic":
            from teleop_drake.operators.synthetic import make_synthetic_factory

            return make_synthetic_factory(blocks, scenario.assist.condition, choice.skill, seed,
                                          practice)(scenario, meshcat)
        if choice.kind == "scripted:stack":
            from teleop_drake.operators.scripted_stack import stack_script

            script, _ = stack_script(scenario, blocks, scenario.assist.condition)
            return ScriptedSource(script, period, closed_loop=True)
        if choice.kind == "replay":
            return ReplaySource(choice.replay_path, period)
        if choice.kind == "keyboard":
            return KeyboardSource(meshcat, period, hold_time=i.keyboard_hold_time)
        if choice.kind == "gamepad":  # sticks rarely rest at 0: never a smaller dead band
            return GamepadSource(BrowserInput(), period, max(i.dead_band, DEAD_BAND),
                                 i.linear_sensitivity, i.angular_sensitivity)
        reader = SpaceMouseReader(poll_period=i.spacemouse_poll_period).start(choice.device)
        return SpaceMouseSource(
            reader, period, i.dead_band, i.linear_sensitivity, i.angular_sensitivity
        )

    return factory
