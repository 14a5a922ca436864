"""`teleop-drake run`: drive the Panda through the clutter, in Meshcat or headless.

`run_teleop` is the whole command: one operator (`operators.registry`), the settled clutter, and
then a headless run timed against the simulated clock, a study trial with its log
(`log_dir`), or an interactive session in real time whose "Condition" buttons switch the
assistance, the blocks staying where they are. Meshcat helpers shared with `study` live here too.
"""

from __future__ import annotations

import gc
import socket
import sys
import time
from pathlib import Path

from teleop_drake.errors import UsageError
from teleop_drake.operators.registry import InputChoice, choose_input, make_source_factory
from teleop_drake.scenario import CONDITIONS, Scenario


def run_teleop(scenario: Scenario, *, config: str = "1", seed: int | None = None,
               input_spec: str = "auto", headless: bool = False, duration: float | None = None,
               port: int | None = None, views: str = "one", record: str | None = None,
               log_dir: str | None = None, participant: str = "none") -> int:
    """Runs the teleop diagram of `scenario` on clutter `config` (`seed` for "random") with the
    operator `input_spec` names; returns the exit status. `scenario` is not changed (a condition
    switch makes a new one). Raises UsageError for options that do not fit together, an unusable operator
    or a busy port (checked before anything slow: settling the clutter, compiling the kernels)."""
    from teleop_drake.diagram import make_blocks

    if duration is not None and duration <= 0:
        raise UsageError("--duration must be a positive number of seconds.")
    if headless and duration is None:
        raise UsageError("--headless needs --duration SECONDS.")
    port = None if headless else session_port(scenario, port, views)
    choice = choose_input(input_spec, headless)
    # The "Condition" buttons of an interactive session can switch to an assisted condition.
    if scenario.assist.condition != "con" or (not headless and log_dir is None):
        load_collision_kernels(scenario)
    blocks = make_blocks(scenario, config, seed)
    factory = make_source_factory(choice, blocks)
    meshcats = (None, None) if headless else start_views(scenario.meshcat.host, port, views)
    if log_dir is not None:
        from teleop_drake.study.runtime.trial import TrialSpec

        spec = TrialSpec(scenario.assist.condition, config, seed, str(participant), trial="run",
                         time_limit=duration or 420.0)
        return run_logged_trial(scenario, spec, factory, log_dir, meshcats, blocks, choice)
    if headless:
        return run_headless(scenario, blocks, factory, duration, record)
    return run_conditions(scenario, blocks, choice, factory, meshcats, duration, record)


def run_headless(scenario: Scenario, blocks, factory, duration: float, record: str | None) -> int:
    """As fast as possible for `duration` simulated seconds; prints the real-time rate."""
    from teleop_drake.diagram import build_teleop

    teleop = build_teleop(scenario, blocks, factory, None, record_path=record)
    simulator = teleop.create_simulator()
    try:
        start = time.perf_counter()
        teleop.advance_to(simulator, duration)
        wall = time.perf_counter() - start
    finally:
        close_source(teleop)
    print(f"real_time_rate={duration / wall:.3f} sim_seconds={duration:.3f}")
    return 0


def run_conditions(scenario: Scenario, blocks, choice: InputChoice, factory, meshcats,
                   duration: float | None, record: str | None,
                   make_factory=make_source_factory) -> int:
    """The interactive session: real time until stopped, rebuilding the diagram whenever a
    "Condition: X" button switches the assistance (the blocks stay where they are; the robot starts
    again from its home posture; each condition's recorded input goes to its own file). `factory`
    makes the first condition's operator, `make_factory(choice, blocks)` the next ones'."""
    from teleop_drake.diagram import build_teleop

    meshcat, wrist = meshcats
    record_path = record
    while True:
        teleop = build_teleop(scenario, blocks, factory, meshcat, record_path=record_path,
                              wrist_meshcat=wrist)
        simulator = teleop.create_simulator()
        try:
            switch_to = run_interactive(teleop, simulator, duration, choice.kind)
        finally:
            if close_source(teleop):
                choice = choice.without_device()
        if switch_to is None:
            return 0
        blocks = current_blocks(teleop, simulator)
        scenario = scenario.with_assist(condition=switch_to)
        if record is not None:  # each condition's input in its own file, none overwritten
            record_path = Path(record).with_suffix(f".{switch_to}{Path(record).suffix}")
        print(f"teleop-drake: switching to condition {switch_to}"
              f"{'' if record_path is None else f' (recording to {record_path})'}.",
              file=sys.stderr)
        clear_views(meshcats)
        factory = make_factory(choice, blocks)
        gc.collect()  # the old diagram, on the main thread (Drake objects die where made)


