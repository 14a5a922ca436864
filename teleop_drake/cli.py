"""The `teleop-drake` command line."""

from __future__ import annotations

import argparse
import gc
import logging
import sys
import time
from dataclasses import dataclass

import numpy as np

from teleop_drake.scenario import CLUTTER_CONFIGS, CONDITIONS, ScenarioError, load_scenario

log = logging.getLogger("teleop_drake")


class UsageError(RuntimeError):
    """A problem the user can fix; printed as one line, exit status 2."""


DELEGATED = {"simstudy": "teleop_drake.study.runtime.simstudy",
             "analyze": "teleop_drake.study.analysis.report"}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if argv and argv[0] in DELEGATED:
        return _run(lambda: _delegate(DELEGATED[argv[0]], argv[1:]))
    parser = make_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return 2
    return _run(lambda: args.func(args))


def _run(command) -> int:
    try:
        return command()
    except (UsageError, ScenarioError) as e:
        print(f"teleop-drake: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nteleop-drake: stopped.", file=sys.stderr)
        return 0


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="teleop-drake", description=__doc__)
    commands = parser.add_subparsers(title="commands")
    run = commands.add_parser("run", help="drive the Panda in Meshcat (or headless)")
    run.add_argument("--scenario", default="default", help="a name in models/scenarios/ or a path")
    run.add_argument("--config", default="1", choices=CLUTTER_CONFIGS, help="clutter configuration")
    run.add_argument("--seed", type=int, default=None, help="seed for --config random")
    run.add_argument(
        "--input", default="auto",
        help="auto | spacemouse | keyboard | scripted | scripted:stack | synthetic[:SKILL] | "
             "replay:FILE (auto: SpaceMouse if present)",
    )
    run.add_argument("--condition", default=None, choices=CONDITIONS,
                     help="assistance: con (none), imp (inferred goal) or exp (explicit pointing); "
                          "default from scenario")
    run.add_argument("--device", default=None, choices=("auto", "cpu", "cuda"),
                     help="where the collision kernels run (default from scenario: auto)")
    run.add_argument("--headless", action="store_true", help="no browser; run as fast as possible")
    run.add_argument("--duration", type=float, default=None, help="simulated seconds to run")
    run.add_argument("--port", type=int, default=None, help="Meshcat port (default from scenario)")
    run.add_argument("--views", default="one", choices=("one", "two"),
                     help="one Meshcat whose camera swaps, or the study's two views (workspace and "
                          "wrist, one picture-in-picture) on one local page")
    run.add_argument("--record", default=None, metavar="FILE", help="record operator input")
    run.add_argument("--log-dir", default=None, metavar="DIR",
                     help="run as a study trial (the stacking task, ends on success or --duration, "
                          "default 420 s) and write its log under DIR")
    run.add_argument("--participant", default="none", help="participant id for the trial log")
    run.set_defaults(func=run_command)

    metrics = commands.add_parser("metrics", help="per-trial metrics of trial logs, and a CSV")
    metrics.add_argument("logs", nargs="+", help="trial logs (.arrows) or directories of them")
    metrics.add_argument("--csv", default=None,
                         help="where to write the CSV (default: metrics.csv in the directory given, "
                              "or beside the first log)")
    metrics.set_defaults(func=metrics_command)

    replay = commands.add_parser("replay", help="replay a trial log in Meshcat, or save it as HTML")
    replay.add_argument("log", help="a trial log (.arrows)")
    replay.add_argument("--html", default=None, metavar="OUT",
                        help="write a self-contained HTML page of the replay and exit")
    replay.add_argument("--stride", type=int, default=None,
                        help="use every n-th logged row (default: 10 frames per second)")
    replay.add_argument("--port", type=int, default=None, help="Meshcat port")
    replay.set_defaults(func=replay_command)

    study = commands.add_parser("study", help="a participant's session: three conditions, "
                                              "counterbalanced, each a warm-up then the trial")
    study.add_argument("--participant", type=int, required=True, help="participant number (>= 0)")
    study.add_argument("--input", default="auto", help="as for run (scripted:stack for a dry run)")
    study.add_argument("--out", default="study_logs", help="directory for the session's logs")
    study.add_argument("--scenario", default="default")
    study.add_argument("--headless", action="store_true", help="no browser (scripted input only)")
    study.add_argument("--warmup-time", type=float, default=180.0, help="simulated seconds")
    study.add_argument("--trial-time", type=float, default=420.0, help="simulated seconds")
    study.add_argument("--plan", action="store_true", help="print the session plan and exit")
    study.add_argument("--port", type=int, default=None, help="Meshcat port")
    study.add_argument("--views", default="two", choices=("one", "two"), help="as for run")
    study.add_argument("--no-questionnaires", action="store_true",
                       help="skip the questionnaires after each condition and at the end")
    study.set_defaults(func=study_command)

    demo = commands.add_parser("demo", help="headless scripted demos")
    demo.add_argument("name", choices=("pick-place",))
    demo.add_argument("--scenario", default="default")
    demo.add_argument("--config", default="1", choices=CLUTTER_CONFIGS)
    demo.add_argument("--seed", type=int, default=None, help="seed for --config random")
    demo.add_argument("--device", default=None, choices=("auto", "cpu", "cuda"))
    demo.set_defaults(func=demo_command)

    # These two parse their own arguments (main() hands them over before parsing): listed here
    # for the help text only.
    commands.add_parser("simstudy", help="the study in silico: synthetic operators run trials in "
                                         "parallel (simstudy --help)")
    commands.add_parser("analyze", help="statistics, plots and a Markdown report of a study "
                                        "(analyze --help)")

    bench = commands.add_parser("bench", help="benchmarks (see bench/ and BENCHMARKS.md)")
    bench.add_argument("name", choices=("filter", "realtime"))
    bench.add_argument("rest", nargs=argparse.REMAINDER,
                       help="arguments for the benchmark, e.g. --device cpu --json OUT")
    bench.set_defaults(func=bench_command)
    return parser


