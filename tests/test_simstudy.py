"""The synthetic study's batch runner: the participant design (Williams condition orders, Latin
square configuration orders, one seed per participant), the cell design (paired seeds, interleaved
order), the controls, resume after an interruption, a truncated log or a failure, the process pool
and Ray giving the summary of a plain run, the atomic log of a simulated trial, and the command end
to end in the real simulation.

The runner's semantics are tested with fake trial functions (module level, so that spawned workers
and Ray can unpickle them) that write small but real trial logs, so metrics and summaries are real.
"""

import argparse
import copy
import os
import re
import shutil
import sys
import time
import types
import uuid
from pathlib import Path

import numpy as np
import pytest

from teleop_drake.study.data.trial_log import TrialLogWriter, encode_events, read_trial_log
from teleop_drake.study.runtime import simstudy
from teleop_drake.study.runtime.simstudy import (
    SimTrial,
    is_done,
    parse_shard,
    plan_controls,
    plan_participants,
    plan_trials,
    run_study,
    skill_tag,
    williams_design,
)

CONDITIONS = ("con", "imp", "exp")
RUNNER_CONDITIONS = list(simstudy.CONDITIONS)  # and exp-nofilter


# Fake trials ----------------------------------------------------------------------------------------
def _record_call(trial: SimTrial, out_dir: Path) -> None:
    calls = Path(out_dir) / "calls"
    calls.mkdir(parents=True, exist_ok=True)
    (calls / f"{trial.name}.{os.getpid()}.{uuid.uuid4().hex}").touch()


def calls(out_dir: Path) -> list[str]:
    """Names of the trials run so far in `out_dir`, one entry per run."""
    folder = Path(out_dir) / "calls"
    return sorted(p.name.split(".")[0] for p in folder.iterdir()) if folder.exists() else []


def write_fake_log(trial: SimTrial, path: Path, rows: int | None = None, close: bool = True) -> None:
    """A few rows of a trial log with events chosen from the seed and the condition."""
    rng = np.random.default_rng([trial.seed, RUNNER_CONDITIONS.index(trial.condition)])
    n = int(rng.integers(4, 9)) if rows is None else rows
    success = bool(rng.random() < 0.6)
    events = {1: [{"code": "pickt", "block": "blue_0"}], 3: [{"code": "place", "block": "blue_0"}]}
    if trial.condition != "con":
        events[1].insert(0, {"code": "assist_on"})
        events[2] = [{"code": "assist_off"}]
    if rng.random() < 0.3:
        events.setdefault(2, []).append({"code": "erair"})
    if success:
        events.setdefault(n - 1, []).extend([{"code": "tower", "color": "blue"}, {"code": "success"}])
    # As run_sim_trial logs it: the assist condition that ran (exp for exp-nofilter).
    condition = simstudy.CONDITIONS[trial.condition]["condition"]
    metadata = {"participant": trial.participant_label, "condition": condition, "config": trial.config,
                "seed": trial.seed, "trial": trial.name, "time_limit": trial.time_limit}
    writer = TrialLogWriter(path, metadata, flush_period=0.2)
    for k in range(n):
        t = 0.25 * k
        writer.write_row({"t": t, "x": float(rng.normal()), "events": encode_events(events.get(k, []), t)})
    if close:
        writer.close()


def fake_trial(trial: SimTrial, out_dir) -> dict:
    """Writes its log to a temporary name and renames it, as run_sim_trial does."""
    _record_call(trial, out_dir)
    final = trial.log_path(out_dir)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.with_name(f".{final.name}.tmp")
    write_fake_log(trial, tmp)
    os.replace(tmp, final)
    return {"wall_s": 0.01}


def flaky_trial(trial: SimTrial, out_dir) -> dict:
    """fake_trial, except that it fails while a marker file `fail_<name>` is in out_dir."""
    if (Path(out_dir) / f"fail_{trial.name}").exists():
        _record_call(trial, out_dir)
        raise RuntimeError(f"synthetic failure of {trial.name}")
    return fake_trial(trial, out_dir)


INTERRUPT_AFTER = 5


def interrupting_trial(trial: SimTrial, out_dir) -> dict:
    """fake_trial until INTERRUPT_AFTER trials have run; then Ctrl-C, half way through writing."""
    if len(calls(out_dir)) >= INTERRUPT_AFTER:
        write_fake_log(trial, trial.log_path(out_dir), close=False)  # even a stray half log
        raise KeyboardInterrupt
    return fake_trial(trial, out_dir)


def small_plan(n: int = 2) -> list[SimTrial]:
    return plan_trials(n, CONDITIONS, ["1", "2"], ["novice"], base_seed=7, time_limit=30.0)


