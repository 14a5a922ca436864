"""The `teleop-drake` command line: one subcommand per task, each parsing its options and calling
the library function that does it (`run.run_teleop`, `study.runtime.study_session.run_session`,
`demo.run_pick_place`, `study.runtime.simstudy.run`, `study.analysis.report.run`,
`study.analysis.simreport.run`, ...).
Benchmarks are scripts: `python bench/realtime.py`, `python bench/filter.py`."""

from __future__ import annotations

import argparse
import logging
import sys

import numpy as np

from teleop_drake.errors import UsageError
from teleop_drake.scenario import CLUTTER_CONFIGS, CONDITIONS, load_scenario
from teleop_drake.study.analysis import report, simreport
from teleop_drake.study.runtime import simstudy


def main(argv: list[str] | None = None) -> int:
    """The `teleop-drake` entry point; returns the exit status (2: a usage error, printed as one
    line)."""
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    parser = make_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except UsageError as e:
        print(f"teleop-drake: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nteleop-drake: stopped.", file=sys.stderr)
        return 0


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="teleop-drake", description="Assisted teleoperation of a Panda arm in clutter, and "
        "its user study. Benchmarks are scripts: python bench/realtime.py, python bench/filter.py.")
    commands = parser.add_subparsers(title="commands")
    run = commands.add_parser("run", help="drive the Panda in Meshcat (or headless)")
    run.add_argument("--scenario", default="default", help="a name in models/scenarios/ or a path")
    run.add_argument("--config", default="1", choices=CLUTTER_CONFIGS, help="clutter configuration")
    run.add_argument("--seed", type=int, default=None, help="seed for --config random")
    run.add_argument(
        "--input", default="auto",
        help="auto | spacemouse | keyboard | gamepad | scripted | scripted:stack | synthetic[:SKILL] | "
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

    labels = commands.add_parser("labels", help="hand coding: ELAN export and agreement")
    labels_commands = labels.add_subparsers(title="labels commands", required=True)
    export = labels_commands.add_parser("export", help="the automatic labels of a trial as ELAN")
    export.add_argument("log", help="a trial log (.arrows)")
    export.add_argument("out", help="the ELAN file to write (.eaf)")
    export.set_defaults(func=labels_export_command)
    agree = labels_commands.add_parser(
        "agree", help="precision, recall and F1 per code and Cohen's kappa per code family, of the "
                      "automatic labels against each coder and between coders")
    agree.add_argument("logs", nargs="+", help="trial logs (.arrows)")
    agree.add_argument("--coder", action="append", required=True,
                       help="a coder's name (their LOG_STEM.coder-NAME.json or .eaf beside each log) "
                            "or, with one log, a coder file; repeat for more coders")
    agree.add_argument("--tolerance", type=float, default=1.0,
                       help="seconds within which two labels of one code are the same event "
                            "(default 1), also kappa's time bin")
    agree.set_defaults(func=labels_agree_command)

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

    sim = commands.add_parser("simstudy", description=simstudy.DESCRIPTION,
                              help="the study in silico: synthetic operators run trials in parallel")
    simstudy.add_arguments(sim)
    sim.set_defaults(func=simstudy.run)

    analyze = commands.add_parser("analyze", description=report.DESCRIPTION,
                                  help="statistics, plots and a Markdown report of a study")
    report.add_arguments(analyze)
    analyze.set_defaults(func=report.run)

    simrep = commands.add_parser("simreport", description=simreport.DESCRIPTION,
                                 help="the docs-ready report of a synthetic study: main comparison, "
                                      "controls, calibration, sensitivity")
    simreport.add_arguments(simrep)
    simrep.set_defaults(func=simreport.run)
    return parser


def derived_scenario(args):
    """The scenario `--scenario` names, with the --condition and --device given (a new value: the
    loaded one is never changed)."""
    changes = {key: getattr(args, key) for key in ("condition", "device")
               if getattr(args, key, None) is not None}
    return load_scenario(args.scenario).with_assist(**changes)


def run_command(args) -> int:
    from teleop_drake.run import run_teleop

    return run_teleop(derived_scenario(args), config=args.config, seed=args.seed,
                      input_spec=args.input, headless=args.headless, duration=args.duration,
                      port=args.port, views=args.views, record=args.record, log_dir=args.log_dir,
                      participant=args.participant)


def study_command(args) -> int:
    from teleop_drake.study.runtime.study_session import run_session

    return run_session(load_scenario(args.scenario), args.participant, input_spec=args.input,
                       out=args.out, headless=args.headless, warmup_time=args.warmup_time,
                       trial_time=args.trial_time, plan_only=args.plan, port=args.port,
                       views=args.views, questionnaires=not args.no_questionnaires)


def demo_command(args) -> int:
    """pick-place: exit 0 only if the block ends resting on the other; the last line reports it."""
    from teleop_drake.demo import run_pick_place

    result = run_pick_place(derived_scenario(args), args.config, args.seed)
    print(f"picked {result.picked}, placed onto {result.onto}; offset from the top of "
          f"{result.onto}: {np.round(result.offset * 1000, 1)} mm", file=sys.stderr)
    print(f"placed_ok={'true' if result.placed_ok else 'false'} "
          f"reachable_checked={result.reachable_checked}")
    return 0 if result.placed_ok else 1


def metrics_command(args) -> int:
    from teleop_drake.study.data.review import write_metrics

    write_metrics(args.logs, args.csv)
    return 0


def replay_command(args) -> int:
    from teleop_drake.study.data.review import replay_log

    replay_log(args.log, args.html, args.stride, args.port)
    return 0


def labels_export_command(args) -> int:
    from teleop_drake.study.data.review import export_labels

    export_labels(args.log, args.out)
    return 0


def labels_agree_command(args) -> int:
    from teleop_drake.study.data.review import print_agreement

    print_agreement(args.logs, args.coder, args.tolerance)
    return 0


if __name__ == "__main__":
    sys.exit(main())