def _delegate(module: str, argv: list[str]) -> int:
    """Runs `module.main(argv)`, turning its ValueError (a bad argument or input) into a usage
    error."""
    import importlib

    try:
        return importlib.import_module(module).main(argv)
    except ValueError as e:
        raise UsageError(str(e)) from None


def demo_command(args) -> int:
    """pick-place: exit 0 only if the block ends resting on the other; the last line reports it."""
    from teleop_drake.demo import run_pick_place

    scenario = load_scenario(args.scenario)
    if args.device is not None:
        scenario.assist.device = args.device
    try:
        result = run_pick_place(scenario, args.config, args.seed)
    except RuntimeError as e:
        raise UsageError(str(e)) from None
    print(f"picked {result.picked}, placed onto {result.onto}; offset from the top of "
          f"{result.onto}: {np.round(result.offset * 1000, 1)} mm", file=sys.stderr)
    print(f"placed_ok={'true' if result.placed_ok else 'false'} "
          f"reachable_checked={result.reachable_checked}")
    return 0 if result.placed_ok else 1


def bench_command(args) -> int:
    """Runs bench/<name>.py from the checkout (benchmarks are scripts, not part of the package)."""
    import runpy
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent / "bench" / f"{args.name}.py"
    if not script.is_file():
        raise UsageError(f"{script} not found: benchmarks run from a checkout of teleop_drake.")
    sys.argv = [str(script), *args.rest]
    runpy.run_path(str(script), run_name="__main__")
    return 0


@dataclass
class InputChoice:
    kind: str  # "spacemouse", "keyboard", "scripted", "scripted:stack", "synthetic", "replay"
    replay_path: str | None = None
    skill: str = "intermediate"  # the synthetic operator's
    device: object = None  # an opened SpaceMouse


def choose_input(spec: str, headless: bool) -> InputChoice:
    from teleop_drake.operators.spacemouse import SpaceMouseUnavailableError, open_spacemouse

    if spec.startswith("replay:"):
        return InputChoice("replay", replay_path=spec.split(":", 1)[1])
    if spec == "synthetic" or spec.startswith("synthetic:"):
        from teleop_drake.operators.synthetic import SKILLS

        skill = spec.split(":", 1)[1] if ":" in spec else "intermediate"
        if skill not in SKILLS:
            raise UsageError(f"unknown synthetic skill '{skill}'; use one of {', '.join(SKILLS)}.")
        return InputChoice("synthetic", skill=skill)
    if spec in ("scripted", "scripted:stack", "keyboard"):
        if spec == "keyboard" and headless:
            raise UsageError("--input keyboard needs the browser; drop --headless, or use "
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
        f"unknown --input '{spec}'; use auto, spacemouse, keyboard, scripted, scripted:stack, "
        "synthetic[:novice|intermediate|expert] or replay:FILE."
    )