def summary(out_dir: Path) -> str:
    return (Path(out_dir) / "summary.csv").read_text()


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[list[SimTrial], str]:
    """The 12-trial fake study run straight through, in this process."""
    trials = small_plan()
    out = tmp_path_factory.mktemp("reference")
    rows = run_study(trials, out, trial_fn=fake_trial, progress=False)
    assert len(rows) == 12 and not any(row["error"] for row in rows)
    return trials, summary(out)


# The plan -------------------------------------------------------------------------------------------
def test_plan_counts_pairs_seeds_across_conditions_and_interleaves():
    trials = plan_trials(4, CONDITIONS, ["1", "2", "3"], ["novice", "expert"], base_seed=3)
    assert len(trials) == 4 * 3 * 3 * 2
    assert len({t.name for t in trials}) == len(trials)
    cells = {}
    for t in trials:
        cells.setdefault((t.condition, t.config, t.skill), []).append(t)
    assert len(cells) == 18 and all(len(v) == 4 for v in cells.values())
    # Paired: one seed per (config, skill, index), whatever the condition...
    seeds = {}
    for t in trials:
        seeds.setdefault((t.config, t.skill, t.index), set()).add(t.seed)
    assert all(len(s) == 1 for s in seeds.values())
    # ...distinct across the repetitions of a (config, skill).
    for config in "123":
        for skill in ("novice", "expert"):
            assert len({seeds[config, skill, i].pop() for i in range(4)}) == 4
    # Deterministic, and the base seed matters.
    assert trials == plan_trials(4, CONDITIONS, ["1", "2", "3"], ["novice", "expert"], base_seed=3)
    assert {t.seed for t in trials} & {t.seed for t in plan_trials(4, CONDITIONS, ["1", "2", "3"],
                                                                   ["novice", "expert"], 4)} == set()
    # Index-major: any prefix covers the cells evenly.
    assert [t.index for t in trials] == sorted(t.index for t in trials)
    first = trials[:18]
    assert {(t.condition, t.config, t.skill) for t in first} == set(cells)
    # More trials per cell extend the plan without changing the first ones.
    assert plan_trials(6, CONDITIONS, ["1", "2", "3"], ["novice", "expert"], base_seed=3)[:72] == trials
    assert all(0 <= t.seed < 2**31 for t in trials)


def test_trial_names_and_log_paths(tmp_path):
    trial = SimTrial("exp", "2", "expert", 12345, 7)
    assert trial.name == "sim_exp_c2_expert_r007_s12345"
    assert trial.log_path(tmp_path) == tmp_path / "trials" / "sim_exp_c2_expert_r007_s12345.arrows"
    assert trial.time_limit == 420.0 and trial.scenario == "default"
    with pytest.raises(ValueError, match="repeated"):
        plan_trials(1, ["con", "con"], ["1"], ["novice"])


def latin_square_ok(trials: list[SimTrial]) -> None:
    """Asserts the participant design's balance (the trials of whole sessions): each participant does
    every condition and every configuration once, at positions 1..k, with one seed; each condition
    and each configuration is equally often at each position; each condition follows each other
    one equally often (first-order carryover); each condition meets each configuration equally
    often; and the configuration order is independent of the condition order (every pair of the
    two orders equally often)."""
    sessions = {}
    for t in trials:
        sessions.setdefault(t.participant, []).append(t)
    conditions = sorted({t.condition for t in trials})
    configs = sorted({t.config for t in trials})
    k = len(conditions)
    orders = []
    for session in sessions.values():
        session = sorted(session, key=lambda t: t.position)
        assert [t.position for t in session] == list(range(1, k + 1))
        assert sorted(t.condition for t in session) == conditions
        assert sorted(t.config for t in session) == configs
        assert len({t.seed for t in session}) == 1
        orders.append((tuple(t.condition for t in session), tuple(t.config for t in session)))

    def equal_counts(keys, universe):
        counts = {key: 0 for key in universe}
        for key in keys:
            counts[key] += 1
        assert len(set(counts.values())) == 1, counts

    positions = range(k)
    equal_counts([(p, c[p]) for c, _ in orders for p in positions],
                 [(p, c) for p in positions for c in conditions])
    equal_counts([(p, g[p]) for _, g in orders for p in positions],
                 [(p, g) for p in positions for g in configs])
    equal_counts([(c[p], c[p + 1]) for c, _ in orders for p in range(k - 1)],
                 [(a, b) for a in conditions for b in conditions if a != b])
    equal_counts([(c[p], g[p]) for c, g in orders for p in positions],
                 [(c, g) for c in conditions for g in configs])
    condition_orders, config_orders = {c for c, _ in orders}, {g for _, g in orders}
    equal_counts(orders, [(c, g) for c in condition_orders for g in config_orders])