def run_interactive(teleop, simulator, duration: float | None, input_kind: str) -> str | None:
    """Runs in real time until stopped (returns None) or until a "Condition: X" button asks for
    another condition (returns X)."""
    meshcat = teleop.meshcat
    meshcat.AddButton("Stop session", "Escape")
    current = teleop.scenario.assist.condition
    switches = {f"Condition: {c}": c for c in CONDITIONS if c != current}
    for name in switches:
        meshcat.AddButton(name)
    announce(teleop, input_kind)
    print(f"teleop-drake: condition {current}; Ctrl-C or the 'Stop session' button ends the "
          "session, the 'Condition' buttons switch.", file=sys.stderr)
    simulator.set_target_realtime_rate(1.0)
    context = simulator.get_context()
    switch_to = None
    while meshcat.GetButtonClicks("Stop session") == 0 and switch_to is None:
        if duration is not None and context.get_time() >= duration:
            break
        teleop.advance_to(simulator, context.get_time() + 0.1)
        switch_to = next((c for name, c in switches.items() if meshcat.GetButtonClicks(name)), None)
    rate = simulator.get_actual_realtime_rate()
    print(f"teleop-drake: {'condition' if switch_to else 'session'} ended at "
          f"t={context.get_time():.1f} s (real-time rate {rate:.2f}).", file=sys.stderr)
    return switch_to


def run_logged_trial(scenario: Scenario, spec, factory, log_dir, meshcats, blocks,
                     choice: InputChoice) -> int:
    """One study trial; prints where its log is and how it ended."""
    from teleop_drake.study.runtime.trial import run_trial

    meshcat = meshcats[0]
    stop = None
    if meshcat is not None:
        meshcat.AddButton("Stop trial", "Escape")
        stop = lambda: meshcat.GetButtonClicks("Stop trial") > 0  # noqa: E731
    result = run_trial(scenario, spec, factory, log_dir, meshcats, blocks,
                       realtime_rate=0.0 if meshcat is None else 1.0, stop_requested=stop,
                       on_ready=lambda teleop: announce(teleop, choice.kind))
    print(f"trial_log={result.path} success={'true' if result.success else 'false'} "
          f"sim_seconds={result.duration:.2f} events={len(result.events)}")
    return 0


def close_source(teleop) -> bool:
    """Stops the SpaceMouse reader (which closes the device) and the two-view page; returns
    whether there was a reader, so that the next diagram's opens the device again."""
    reader = getattr(teleop.source, "reader", None)
    if reader is not None:
        reader.stop()
    if teleop.page is not None:
        teleop.page.stop()
    return reader is not None


def current_blocks(teleop, simulator):
    """The blocks at their poses in the simulation now."""
    from teleop_drake.clutter import BlockSpec

    plant = teleop.plant
    context = plant.GetMyContextFromRoot(simulator.get_context())
    return [BlockSpec(b.name, b.color, b.size, plant.EvalBodyPoseInWorld(context, body))
            for b, body in zip(teleop.scene.blocks, teleop.scene.block_bodies)]


def session_ports(port: int, views: str, questionnaires: bool = False) -> dict[int, str]:
    """What a session started on `port` listens on: {port: what listens there}. The wrist view, the
    operator's page (the two-view page with two views) and the questionnaire page take the ports
    after the workspace view's."""
    ports = {port: "the workspace view (Meshcat)"}
    if views == "two":
        ports[port + 1] = "the wrist view (Meshcat, --port + 1)"
        ports[port + 2] = "the two-view page (--port + 2)"
    else:
        ports[port + 2] = "the operator's page (--port + 2)"
    if questionnaires:
        ports[port + 3] = "the questionnaire page (--port + 3)"
    return ports