def make_source_factory(choice: InputChoice, blocks=None):
    """The operator source for `choice`; `scripted:stack` and `synthetic` work from `blocks` (the
    settled clutter) and the scenario's condition."""
    from teleop_drake.operators.keyboard import KeyboardSource
    from teleop_drake.operators.replay import OperatorLogError, ReplaySource
    from teleop_drake.operators.scripted import ScriptedSource, demo_script
    from teleop_drake.operators.spacemouse import SpaceMouseReader, SpaceMouseSource

    if choice.kind == "replay":  # load now, so a bad file fails before anything is built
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

            return make_synthetic_factory(blocks, scenario.assist.condition, choice.skill)(
                scenario, meshcat)
        if choice.kind == "scripted:stack":
            from teleop_drake.operators.scripted_stack import stack_script

            script, _ = stack_script(scenario, blocks, scenario.assist.condition)
            return ScriptedSource(script, period, closed_loop=True)
        if choice.kind == "replay":
            return ReplaySource(choice.replay_path, period)
        if choice.kind == "keyboard":
            return KeyboardSource(meshcat, period, hold_time=i.keyboard_hold_time)
        reader = SpaceMouseReader(poll_period=i.spacemouse_poll_period).start(choice.device)
        return SpaceMouseSource(
            reader, period, i.dead_band, i.linear_sensitivity, i.angular_sensitivity
        )

    return factory


def start_views(scenario, port: int | None, views: str):
    """(workspace Meshcat, wrist Meshcat or None); the wrist one listens on the next port."""
    port = port or scenario.meshcat.port
    meshcat = start_meshcat(scenario.meshcat.host, port)
    if views == "one":
        return meshcat, None
    return meshcat, start_meshcat(scenario.meshcat.host, port + 1, stats=False)


def start_meshcat(host: str, port: int, stats: bool = True):
    from pydrake.geometry import Meshcat, MeshcatParams

    try:
        return Meshcat(MeshcatParams(host=host, port=port, show_stats_plot=stats))
    except RuntimeError as e:
        raise UsageError(
            f"Meshcat could not listen on port {port} ({e}); another session may be running. "
            f"Stop it or pick another port, e.g. --port {port + 1}."
        ) from None


def run_command(args) -> int:
    from teleop_drake.diagram import build_teleop, make_blocks

    scenario = load_scenario(args.scenario)
    if args.condition is not None:
        scenario.assist.condition = args.condition
    if args.device is not None:
        scenario.assist.device = args.device
    if args.duration is not None and args.duration <= 0:
        raise UsageError("--duration must be a positive number of seconds.")
    if args.headless and args.duration is None:
        raise UsageError("--headless needs --duration SECONDS.")
    choice = choose_input(args.input, args.headless)
    blocks = make_blocks(scenario, args.config, args.seed)
    factory = make_source_factory(choice, blocks)
    meshcat = wrist = None
    if not args.headless:
        meshcat, wrist = start_views(scenario, args.port, args.views)
    if args.log_dir is not None:
        from teleop_drake.study.runtime.trial import TrialSpec

        spec = TrialSpec(scenario.assist.condition, args.config, args.seed, str(args.participant),
                         trial="run", time_limit=args.duration or 420.0)
        return run_logged_trial(scenario, spec, factory, args.log_dir, (meshcat, wrist), blocks,
                                choice)
    record = args.record
    while True:  # once per condition: the session may switch conditions (buttons in Meshcat)
        teleop = build_teleop(scenario, blocks, factory, meshcat, record_path=record,
                              wrist_meshcat=wrist)
        simulator = teleop.create_simulator()
        try:
            if args.headless:
                start = time.perf_counter()
                simulator.AdvanceTo(args.duration)
                wall = time.perf_counter() - start
                print(f"real_time_rate={args.duration / wall:.3f} sim_seconds={args.duration:.3f}")
                return 0
            switch_to = run_interactive(teleop, simulator, args.duration, choice.kind)
        finally:
            reader = getattr(teleop.source, "reader", None)
            if reader is not None:
                reader.stop()
                choice.device = None  # closed; the next reader opens the SpaceMouse again
            if teleop.page is not None:
                teleop.page.stop()
        if switch_to is None:
            return 0
        # The blocks stay where they are; the robot starts again from its home posture.
        blocks = current_blocks(teleop, simulator)
        scenario.assist.condition = switch_to
        if record is not None:  # each condition's input in its own file, none overwritten
            from pathlib import Path

            record = Path(args.record).with_suffix(f".{switch_to}{Path(args.record).suffix}")
        print(f"teleop-drake: switching to condition {switch_to}"
              f"{'' if record is None else f' (recording to {record})'}.", file=sys.stderr)
        for m in (meshcat, wrist):
            if m is not None:
                m.Delete()
                m.DeleteAddedControls()
        factory = make_source_factory(choice, blocks)
        gc.collect()  # the old diagram, on the main thread (Drake objects die where made)