def test_participant_design_counterbalances_condition_and_configuration_orders():
    for n in (18, 36):
        latin_square_ok(plan_participants(n))
    # Conditions alone are balanced over every 6 participants (all six orders); configurations
    # over 18 (each order of the conditions with each row of the Latin square).
    six = plan_participants(6, skill="novice")
    assert {tuple(t.condition for t in six[3 * p: 3 * p + 3]) for p in range(6)} == {
        ("con", "imp", "exp"), ("imp", "exp", "con"), ("exp", "con", "imp"),
        ("exp", "imp", "con"), ("con", "exp", "imp"), ("imp", "con", "exp")}
    with pytest.raises(AssertionError):
        latin_square_ok(six)  # one configuration order only
    # Two conditions on two configurations: 2 condition orders x 2 configuration orders.
    latin_square_ok(plan_participants(4, ["con", "exp"], ["2", "1"]))


def test_participant_trials_name_the_participant_position_and_seed():
    trials = plan_participants(20, skill="intermediate", base_seed=5, time_limit=60.0)
    assert len(trials) == 60 and len({t.name for t in trials}) == 60
    t = trials[3 * 7 + 1]
    assert (t.participant, t.position, t.participant_label) == (7, 2, "sim-07")
    assert t.name == f"sim_p07_2_{t.condition}_c{t.config}_intermediate_s{t.seed}"
    assert t.time_limit == 60.0 and t.scenario == "default" and t.index == 0
    seeds = [trials[3 * p].seed for p in range(20)]
    assert len(set(seeds)) == 20 and all(0 <= s < 2**31 for s in seeds)
    # Stable: the same plan again, more participants extend it, the base seed matters, and the
    # seeds do not depend on the skill (a sweep over skills meets the same people).
    assert plan_participants(20, skill="intermediate", base_seed=5, time_limit=60.0) == trials
    assert plan_participants(22, skill="intermediate", base_seed=5, time_limit=60.0)[:60] == trials
    assert not set(seeds) & {t.seed for t in plan_participants(20, base_seed=6)}
    assert [t.seed for t in plan_participants(20, skill="expert", base_seed=5)][::3] == seeds
    with pytest.raises(ValueError, match="as many configs as conditions"):
        plan_participants(2, ["con", "exp"], ["1", "2", "3"])
    with pytest.raises(ValueError, match="repeated conditions"):
        plan_participants(2, ["con", "con"], ["1", "2"])


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_williams_design_balances_position_and_carryover(n):
    orders = williams_design(n)
    assert len(orders) == (2 * n if n % 2 and n > 1 else n)
    assert all(sorted(order) == list(range(n)) for order in orders)
    for position in range(n):
        assert sorted(order[position] for order in orders) == sorted(list(range(n)) * (len(orders) // n))
    pairs = [(order[p], order[p + 1]) for order in orders for p in range(n - 1)]
    assert len({pairs.count(pair) for pair in pairs}) <= 1
    assert len(set(pairs)) == n * (n - 1)


def test_skill_specs_in_names_are_file_name_safe_and_distinct():
    assert skill_tag("calibrated") == "calibrated" and skill_tag("noise_free") == "noise_free"
    spec = "calibrated,patience=2.0,pointing_noise=0.004"
    tag = skill_tag(spec)
    assert tag.startswith("calibrated-") and len(tag) == len("calibrated-") + 8
    assert tag == skill_tag(spec) != skill_tag("calibrated,patience=2.5,pointing_noise=0.004")
    trial = SimTrial("exp", "3", spec, 42, 0, participant=7, position=2)
    assert trial.name == f"sim_p07_2_exp_c3_{tag}_s42" and trial.skill == spec
    assert all(ch.isalnum() or ch in "_-" for ch in trial.name)


def test_controls_repeat_exp_without_the_filter_and_add_the_noise_free_operator():
    main = plan_participants(6, skill="intermediate", base_seed=2, time_limit=30.0)
    controls = plan_controls(main, base_seed=2)
    negative = [t for t in controls if t.condition == "exp-nofilter"]
    exp = [t for t in main if t.condition == "exp"]
    assert len(negative) == len(exp) == 6
    for original, control in zip(exp, negative):
        assert (control.participant, control.seed, control.config, control.position, control.skill) == (
            original.participant, original.seed, original.config, original.position, original.skill)
    positive = [t for t in controls if t.condition != "exp-nofilter"]
    assert sorted((t.condition, t.config) for t in positive) == [
        (c, g) for c in ("con", "exp") for g in ("1", "2", "3")]
    assert all(t.skill == "noise_free" and t.participant == -1 and t.position == 1
               and t.time_limit == 30.0 for t in positive)
    assert len({t.name for t in main + controls}) == len(main) + len(controls)
    assert simstudy.CONDITIONS["exp-nofilter"] == {"condition": "exp", "collision_filter": False}
    with pytest.raises(ValueError, match="add exp"):
        plan_controls(plan_participants(2, ["con", "imp"], ["1", "2"]))


def test_summary_rows_carry_participant_position_and_skill_and_study_json_the_design(tmp_path):
    main = plan_participants(2, ["con", "exp"], ["1", "2"], skill="novice", base_seed=1, time_limit=5.0)
    trials = main + plan_controls(main, base_seed=1)
    args = _parse(["--participants", "2", "--conditions", "con,exp", "--configs", "1,2", "--skill",
                   "novice", "--seed", "1", "--time-limit", "5", "--controls"])
    planned, parameters = simstudy.plan_from_arguments(args)
    assert planned == trials
    rows = {row["trial"]: row for row in run_study(trials, tmp_path, trial_fn=fake_trial, progress=False,
                                                   parameters=parameters)}
    second = next(t for t in main if t.participant == 1 and t.position == 2)
    row = rows[second.name]
    assert (row["participant"], row["position"], row["skill"], row["error"]) == ("sim-01", 2, "novice", None)
    nofilter = rows[next(t.name for t in trials if t.condition == "exp-nofilter")]
    assert nofilter["condition"] == "exp-nofilter"  # the plan's, though its log says exp
    header = summary(tmp_path).splitlines()[0].split(",")
    assert {"participant", "position", "skill", "condition"} <= set(header)
    import json

    study = json.loads((tmp_path / "study.json").read_text())
    p = study["parameters"]
    assert p["design"]["kind"] == "participants" and p["design"]["n_participants"] == 2
    assert p["controls"]["negative"]["n_trials"] == 2 and p["controls"]["positive"]["skill"] == "noise_free"
    assert p["condition_settings"]["exp-nofilter"] == {"condition": "exp", "collision_filter": False}
    sessions = p["participants"]
    assert [s["participant"] for s in sessions] == ["sim-00", "sim-01"]
    assert sessions[1]["conditions"] == [t.condition for t in main[2:]]
    assert sessions[1]["configs"] == [t.config for t in main[2:]]
    assert sessions[1]["seed"] == main[2].seed
    assert {t["name"]: t["position"] for t in study["trials"]}[second.name] == 2


def _parse(argv):
    import argparse

    parser = argparse.ArgumentParser()
    simstudy.add_arguments(parser)
    return parser.parse_args(argv)


def test_the_command_checks_its_design(monkeypatch):
    def check(argv):
        simstudy.check_arguments(_parse(argv))

    check([])  # the default: 20 participants, con, imp, exp on 1, 2, 3
    check(["--trials", "2", "--skill", "novice", "--skill", "calibrated,patience=2.0"])
    cases = [(["--configs", "1,2"], "as many --configs as --conditions"),
             (["--skill", "novice", "--skill", "expert"], "takes one --skill"),
             (["--conditions", "con,imp", "--configs", "1,2", "--controls"], "add exp"),
             (["--conditions", "con,nofilter,exp"], "unknown condition(s) nofilter"),
             (["--participants", "0"], "--participants must be at least 1")]
    for argv, message in cases:
        with pytest.raises(simstudy.UsageError, match=re.escape(message)):
            check(argv)
    with pytest.raises(SystemExit):  # argparse: one design or the other
        _parse(["--participants", "2", "--trials", "2"])
    args = _parse([])
    trials, parameters = simstudy.plan_from_arguments(args)
    assert len(trials) == 60 and parameters["design"]["skill"] == "calibrated"
    assert parameters["controls"] is None


# Resume ---------------------------------------------------------------------------------------------
def test_an_interrupted_study_resumes_and_ends_with_the_uninterrupted_summary(tmp_path, reference):
    trials, expected = reference
    with pytest.raises(KeyboardInterrupt):
        run_study(trials, tmp_path, trial_fn=interrupting_trial, progress=False)
    assert len(calls(tmp_path)) == INTERRUPT_AFTER
    # What was done is summarised; the trial killed half way left nothing that looks finished.
    assert len(summary(tmp_path).splitlines()) == 1 + INTERRUPT_AFTER
    interrupted = trials[INTERRUPT_AFTER]
    assert read_trial_log(interrupted.log_path(tmp_path)).truncated and not is_done(interrupted, tmp_path)
    # Index-major: the first trials done cover every condition.
    assert {t.condition for t in trials[:INTERRUPT_AFTER]} == set(CONDITIONS)

    rows = run_study(trials, tmp_path, trial_fn=fake_trial, progress=False)
    assert len(calls(tmp_path)) == len(trials)  # each trial ran exactly once
    assert sorted(calls(tmp_path)) == sorted(t.name for t in trials)
    assert summary(tmp_path) == expected
    assert [row["trial"] for row in rows] == sorted(t.name for t in trials)
    assert "wall_s" not in summary(tmp_path).splitlines()[0]
    timings = (tmp_path / "timings.csv").read_text().splitlines()
    assert timings[0] == "trial,status,wall_s" and len(timings) == 1 + len(trials)
    assert not (tmp_path / ".partial").exists()

    # Done: running it again runs nothing and gives the same summary.
    run_study(trials, tmp_path, trial_fn=fake_trial, progress=False)
    assert len(calls(tmp_path)) == len(trials) and summary(tmp_path) == expected
    import json

    study = json.loads((tmp_path / "study.json").read_text())
    assert [t["name"] for t in study["trials"]] == [t.name for t in trials]
    assert study["parameters"]["conditions"] == list(CONDITIONS)


def test_a_truncated_log_is_run_again_and_a_failed_trial_is_recorded_then_retried(tmp_path, reference,
                                                                                  capsys):
    trials, expected = reference
    truncated, failing = trials[2], trials[9]
    for trial in trials[:6]:  # a first session that got half way...
        fake_trial(trial, tmp_path)
    path = truncated.log_path(tmp_path)  # ...and one log cut in the middle of a batch
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    (tmp_path / f"fail_{failing.name}").touch()
    before = len(calls(tmp_path))

    rows = run_study(trials, tmp_path, trial_fn=flaky_trial, progress=False)
    assert len(calls(tmp_path)) - before == 6 + 1  # the six missing, and the truncated one again
    assert calls(tmp_path).count(truncated.name) == 2
    by_name = {row["trial"]: row for row in rows}
    assert by_name[failing.name]["error"] == f"RuntimeError: synthetic failure of {failing.name}"
    assert "completion" not in by_name[failing.name]
    assert all(row["error"] is None for name, row in by_name.items() if name != failing.name)
    assert f"{failing.name} FAILED" in capsys.readouterr().err  # reported even without progress
    lines = summary(tmp_path).splitlines()
    assert "error" in lines[0].split(",") and len(lines) == 1 + len(trials)
    assert not failing.log_path(tmp_path).exists()

    (tmp_path / f"fail_{failing.name}").unlink()
    count = len(calls(tmp_path))
    run_study(trials, tmp_path, trial_fn=flaky_trial, progress=False)
    assert len(calls(tmp_path)) == count + 1 and calls(tmp_path).count(failing.name) == 2
    assert summary(tmp_path) == expected


def test_a_trial_function_that_leaves_no_log_is_a_failure(tmp_path):
    (trial,) = plan_trials(1, ["con"], ["1"], ["novice"])
    (row,) = run_study([trial], tmp_path, trial_fn=_record_call, progress=False)
    assert row["error"].startswith("the trial function left no complete log")


# Parallel -------------------------------------------------------------------------------------------
def test_shards_split_a_study_and_their_logs_together_make_its_summary(tmp_path, reference):
    trials, expected = reference
    for k in range(3):
        rows = run_study(trials, tmp_path / f"shard{k}", trial_fn=fake_trial, progress=False, shard=((k,), 3))
        assert sorted(row["trial"] for row in rows) == sorted(t.name for t in trials[k::3])
    together = tmp_path / "together"
    for k in range(3):
        shutil.copytree(tmp_path / f"shard{k}" / "trials", together / "trials", dirs_exist_ok=True)
    run_study(trials, together, trial_fn=flaky_trial, progress=False)  # nothing left to run
    assert not (together / "calls").exists() and summary(together) == expected


def test_one_machine_may_take_several_shards(tmp_path, reference):
    trials, _ = reference
    rows = run_study(trials, tmp_path, trial_fn=fake_trial, progress=False, shard=parse_shard("0,2/3"))
    assert sorted(row["trial"] for row in rows) == sorted(t.name for t in trials[0::3] + trials[2::3])


@pytest.mark.parametrize("text", ["3/3", "1", "a/3", "0,/3", "-1/3"])
def test_a_shard_that_is_not_k_of_n_is_refused_with_its_form(text):
    with pytest.raises(argparse.ArgumentTypeError, match="is not K/N or K1,K2/N"):
        parse_shard(text)


def test_summary_only_summarises_what_is_done_and_runs_nothing(tmp_path, reference):
    trials, expected = reference
    run_study(trials, tmp_path, trial_fn=fake_trial, progress=False, shard=((1,), 3))
    (tmp_path / "summary.csv").unlink()
    stray = tmp_path / ".partial" / trials[0].name  # as a runner at work would have it
    stray.mkdir(parents=True)
    rows = run_study(trials, tmp_path, trial_fn=flaky_trial, progress=False, summary_only=True)
    assert len(calls(tmp_path)) == len(trials[1::3])  # nothing ran again
    assert [row["trial"] for row in rows] == sorted(t.name for t in trials[1::3])
    done = {t.name for t in trials[1::3]}
    header, *lines = expected.splitlines()
    assert summary(tmp_path).splitlines() == [header, *[line for line in lines
                                                        if any(name in line for name in done)]]
    assert stray.is_dir() and (tmp_path / "study.json").is_file()


_ORPHAN_SCRIPT = """
import os, sys, time
from concurrent.futures import ProcessPoolExecutor
import multiprocessing
from teleop_drake.study.runtime.simstudy import die_with_parent

if __name__ == "__main__":
    pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                               initializer=die_with_parent, initargs=(os.getpid(),))
    pool.submit(time.sleep, 60)
    time.sleep(float(sys.argv[1]))  # time for the worker to start
    print("started", flush=True)
    time.sleep(60)
"""


def _stat(pid: int) -> list[str] | None:
    """The fields of /proc/PID/stat after the command's name (state, ppid, ...), or None."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def _children(pid: int) -> list[int]:
    return [int(p.name) for p in Path("/proc").iterdir()
            if p.name.isdigit() and (_stat(int(p.name)) or ["", ""])[1] == str(pid)]


def _alive(pid: int) -> bool:
    stat = _stat(pid)
    return stat is not None and stat[0] != "Z"  # a zombie has died (nobody has reaped it yet)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_pool_workers_die_with_a_killed_runner(tmp_path):
    import signal
    import subprocess

    script = tmp_path / "runner.py"
    script.write_text(_ORPHAN_SCRIPT)
    runner = subprocess.Popen([sys.executable, str(script), "3"], stdout=subprocess.PIPE, text=True)
    try:
        assert runner.stdout.readline().strip() == "started"
        workers = [pid for pid in _children(runner.pid)
                   if "spawn_main" in Path(f"/proc/{pid}/cmdline").read_text(errors="replace")]
        assert workers, "the pool started no worker"
        runner.send_signal(signal.SIGKILL)
        runner.wait()
        deadline = time.monotonic() + 10
        while any(map(_alive, workers)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(map(_alive, workers))
    finally:
        runner.kill()


def test_a_process_pool_gives_the_summary_of_a_plain_run(tmp_path, reference):
    trials, expected = reference
    failing = trials[4]
    plain, pooled = tmp_path / "plain", tmp_path / "pooled"
    for out in (plain, pooled):
        out.mkdir()
        (out / f"fail_{failing.name}").touch()
    run_study(trials, plain, workers=1, trial_fn=flaky_trial, progress=False)
    rows = run_study(trials, pooled, workers=2, trial_fn=flaky_trial, progress=False)
    assert summary(pooled) == summary(plain)
    assert {row["trial"]: row["error"] for row in rows}[failing.name].endswith(failing.name)
    assert str(os.getpid()) not in {name.split(".")[1] for name in os.listdir(pooled / "calls")}
    (pooled / f"fail_{failing.name}").unlink()
    run_study(trials, pooled, workers=2, trial_fn=flaky_trial, progress=False)
    assert summary(pooled) == expected


def test_ray_gives_the_summary_of_the_process_pool(tmp_path, reference, monkeypatch):
    try:
        import ray
    except ImportError:
        message = "ray is not installed (pip install 'teleop_drake[ray]')"
        if os.environ.get("CI") == "true":  # scripts/test.sh installs it: CI must run this
            pytest.fail(message)
        pytest.skip(message)
    trials, expected = reference
    # Ray's workers import this module to unpickle the fake trial function.
    here = str(Path(__file__).resolve().parent)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([here, os.environ.get("PYTHONPATH", "")]))
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    try:
        start = time.perf_counter()
        rows = run_study(trials, tmp_path, workers=2, trial_fn=fake_trial, progress=False,
                         ray_address="local")
        print(f"ray study: {time.perf_counter() - start:.1f} s", file=sys.stderr)
    finally:
        ray.shutdown()
    assert not any(row["error"] for row in rows), [row["error"] for row in rows]
    assert summary(tmp_path) == expected
    assert not ray.is_initialized()


def test_ray_missing_names_the_extra(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(RuntimeError, match=r"pip install 'teleop_drake\[ray\]'"):
        run_study(small_plan(1)[:1], tmp_path, trial_fn=fake_trial, progress=False, ray_address="local")


# A simulated trial ----------------------------------------------------------------------------------
@pytest.fixture
def fake_synthetic(monkeypatch):
    """A stand-in teleop_drake.operators.synthetic whose operator does nothing, recording its calls."""
    from teleop_drake.messages import NUM_BUTTONS
    from teleop_drake.operators.scripted import ScriptedSource

    made = []

    def make_synthetic_factory(blocks, condition, skill, seed, practice=0):
        made.append((len(blocks), condition, skill, seed, practice))
        idle = lambda t: (np.zeros(6), np.zeros(NUM_BUTTONS))  # noqa: E731
        return lambda scenario, meshcat: ScriptedSource(idle, scenario.control.period)

    module = types.ModuleType("teleop_drake.operators.synthetic")
    module.make_synthetic_factory = make_synthetic_factory
    monkeypatch.setitem(sys.modules, "teleop_drake.operators.synthetic", module)
    return made


def test_a_simulated_trial_reaches_its_log_path_only_when_it_ends(tmp_path, fake_synthetic, monkeypatch):
    import teleop_drake.diagram
    import teleop_drake.scenario
    import teleop_drake.study.runtime.trial as trial_module

    monkeypatch.setattr(teleop_drake.diagram, "make_blocks", lambda scenario, config, seed=None: [])
    loaded = []  # (the scenario load_scenario gave, a copy of it then)

    def load_scenario(name):
        scenario = real_load_scenario(name)
        loaded.append((scenario, copy.deepcopy(scenario)))
        return scenario

    real_load_scenario = teleop_drake.scenario.load_scenario
    monkeypatch.setattr(teleop_drake.scenario, "load_scenario", load_scenario)
    seen = []

    trial = SimTrial("imp", "2", "expert", 99, 3, time_limit=20.0)
    broken = SimTrial("con", "1", "novice", 5, 0, time_limit=200.0)
    nofilter = SimTrial("exp-nofilter", "3", "calibrated,patience=2.0", 77, 0, time_limit=20.0,
                        participant=4, position=3)
    planned = {t.name: t for t in (trial, broken, nofilter)}

    def run_trial(scenario, spec, make_source, log_dir, blocks=None, **_):
        seen.append((scenario.assist.device, scenario.assist.condition, scenario.assist.collision_filter,
                     spec, Path(log_dir)))
        make_source(scenario, None)  # the operator the registry builds for the trial
        path = Path(log_dir) / spec.log_name()
        write_fake_log(planned[spec.trial], path, rows=6, close=spec.time_limit < 100)
        if spec.time_limit >= 100:
            raise RuntimeError("the simulation diverged")
        return trial_module.TrialResult(path, False, 1.25, [])

    monkeypatch.setattr(trial_module, "run_trial", run_trial)
    row = simstudy.run_sim_trial(trial, tmp_path)
    device, condition, collision_filter, spec, log_dir = seen[0]
    assert (device, condition, collision_filter) == ("cpu", "imp", True)
    assert (spec.participant, spec.trial, spec.seed, spec.time_limit) == ("sim-expert", trial.name, 99, 20.0)
    assert spec.task.colors == ("blue", "pink") and spec.task.height == 3
    assert fake_synthetic == [(0, "imp", "expert", 99, 0)]  # a cell trial: no practice
    assert log_dir != trial.log_path(tmp_path).parent  # written elsewhere first...
    assert is_done(trial, tmp_path)  # ...then moved into place
    assert list((tmp_path / "trials").iterdir()) == [trial.log_path(tmp_path)]
    assert not any((tmp_path / ".partial").iterdir())
    assert row["trial"] == trial.name and row["skill"] == "expert" and row["seed"] == 99
    assert row["file"] == f"trials/{trial.name}.arrows" and row["wall_s"] >= 0

    with pytest.raises(RuntimeError, match="diverged"):
        simstudy.run_sim_trial(broken, tmp_path, device="auto")
    assert seen[1][0] == "auto"
    assert not broken.log_path(tmp_path).exists() and not any((tmp_path / ".partial").iterdir())

    # The negative control runs the scenario's exp with the filter off, the operator told exp, its
    # skill spec unchanged and its practice (two trials before, at position 3).
    row = simstudy.run_sim_trial(nofilter, tmp_path)
    device, condition, collision_filter, spec, _ = seen[2]
    assert (condition, collision_filter, spec.condition, spec.participant) == ("exp", False, "exp", "sim-04")
    assert fake_synthetic[-1] == (0, "exp", "calibrated,patience=2.0", simstudy.operator_seed(nofilter), 2)
    assert (row["condition"], row["participant"], row["position"]) == ("exp-nofilter", "sim-04", 3)
    assert is_done(nofilter, tmp_path)
    with pytest.raises(ValueError, match="unknown condition 'nofilter'"):
        simstudy.run_sim_trial(SimTrial("nofilter", "1", "novice", 1, 0), tmp_path)
    # Each trial ran a derived scenario; the loaded ones are as they were loaded.
    assert len(loaded) == 3 and all(scenario == before for scenario, before in loaded)
    assert loaded[0][0].assist.device == "auto"  # the scenario file's, not the trial's "cpu"


@pytest.mark.integration
def test_the_command_runs_a_simulated_study(tmp_path, fake_synthetic, settled_blocks_config1, monkeypatch,
                                            capsys):
    """End to end in the real simulation (an idle operator, half a second per trial): one
    participant in con and exp on configurations 1 and 2, with the controls."""
    import json

    import teleop_drake.diagram

    monkeypatch.setattr(teleop_drake.diagram, "make_blocks",
                        lambda scenario, config, seed=None: settled_blocks_config1)
    out = tmp_path / "study"
    argv = ["--participants", "1", "--conditions", "con,exp", "--configs", "1,2", "--skill", "novice",
            "--controls", "--time-limit", "0.5", "--out", str(out), "--seed", "3"]
    assert simstudy.main(argv) == 0
    captured = capsys.readouterr()
    main = plan_participants(1, ["con", "exp"], ["1", "2"], "novice", base_seed=3, time_limit=0.5)
    trials = main + plan_controls(main, base_seed=3)
    assert len(trials) == 2 + 1 + 4 and f"[7/7] {trials[-1].name}" in captured.err
    assert main[0].name in captured.out  # the table
    assert all(is_done(t, out) for t in trials)
    log = read_trial_log(main[0].log_path(out))
    assert log.metadata["participant"] == "sim-00" and log.metadata["trial"] == main[0].name
    assert log.metadata["seed"] == main[0].seed == main[1].seed
    nofilter = read_trial_log(trials[2].log_path(out))  # the diagram built with the filter off
    assert nofilter.metadata["condition"] == "exp" and "collision_filter: false" in nofilter.metadata[
        "scenario_yaml"]
    # The operator was told its practice: the second trial of the session had one before it.
    assert [made[-1] for made in fake_synthetic[:3]] == [0, 1, 1]
    lines = summary(out).splitlines()
    assert len(lines) == 8 and "error" in lines[0]
    study = json.loads((out / "study.json").read_text())
    assert study["parameters"]["participants"][0]["conditions"] == [t.condition for t in main]
    # Resumed, through the teleop-drake command's own subcommand: nothing to run.
    from teleop_drake.cli import main as cli_main

    assert cli_main(["simstudy", *argv, "--quiet"]) == 0
    assert summary(out).splitlines() == lines
    capsys.readouterr()
    assert cli_main(["simstudy", "--configs", "1,2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "give as many --configs as --conditions" in err and "Traceback" not in err
    with pytest.raises(SystemExit) as exit_info:
        simstudy.main(["--conditions", "con,nofilter,exp", "--out", str(out)])
    assert exit_info.value.code == 2


def test_a_participant_draws_a_new_noise_stream_in_each_trial_and_its_control_the_same():
    from teleop_drake.study.runtime.simstudy import operator_seed, plan_controls, plan_participants

    plan = plan_participants(2)
    seeds = [operator_seed(t) for t in plan if t.participant == 0]
    assert len(set(seeds)) == 3 and seeds[0] == plan[0].seed  # position 1: the participant's seed
    exp = {(t.participant, t.position): operator_seed(t) for t in plan if t.condition == "exp"}
    for control in plan_controls(plan):
        if control.condition == "exp-nofilter":
            assert operator_seed(control) == exp[(control.participant, control.position)]


def test_a_study_records_its_skills_values_and_refuses_to_resume_with_other_ones(tmp_path):
    import json

    from teleop_drake.study.runtime.simstudy import check_resumable, plan_participants, write_study_json

    plan = plan_participants(1, skill="expert")
    write_study_json(plan, tmp_path, None)
    recorded = json.loads((tmp_path / "study.json").read_text())["parameters"]["skill_values"]
    assert recorded["expert"]["delay"] == pytest.approx(0.18)
    check_resumable(plan, tmp_path)  # the same person: fine
    study = json.loads((tmp_path / "study.json").read_text())
    study["parameters"]["skill_values"]["expert"]["delay"] = 0.3  # as if "expert" had been refitted
    (tmp_path / "study.json").write_text(json.dumps(study))
    with pytest.raises(ValueError, match="skill 'expert' has changed.*delay"):
        check_resumable(plan, tmp_path)


def test_the_platform_of_a_trial_names_its_processor_where_its_log_recorded_one():
    versions = {"python": "3.11.7", "numpy": "2.4.6", "drake": "1.51.1"}
    assert simstudy.platform_of({"versions": versions}) == "python 3.11.7, numpy 2.4.6, drake 1.51.1"
    with_cpu = {"versions": {**versions, "cpu": "AMD EPYC"}}
    assert simstudy.platform_of(with_cpu) == "python 3.11.7, numpy 2.4.6, drake 1.51.1, cpu AMD EPYC"
