"""`teleop-drake study`: a participant's session as the experimenter runs it.

`run_session` follows the counterbalanced plan (`session.session_plan`): each condition a warm-up
then the trial, each trial logged under ``out/p<participant>/``; a complete log is skipped, so a
session that stopped (a crash, Ctrl-C) resumes where it was. With a browser, the participant fills
in the questionnaires (`ask`) after each condition and at the end.
"""

from __future__ import annotations

import gc
import sys
from pathlib import Path

from teleop_drake.errors import UsageError
from teleop_drake.operators.registry import choose_input, make_source_factory
from teleop_drake.scenario import Scenario


def run_session(scenario: Scenario, participant: int, *, input_spec: str = "auto",
                out: str = "study_logs", headless: bool = False, warmup_time: float = 180.0,
                trial_time: float = 420.0, plan_only: bool = False, port: int | None = None,
                views: str = "two", questionnaires: bool = True) -> int:
    """Prints the session plan, then (unless `plan_only`) runs its trials that have no complete
    log yet, with the operator `input_spec` names (`operators.registry`); returns the exit
    status. Each trial runs a copy of `scenario` with the trial's condition. Raises UsageError
    for a bad participant number or times, or an unusable operator or Meshcat port."""
    from teleop_drake.diagram import make_blocks
    from teleop_drake.run import announce, clear_views, load_collision_kernels, session_port, start_views
    from teleop_drake.study.runtime.session import session_plan
    from teleop_drake.study.runtime.trial import run_trial

    try:
        plan = session_plan(participant, warmup_time, trial_time)
    except ValueError as e:
        raise UsageError(str(e)) from None
    print(plan.describe(), file=sys.stderr)
    if plan_only:
        return 0
    session_dir = Path(out) / f"p{participant}"
    port = None if headless else session_port(scenario, port, views, questionnaires)
    choice = choose_input(input_spec, headless)
    load_collision_kernels(scenario)  # every session has assisted trials
    meshcat, wrist = (None, None) if headless else start_views(scenario.meshcat.host, port, views)
    answers = None
    if meshcat is not None and questionnaires:
        from teleop_drake.study.questionnaires.items import AnswerStore

        session_dir.mkdir(parents=True, exist_ok=True)
        answers = AnswerStore(session_dir / f"p{participant}_questionnaires.arrows",
                              {"participant": participant, "system_names": plan.system_names})
    for spec in plan.trials:
        if is_complete(session_dir / spec.log_name()):
            continue
        trial_scenario = scenario.with_assist(condition=spec.condition)
        blocks = make_blocks(trial_scenario, spec.config, spec.seed)
        name = plan.system_names[spec.condition]
        print(f"teleop-drake: next: {spec.trial} with {name}.", file=sys.stderr)
        stop = on_ready = None
        if meshcat is not None:
            clear_views((meshcat, wrist))
            meshcat.AddButton("Stop trial", "Escape")
            stop = lambda: meshcat.GetButtonClicks("Stop trial") > 0  # noqa: E731

            def on_ready(teleop, spec=spec, name=name, kind=choice.kind):
                announce(teleop, kind)
                input(f"Press Enter when the participant is ready for {spec.trial} ({name}) ... ")

        result = run_trial(trial_scenario, spec, make_source_factory(choice, blocks), session_dir,
                           (meshcat, wrist), blocks, realtime_rate=0.0 if meshcat is None else 1.0,
                           stop_requested=stop, on_ready=on_ready)
        print(f"trial_log={result.path} success={'true' if result.success else 'false'} "
              f"sim_seconds={result.duration:.2f}")
        choice = choice.without_device()  # the trial closed it; the next reader opens it again
        # The finished trial's diagram is cyclic garbage: collect it here, on the main thread, not
        # in whichever thread the collector next runs (Drake objects must die where they were made).
        gc.collect()
        if answers is not None and spec.trial.endswith("-trial"):
            ask(answers, participant, "after_condition", meshcat.port() + 3, name, spec.condition)
    if answers is not None:
        ask(answers, participant, "end_of_session", meshcat.port() + 3)
        answers.close()
    return 0


def is_complete(path: Path) -> bool:
    """Whether the trial log at `path` is complete (then its trial is skipped); says so, and says
    when an incomplete one is run again."""
    from teleop_drake.study.data.trial_log import TrialLogError, read_trial_log

    if not path.exists():
        return False
    try:
        if not read_trial_log(path).truncated:
            print(f"teleop-drake: {path} is complete; skipping it.", file=sys.stderr)
            return True
    except TrialLogError:
        pass
    print(f"teleop-drake: {path} is incomplete; running that trial again.", file=sys.stderr)
    return False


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