def current_blocks(teleop, simulator):
    """The blocks at their poses in the simulation now."""
    from teleop_drake.clutter import BlockSpec

    plant = teleop.plant
    context = plant.GetMyContextFromRoot(simulator.get_context())
    return [BlockSpec(b.name, b.color, b.size, plant.EvalBodyPoseInWorld(context, body))
            for b, body in zip(teleop.scene.blocks, teleop.scene.block_bodies)]


def metrics_command(args) -> int:
    from pathlib import Path

    from teleop_drake.study.data.metrics import format_metrics_table, metrics_for_logs, write_metrics_csv
    from teleop_drake.study.data.trial_log import TrialLogError

    for path in args.logs:
        if not Path(path).exists():
            raise UsageError(f"{path} does not exist.")
    try:
        rows = metrics_for_logs(args.logs)
    except TrialLogError as e:
        raise UsageError(str(e)) from None
    if not rows:
        raise UsageError(f"no trial logs (*.arrows) found in {' '.join(args.logs)}.")
    first = Path(args.logs[0])
    csv_path = Path(args.csv) if args.csv else (first if first.is_dir() else first.parent) / "metrics.csv"
    write_metrics_csv(rows, csv_path)
    print(format_metrics_table(rows))
    print(f"wrote {csv_path}", file=sys.stderr)
    return 0


def replay_command(args) -> int:
    from pathlib import Path

    from teleop_drake.study.data.replay import Replay
    from teleop_drake.study.data.trial_log import TrialLogError, read_trial_log

    if args.stride is not None and args.stride < 1:
        raise UsageError("--stride must be at least 1.")
    try:
        log = read_trial_log(args.log)
        if log.truncated:
            print(f"teleop-drake: {args.log} ends early (the run was killed?); replaying "
                  f"{log.table.num_rows} rows.", file=sys.stderr)
        scenario_port = args.port or 7000
        meshcat = start_meshcat("localhost", scenario_port)
        replay = Replay(log, meshcat)
    except TrialLogError as e:
        raise UsageError(str(e)) from None
    stride = args.stride or max(1, round(0.1 / log.metadata.get("log_period", 0.05)))
    replay.record(stride)
    if args.html:
        Path(args.html).write_text(meshcat.StaticHtml())
        print(f"wrote {args.html}: open it in a browser, play or scrub under Animations.")
        return 0
    print(f"teleop-drake: replay of {args.log} at {meshcat.web_url()} (Animations: play, scrub). "
          "Ctrl-C ends.", file=sys.stderr)
    while True:
        time.sleep(1.0)


def study_command(args) -> int:
    from pathlib import Path

    from teleop_drake.study.data.trial_log import TrialLogError, read_trial_log
    from teleop_drake.study.runtime.session import session_plan
    from teleop_drake.study.runtime.trial import run_trial

    try:
        plan = session_plan(args.participant, args.warmup_time, args.trial_time)
    except ValueError as e:
        raise UsageError(str(e)) from None
    print(plan.describe(), file=sys.stderr)
    if args.plan:
        return 0
    out = Path(args.out) / f"p{args.participant}"
    choice = choose_input(args.input, args.headless)
    meshcat = wrist = None
    if not args.headless:
        meshcat, wrist = start_views(load_scenario(args.scenario), args.port, args.views)
    from teleop_drake.diagram import make_blocks

    answers = None
    if meshcat is not None and not args.no_questionnaires:
        from teleop_drake.study.questionnaires.items import AnswerStore

        out.mkdir(parents=True, exist_ok=True)
        answers = AnswerStore(out / f"p{args.participant}_questionnaires.arrows",
                              {"participant": args.participant, "system_names": plan.system_names})
    for spec in plan.trials:
        path = out / spec.log_name()
        if path.exists():
            try:
                if not read_trial_log(path).truncated:
                    print(f"teleop-drake: {path} is complete; skipping it.", file=sys.stderr)
                    continue
            except TrialLogError:
                pass
            print(f"teleop-drake: {path} is incomplete; running that trial again.", file=sys.stderr)
        scenario = load_scenario(args.scenario)
        scenario.assist.condition = spec.condition
        blocks = make_blocks(scenario, spec.config, spec.seed)
        name = plan.system_names[spec.condition]
        print(f"teleop-drake: next: {spec.trial} with {name}.", file=sys.stderr)
        stop = on_ready = None
        if meshcat is not None:
            for m in (meshcat, wrist):
                if m is not None:
                    m.Delete()
                    m.DeleteAddedControls()
            meshcat.AddButton("Stop trial", "Escape")
            stop = lambda: meshcat.GetButtonClicks("Stop trial") > 0  # noqa: E731

            def on_ready(teleop, spec=spec, name=name):
                announce(teleop, choice.kind)
                input(f"Press Enter when the participant is ready for {spec.trial} ({name}) ... ")

        result = run_trial(scenario, spec, make_source_factory(choice, blocks), out,
                           (meshcat, wrist), blocks, realtime_rate=0.0 if meshcat is None else 1.0,
                           stop_requested=stop, on_ready=on_ready)
        print(f"trial_log={result.path} success={'true' if result.success else 'false'} "
              f"sim_seconds={result.duration:.2f}")
        choice.device = None  # the trial closed it; the next reader opens the SpaceMouse again
        # The finished trial's diagram is cyclic garbage: collect it here, on the main thread, not
        # in whichever thread the collector next runs (Drake objects must die where they were made).
        gc.collect()
        if answers is not None and spec.trial.endswith("-trial"):
            ask(answers, args.participant, "after_condition", meshcat.port() + 3, name, spec.condition)
    if answers is not None:
        ask(answers, args.participant, "end_of_session", meshcat.port() + 3)
        answers.close()
    return 0