def port_is_free(host: str, port: int) -> bool:
    """Whether a server can listen on (host, port) now; with SO_REUSEADDR, as Meshcat and the pages
    bind, so that a port left in TIME_WAIT by a session just ended counts as free."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(("" if host == "*" else host, port))
        except OSError:
            return False
    return True


def session_port(scenario: Scenario, port: int | None, views: str, questionnaires: bool = False) -> int:
    """The first port of a session (`port`, default the scenario's), once every port it needs
    (`session_ports`) is checked free; UsageError naming a busy one, what wanted it, and a --port
    whose ports are all free."""
    port = scenario.meshcat.port if port is None else port
    wanted = session_ports(port, views, questionnaires)
    top = 65535 - (max(wanted) - port)
    if not 1024 <= port <= top:
        raise UsageError(f"--port must be in [1024, {top}] (this session listens on "
                         f"{offsets_text(wanted, port)}), got {port}.")
    for p, what in wanted.items():
        if not port_is_free(scenario.meshcat.host, p):
            raise UsageError(busy_port_message(scenario.meshcat.host, port, p, what, wanted))
    return port


def offsets_text(wanted: dict[int, str], port: int) -> str:
    """E.g. "P, P+1 and P+2" for the ports `wanted` of a session on `port`."""
    names = ["P" if p == port else f"P+{p - port}" for p in sorted(wanted)]
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} and {names[-1]}"


def busy_port_message(host: str, port: int, busy: int, what: str, wanted: dict[int, str]) -> str:
    """Names the busy port and what wanted it, and suggests the next --port P whose ports are all
    free (for --views two, P and P+1 and the page's port; trying P+1 after a busy P+1 would not
    help)."""
    offsets = [p - port for p in wanted]
    free = next((q for q in range(port + 1, min(port + 200, 65536 - max(offsets)))
                 if all(port_is_free(host, q + k) for k in offsets)), None)
    fix = ("pass another --port P" if free is None else f"pass --port {free}")
    return (f"port {busy}, which {what} needs, is busy (another session or server may be using "
            f"it). Stop that, or {fix} (with --port P this session listens on "
            f"{offsets_text(wanted, port)}; all must be free).")


def start_views(host: str, port: int, views: str):
    """(workspace Meshcat, wrist Meshcat or None) on `port` and the next one (`session_port`
    checked that they are free)."""
    wanted = session_ports(port, views)
    meshcat = start_meshcat(host, port, what=wanted[port], wanted=wanted)
    if views == "one":
        return meshcat, None
    return meshcat, start_meshcat(host, port + 1, stats=False, what=wanted[port + 1], wanted=wanted)


def start_meshcat(host: str, port: int, stats: bool = True, what: str = "Meshcat",
                  wanted: dict[int, str] | None = None):
    """A Meshcat on `port`; UsageError naming the port, `what` wanted it, and a free --port when
    it is taken (`wanted`: all the ports of the session, {port: what} by default)."""
    from pydrake.geometry import Meshcat, MeshcatParams

    try:
        return Meshcat(MeshcatParams(host=host, port=port, show_stats_plot=stats))
    except RuntimeError:
        wanted = wanted or {port: what}
        raise UsageError(busy_port_message(host, min(wanted), port, what, wanted)) from None


def load_collision_kernels(scenario: Scenario) -> None:
    """Loads the Warp collision kernels on the scenario's device now, compiling them when Warp's
    kernel cache is cold (seconds: otherwise the first assist update, with the page up, would
    freeze the simulation that long). UsageError for device "cuda" where Warp finds no CUDA
    device."""
    import warp as wp

    from teleop_drake.assist.collision import make_collision_filter

    if scenario.assist.device == "cuda" and wp.get_cuda_device_count() == 0:
        raise UsageError("--device cuda (or assist.device: cuda) needs a CUDA GPU, and Warp finds "
                         "none here; pass --device cpu, or auto to use a GPU when there is one.")
    print("teleop-drake: compiling the collision kernels (first run only)…", file=sys.stderr,
          flush=True)
    make_collision_filter(scenario.assist.device).load_kernels()


def clear_views(meshcats) -> None:
    """Empties the views for the next diagram: its scene and its buttons."""
    for m in meshcats:
        if m is not None:
            m.Delete()
            m.DeleteAddedControls()


def announce(teleop, input_kind: str) -> None:
    """Where to point the browser (the operator's page, of one view or two), and the controls."""
    if teleop.meshcat is None:
        return
    views = "two views" if teleop.page.wrist_url else "the view"
    print(f"teleop-drake: {views} at {teleop.page.url} — open it in a browser (keys, gamepad, "
          f"help); Meshcat at {teleop.meshcat.web_url()} takes its own key presses only.",
          file=sys.stderr)
    if input_kind == "keyboard":
        print("teleop-drake: keyboard, on that page: W/S A/D R/F move, I/K U/O J/L rotate, "
              "G gripper, Space assist (hold), V view, H home; a key drives while held.",
              file=sys.stderr)
    if input_kind == "gamepad":
        print("teleop-drake: gamepad, on that page (press one of its buttons first): sticks, "
              "triggers and bumpers move, A gripper, B assist (hold), X/Y view, Start/Back home.",
              file=sys.stderr)