def ask(store, participant, stage: str, port: int, system_name: str = "", condition: str = ""):
    """Serves a stage's questionnaire pages on localhost and waits until they are all submitted
    (pages already submitted, e.g. before a crash, are skipped)."""
    from teleop_drake.study.questionnaires.items import questionnaire_for
    from teleop_drake.study.questionnaires.page import QuestionnaireServer

    pages = questionnaire_for(stage, system_name, condition)
    with QuestionnaireServer(store, participant, pages, port=port) as server:
        if not server.wait_done(0):
            print(f"teleop-drake: questionnaire at {server.url}: ask the participant to fill it in.",
                  file=sys.stderr)
            server.wait_done()


def run_logged_trial(scenario, spec, factory, log_dir, views, blocks, choice) -> int:
    """One study trial; prints where its log is and how it ended."""
    from teleop_drake.study.runtime.trial import run_trial

    meshcat = views[0]
    stop = None
    if meshcat is not None:
        meshcat.AddButton("Stop trial", "Escape")
        stop = lambda: meshcat.GetButtonClicks("Stop trial") > 0  # noqa: E731
    result = run_trial(scenario, spec, factory, log_dir, views, blocks,
                       realtime_rate=0.0 if meshcat is None else 1.0, stop_requested=stop,
                       on_ready=lambda teleop: announce(teleop, choice.kind))
    print(f"trial_log={result.path} success={'true' if result.success else 'false'} "
          f"sim_seconds={result.duration:.2f} events={len(result.events)}")
    return 0


def announce(teleop, input_kind: str) -> None:
    """Where to point the browser (the two-view page, or the one Meshcat), and the keys."""
    if teleop.meshcat is None:
        return
    if teleop.page is not None:
        print(f"teleop-drake: two views at {teleop.page.url} — open it in a browser.",
              file=sys.stderr)
    else:
        print(f"teleop-drake: Meshcat at {teleop.meshcat.web_url()} — open it in a browser.",
              file=sys.stderr)
    if input_kind == "keyboard":
        print("teleop-drake: keyboard: click the Meshcat page, then W/S A/D R/F move, "
              "I/K U/O J/L rotate, G gripper, Space assist, V view, H home, Esc stop.",
              file=sys.stderr)


def run_interactive(teleop, simulator, duration: float | None, input_kind: str) -> str | None:
    """Runs in real time until stopped (returns None) or until a "Condition: X" button asks for
    another condition (returns X)."""
    from teleop_drake.scenario import CONDITIONS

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
        simulator.AdvanceTo(context.get_time() + 0.1)
        switch_to = next((c for name, c in switches.items() if meshcat.GetButtonClicks(name)), None)
    rate = simulator.get_actual_realtime_rate()
    print(f"teleop-drake: {'condition' if switch_to else 'session'} ended at "
          f"t={context.get_time():.1f} s (real-time rate {rate:.2f}).", file=sys.stderr)
    return switch_to


if __name__ == "__main__":
    sys.exit(main())
