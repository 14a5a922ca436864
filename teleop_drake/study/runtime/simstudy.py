"""The batch runner of a synthetic user study: many headless trials of the synthetic operator, in
parallel, resumable.

Two designs (``plan_participants``, ``plan_trials``):

- Participants (the default; the paper's within-subjects design, N=20): simulated participant p
  (``sim-07``, one seed for all its trials) does each condition once, in the order of a Williams
  design (for 3 conditions: all 6 orders, cycled over the participants), and meets the clutter
  configurations in the order of a row of a cyclic Latin square chosen independently, row
  (p // 6) % 3: over every 18 participants each condition order meets each configuration order once,
  so each condition and each configuration is equally often at each position and every condition
  meets every configuration equally often. A trial's ``position`` (1..3) is its place in the
  session; the operator's practice is position - 1 earlier trials.
- Cells (``--trials N``, for sweeps with few simulated people): N trials of every (condition,
  configuration, skill) cell, the same simulated person (skill, seed) in every condition of a
  (configuration, repetition), each trial at position 1 (no practice).

Controls (``--controls``, ``plan_controls``) are added to either plan:

- negative: every ``exp`` trial again as ``exp-nofilter`` (same participant, seed, configuration
  and position): the scenario's assist condition is exp, so the operator sees and does what it
  does in exp, but the collision filter is off (``AssistConfig.collision_filter``): the ghost sits
  at the best-scored candidate near the anchor, colliding or not, and the reach check solves IK
  only. The filter's worth is exp against exp-nofilter.
- positive: the ``noise_free`` skill (no human noise) in con and exp on each configuration, one
  trial each at position 1: the task's ceiling under each condition.

``CONDITIONS`` maps each condition of the runner to the scenario's assist settings it runs under.
The skill is a spec passed to the synthetic operator unchanged (``"calibrated"``,
``"calibrated,patience=2.0"``); trial names carry it file-name-safe (``skill_tag``).

Layout of a study directory::

    study.json          the plan (every trial) and the design: participants with their condition
                        and configuration orders and seeds, the skill, the controls
    trials/*.arrows     one complete trial log per finished trial (``SimTrial.log_path``)
    .partial/           trials in progress (a killed run leaves its debris here, never in trials/)
    summary.csv         one metrics row per planned trial, sorted by trial name, with participant,
                        position and skill; failed trials carry an ``error`` and no metrics. Nothing
                        in it depends on the clock, so a study interrupted and resumed gives the
                        same file as one that ran straight through; ``platform`` names what ran
                        each trial (a trial's course differs between platforms: round-off)
    timings.csv         the volatile part: wall-clock seconds per trial run

Seeds depend on (base seed, participant) in the participant design and on (base seed, config,
skill, repetition) in the cell design, so more participants (or ``--trials``) later extend a study
without changing its first trials.

Resume: a trial counts as done only when its log at ``SimTrial.log_path`` reads as complete (the
writer closed it); logs are written under ``.partial/`` and renamed into ``trials/`` on success, so
a killed trial leaves nothing that looks finished. Running the same command again runs only what is
missing (and what failed).

Parallelism: ``workers`` processes on this machine (spawned, not forked: Drake and Warp are not
fork-safe), or Ray tasks (``ray_address``) on a cluster, one CPU each. Each trial runs the assist's
collision kernels on the CPU by default, so that workers do not fight over a GPU.
"""

from __future__ import annotations

import argparse
import csv
import gc
import hashlib
import json
import multiprocessing
import os
import re
import shutil
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from teleop_drake.errors import UsageError, run_script
from teleop_drake.study.data.metrics import format_metrics_table, log_metrics, write_metrics_csv
from teleop_drake.study.data.trial_log import TrialLogError, read_trial_log

LOG_SUFFIX = ".arrows"  # as teleop_drake.study.runtime.trial.LOG_SUFFIX (not imported: that pulls in Drake)
TRIALS_DIR = "trials"
PARTIAL_DIR = ".partial"
SUMMARY_CSV = "summary.csv"
TIMINGS_CSV = "timings.csv"
STUDY_JSON = "study.json"
STUDY_FORMAT = "teleop_drake simstudy 1"
VOLATILE_FIELDS = ("wall_s",)  # kept out of summary.csv (they go to timings.csv)
DEFAULT_CONDITIONS = ("con", "imp", "exp")
DEFAULT_CONFIGS = ("1", "2", "3")
DEFAULT_SKILL = "calibrated"
# What each condition of the runner runs under: changes to the scenario's assist (with_assist).
CONDITIONS: dict[str, dict[str, Any]] = {
    "con": {"condition": "con"},
    "imp": {"condition": "imp"},
    "exp": {"condition": "exp"},
    # The negative control: exp as the operator sees it, the ghost offered colliding or not.
    "exp-nofilter": {"condition": "exp", "collision_filter": False},
}
NEGATIVE_CONTROL = "exp-nofilter"  # repeats each exp trial
POSITIVE_CONTROL_SKILL = "noise_free"
POSITIVE_CONTROL_CONDITIONS = ("con", "exp")
RAY_INSTALL_HINT = "pip install 'teleop_drake[ray]'"

TrialFn = Callable[["SimTrial", Path], dict]


def skill_tag(skill: str) -> str:
    """The skill spec as part of a file name: the spec itself when it is a plain name
    ("calibrated"), else its name and the first 8 hex digits of the spec's sha1
    ("calibrated-1f0c2a9e" for "calibrated,patience=2.0")."""
    if re.fullmatch(r"[A-Za-z0-9_]+", skill):
        return skill
    name = re.sub(r"[^A-Za-z0-9_]", "", skill.split(",")[0]) or "skill"
    return f"{name}-{hashlib.sha1(skill.encode()).hexdigest()[:8]}"


@dataclass(frozen=True)
class SimTrial:
    """One trial of the synthetic study: a simulated person (skill, seed) doing the stacking task
    on clutter `config` under `condition` (a key of CONDITIONS). In the participant design,
    `participant` (0..) and `position` (1.., the trial's place in that participant's session);
    in the cell design participant -1, position 1 and `index` the repetition within its cell."""

    condition: str
    config: str
    skill: str  # the synthetic operator's skill spec, passed on unchanged
    seed: int
    index: int
    time_limit: float = 420.0  # simulated seconds
    scenario: str = "default"  # scenario name or path (load_scenario)
    participant: int = -1
    position: int = 1

    @property
    def name(self) -> str:
        """A stable file stem, unique within a study."""
        skill = skill_tag(self.skill)
        if self.participant < 0:
            return f"sim_{self.condition}_c{self.config}_{skill}_r{self.index:03d}_s{self.seed}"
        return (f"sim_p{self.participant:02d}_{self.position}_{self.condition}_c{self.config}_{skill}"
                f"_s{self.seed}")

    @property
    def participant_label(self) -> str:
        """Who, in the logs and the summary: "sim-07" (participant design), or "sim-<skill tag>"
        (cell design: the people of a skill are told apart by their seeds)."""
        return f"sim-{self.participant:02d}" if self.participant >= 0 else f"sim-{skill_tag(self.skill)}"

    def log_path(self, out_dir: str | os.PathLike[str]) -> Path:
        return Path(out_dir) / TRIALS_DIR / f"{self.name}{LOG_SUFFIX}"


def _advance(seed: int, steps: int) -> int:
    """`seed` advanced `steps` odd strides modulo 2**31 (a bijection: distinct steps, distinct seeds)."""
    return (int(seed) + int(steps) * 0x9E3779B1) % 2**31


def _strided_seed(key: str, index: int) -> int:
    """A seed in [0, 2**31) from the sha256 of `key` (stable across runs and processes, unlike
    `hash()`), distinct across `index` (an odd stride modulo 2**31 is a bijection)."""
    base = int.from_bytes(hashlib.sha256(key.encode()).digest()[:4], "big")
    return _advance(base, index)


def trial_seed(base_seed: int, config: str, skill: str, index: int) -> int:
    """The simulated person's seed for repetition `index` of (config, skill) in the cell design:
    independent of the condition (the paired design), distinct across indices."""
    return _strided_seed(f"{int(base_seed)}|{config}|{skill}", index)


def participant_seed(base_seed: int, participant: int) -> int:
    """Participant `participant`'s seed, the same in all its trials (and for any skill, so that a
    sweep over skills meets the same people); distinct across participants."""
    return _strided_seed(f"{int(base_seed)}|participant", participant)


def operator_seed(trial: SimTrial) -> int:
    """The seed of the operator's draws in `trial`: the participant's seed, advanced by a stride per
    earlier trial of its session, so that its three trials do not replay one noise stream, while a
    control trial (same participant and position) draws what its exp trial drew."""
    return _advance(trial.seed, trial.position - 1)


def williams_design(n: int) -> list[tuple[int, ...]]:
    """The orders of a Williams design for n treatments: n orders (n even) or 2n (n odd; for 3,
    all six permutations) in which each treatment is equally often at each position and follows
    each other one equally often (first-order carryover balanced). Williams (1949): the first
    order 0, 1, n-1, 2, n-2, ..., the others shifted by 1..n-1 (mod n), and for odd n their
    reverses too."""
    if n < 1:
        raise ValueError(f"a Williams design needs at least one treatment, got {n}")
    first = [0]
    low, high = 1, n - 1
    while len(first) < n:
        first.append(low)
        low += 1
        if len(first) < n:
            first.append(high)
            high -= 1
    orders = [tuple((t + shift) % n for t in first) for shift in range(n)]
    return orders + [order[::-1] for order in orders] if n % 2 and n > 1 else orders


def latin_square(n: int) -> list[tuple[int, ...]]:
    """The rows of the cyclic n x n Latin square: row r is r, r+1, ... (mod n)."""
    return [tuple((r + k) % n for k in range(n)) for r in range(n)]


def _distinct(what: str, values: Iterable[Any]) -> list[Any]:
    values = list(values)
    if not values:
        raise ValueError(f"no {what} given")
    if len(set(values)) != len(values):
        raise ValueError(f"repeated {what}: {values}")
    return values


def plan_participants(n_participants: int = 20, conditions: Iterable[str] = DEFAULT_CONDITIONS,
                      configs: Iterable[str] = DEFAULT_CONFIGS, skill: str = DEFAULT_SKILL,
                      base_seed: int = 0, time_limit: float = 420.0,
                      scenario: str = "default") -> list[SimTrial]:
    """The participant design (see the module docstring): participant p does `conditions` in
    Williams order p mod len(orders), on `configs` in Latin-square row (p // len(orders)) mod
    len(configs), one configuration per condition. Participant-major, by position, so that a
    study stopped half way holds whole sessions, and more participants extend a plan without
    changing its first trials."""
    conditions = _distinct("conditions", conditions)
    configs = _distinct("configs", [str(c) for c in configs])
    if n_participants < 0:
        raise ValueError(f"n_participants must be >= 0, got {n_participants}")
    if len(configs) != len(conditions):
        raise ValueError(f"each participant meets one configuration per condition: give as many "
                         f"configs as conditions (got {len(configs)} for {len(conditions)})")
    orders, rows = williams_design(len(conditions)), latin_square(len(configs))
    trials = []
    for p in range(n_participants):
        seed = participant_seed(base_seed, p)
        order, row = orders[p % len(orders)], rows[(p // len(orders)) % len(rows)]
        trials += [SimTrial(conditions[c], configs[k], skill, seed, 0, float(time_limit), scenario,
                            participant=p, position=position)
                   for position, (c, k) in enumerate(zip(order, row), start=1)]
    return trials


def plan_trials(trials_per_cell: int, conditions: Iterable[str] = DEFAULT_CONDITIONS,
                configs: Iterable[str] = DEFAULT_CONFIGS, skills: Iterable[str] = ("intermediate",),
                base_seed: int = 0, time_limit: float = 420.0, scenario: str = "default") -> list[SimTrial]:
    """The cell design: `trials_per_cell` trials for every (condition, config, skill) cell.

    Index-major order (repetition, then skill, config, condition), so that a study stopped half way
    has covered every cell about equally, and each simulated person meets the conditions one after
    the other."""
    conditions = _distinct("conditions", conditions)
    configs = _distinct("configs", [str(c) for c in configs])
    skills = _distinct("skills", skills)
    if trials_per_cell < 0:
        raise ValueError(f"trials_per_cell must be >= 0, got {trials_per_cell}")
    return [SimTrial(condition, config, skill, trial_seed(base_seed, config, skill, index), index,
                     float(time_limit), scenario)
            for index in range(trials_per_cell)
            for skill in skills
            for config in configs
            for condition in conditions]


def plan_controls(plan: Sequence[SimTrial], positive_skill: str = POSITIVE_CONTROL_SKILL,
                  positive_conditions: Iterable[str] = POSITIVE_CONTROL_CONDITIONS,
                  base_seed: int = 0) -> list[SimTrial]:
    """The controls of `plan` (see the module docstring): each of its exp trials again under
    NEGATIVE_CONTROL (same participant, seed, config and position), then `positive_skill` in each
    of `positive_conditions` on each of the plan's configurations (one trial each, cell design,
    the plan's time limit and scenario)."""
    exp = [t for t in plan if t.condition == "exp"]
    if not exp:
        raise ValueError("the negative control repeats the plan's exp trials and it has none; "
                         "add exp to the conditions")
    negative = [replace(t, condition=NEGATIVE_CONTROL) for t in exp]
    positive = plan_trials(1, positive_conditions, _unique(t.config for t in plan), [positive_skill],
                           base_seed, exp[0].time_limit, exp[0].scenario)
    return negative + positive


# One trial ------------------------------------------------------------------------------------------
def trial_row(trial: SimTrial, out_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The summary row of a finished trial, computed from its log: the metrics (``file`` relative
    to `out_dir`, so that rows do not depend on where the study lives), with skill, index, position,
    an empty error and the platform that ran it (`platform_of`). Who, which condition and which
    clutter are the plan's: an exp-nofilter trial's log says exp, the assist condition it ran."""
    out_dir = Path(out_dir)
    path = trial.log_path(out_dir)
    log = read_trial_log(path)
    metrics = log_metrics(log)
    metrics["file"] = path.relative_to(out_dir).as_posix()
    # The study's own fields first, so that the CSV's extra columns keep one order whatever rows exist.
    return {"skill": trial.skill, "index": trial.index, "position": trial.position, "error": None,
            "platform": platform_of(log.metadata), **metrics, **_identity(trial)}


def platform_of(metadata: dict[str, Any]) -> str:
    """What ran a trial, from its log's ``versions``: e.g. "python 3.12.3, numpy 2.5.2, drake 1.51.1,
    cpu AMD EPYC" (logs from before the processor was recorded: without it). A trial's course
    depends on it: two platforms round some sums differently, and a contact-rich simulation grows
    a difference in the last bit into another trial within seconds."""
    versions = metadata.get("versions") or {}
    names = ("python", "numpy", "drake", "cpu") if "cpu" in versions else ("python", "numpy", "drake")
    return ", ".join(f"{name} {versions.get(name) or '?'}" for name in names)


def error_row(trial: SimTrial, error: str) -> dict[str, Any]:
    """The summary row of a failed trial: who and what, the error, no metrics."""
    return {"skill": trial.skill, "index": trial.index, "position": trial.position, "error": error,
            **_identity(trial)}


def _identity(trial: SimTrial) -> dict[str, Any]:
    return {"participant": trial.participant_label, "condition": trial.condition, "config": trial.config,
            "seed": trial.seed, "trial": trial.name}


def run_sim_trial(trial: SimTrial, out_dir: str | os.PathLike[str], device: str = "cpu") -> dict[str, Any]:
    """Runs one trial of the synthetic operator headless and returns its summary row plus wall_s.

    The scenario's assist runs under ``CONDITIONS[trial.condition]``; the operator is told the
    skill spec, its seed (`operator_seed`) and its practice (position - 1 earlier trials in the
    session). The log is written under ``out_dir/.partial/<name>/`` and moved to
    ``trial.log_path(out_dir)`` only once the trial has ended normally, so a crash or a kill never
    leaves a finished-looking log.
    `device`: where the assist's collision kernels run ("cpu" keeps parallel workers off the GPU)."""
    # Imported here: Drake and Warp load only in the processes that simulate.
    from teleop_drake.diagram import make_blocks
    from teleop_drake.operators.registry import InputChoice, make_source_factory
    from teleop_drake.scenario import load_scenario
    from teleop_drake.study.runtime.events import STACKING
    from teleop_drake.study.runtime.trial import TrialSpec, run_trial

    if trial.condition not in CONDITIONS:
        raise ValueError(f"unknown condition '{trial.condition}'; use one of {', '.join(CONDITIONS)}")
    assist = CONDITIONS[trial.condition]
    start = time.perf_counter()
    out_dir = Path(out_dir)
    scenario = load_scenario(trial.scenario).with_assist(device=device, **assist)
    # The seed only matters for config "random"; the fixed configurations have their own.
    blocks = make_blocks(scenario, trial.config, trial.seed)
    factory = make_source_factory(InputChoice("synthetic", skill=trial.skill), blocks,
                                  operator_seed(trial), practice=trial.position - 1)
    spec = TrialSpec(assist["condition"], trial.config, seed=trial.seed,
                     participant=trial.participant_label, trial=trial.name, task=STACKING,
                     time_limit=trial.time_limit)
    partial = out_dir / PARTIAL_DIR / trial.name
    shutil.rmtree(partial, ignore_errors=True)  # debris of a killed earlier attempt
    partial.mkdir(parents=True)
    try:
        result = run_trial(scenario, spec, factory, partial, blocks=blocks)
        final = trial.log_path(out_dir)
        final.parent.mkdir(parents=True, exist_ok=True)
        os.replace(result.path, final)  # atomic: same file system
    finally:
        shutil.rmtree(partial, ignore_errors=True)
        del factory
        gc.collect()  # the diagram is cyclic garbage; let Drake objects die here, on this thread
    return trial_row(trial, out_dir) | {"wall_s": time.perf_counter() - start}


# The study ------------------------------------------------------------------------------------------
def is_done(trial: SimTrial, out_dir: str | os.PathLike[str]) -> bool:
    """Whether the trial's log exists and is complete (the writer closed it)."""
    path = trial.log_path(out_dir)
    if not path.is_file():
        return False
    try:
        return not read_trial_log(path).truncated
    except TrialLogError:
        return False


def _error_line(error: BaseException) -> str:
    """`Type: message`, last line only (a Ray error wraps the original one in `cause`)."""
    cause = getattr(error, "cause", None)
    if isinstance(cause, BaseException):
        error = cause
    text = "".join(traceback.format_exception_only(type(error), error)).strip()
    lines = [line for line in text.splitlines() if line.strip()]
    return lines[-1].strip() if lines else type(error).__name__


def _timed_call(trial_fn: TrialFn, trial: SimTrial, out_dir: Path) -> dict[str, Any]:
    """Runs in the worker: the trial, timed there (queueing excluded)."""
    start = time.perf_counter()
    row = dict(trial_fn(trial, out_dir) or {})
    row.setdefault("wall_s", time.perf_counter() - start)
    return row


def _ray_task(trial_fn: TrialFn, trial: SimTrial, out_dir: str) -> tuple[dict[str, Any], bytes | None]:
    """A Ray task: the trial, and its log's bytes, so that a driver whose out_dir is not shared with
    the node still gets the log."""
    row = _timed_call(trial_fn, trial, Path(out_dir))
    path = trial.log_path(out_dir)
    return row, (path.read_bytes() if path.is_file() else None)


def _write_atomically(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class _Progress:
    """tqdm when it is installed, else one stderr line per trial: ``[k/N] name ok 12.3 s``."""

    def __init__(self, total: int, done: int, enabled: bool):
        self.total, self.count, self.enabled = total, done, enabled
        self.bar = None
        if not enabled:
            return
        try:
            from tqdm import tqdm
        except ImportError:
            if done:
                print(f"[{done}/{total}] already done", file=sys.stderr)
        else:
            self.bar = tqdm(total=total, initial=done, unit="trial", dynamic_ncols=True)

    def update(self, name: str, error: str | None, wall_s: float | None) -> None:
        self.count += 1
        took = f" {wall_s:.1f} s" if wall_s is not None else ""
        line = f"[{self.count}/{self.total}] {name} " + (f"FAILED{took}: {error}" if error else f"ok{took}")
        if not self.enabled:
            if error:  # errors are reported even without progress output
                print(line, file=sys.stderr, flush=True)
            return
        if self.bar is None:
            print(line, file=sys.stderr, flush=True)
            return
        if error:
            self.bar.write(line, file=sys.stderr)
        self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _unique(values: Iterable[Any]) -> list[Any]:
    return list(dict.fromkeys(values))


def study_parameters(trials: Sequence[SimTrial]) -> dict[str, Any]:
    """What defines the study, as far as the plan tells it (no workers, no paths): its conditions
    with the assist settings each runs under, configurations, skills, and each participant's seed
    and condition and configuration orders (by position; controls left out)."""
    sessions: dict[tuple[int, str], list[SimTrial]] = {}
    for t in trials:
        if t.participant >= 0 and t.condition != NEGATIVE_CONTROL:
            sessions.setdefault((t.participant, t.skill), []).append(t)
    participants = []
    for session in sessions.values():  # in plan order
        session = sorted(session, key=lambda t: t.position)
        participants.append({"participant": session[0].participant_label, "seed": session[0].seed,
                             "skill": session[0].skill, "conditions": [t.condition for t in session],
                             "configs": [t.config for t in session]})
    conditions = _unique(t.condition for t in trials)
    return {"n_trials": len(trials),
            "conditions": conditions,
            "condition_settings": {c: CONDITIONS[c] for c in conditions if c in CONDITIONS},
            "configs": _unique(t.config for t in trials),
            "skills": _unique(t.skill for t in trials),
            "skill_values": skill_values(t.skill for t in trials),
            "time_limits": _unique(t.time_limit for t in trials),
            "scenarios": _unique(t.scenario for t in trials),
            "participants": participants}


def skill_values(specs: Iterable[str]) -> dict[str, dict[str, float]]:
    """What each skill spec resolves to, so that a study records the person it ran (a named skill
    such as "calibrated" may be refitted later). A spec the operator would refuse maps to {}."""
    from teleop_drake.operators.person import parse_skill

    values = {}
    for spec in _unique(specs):
        try:
            values[spec] = {k: float(v) for k, v in asdict(parse_skill(spec)).items()}
        except ValueError:
            values[spec] = {}
    return values


def check_resumable(trials: Sequence[SimTrial], out_dir: Path) -> None:
    """Refuses to resume a study in `out_dir` whose skills resolved to other values when it began:
    its finished trials ran another person than the one that would run the rest."""
    try:
        old = json.loads((out_dir / STUDY_JSON).read_text())["parameters"].get("skill_values", {})
    except (OSError, ValueError, KeyError, AttributeError):
        return
    for spec, values in skill_values(t.skill for t in trials).items():
        if spec in old and old[spec] and values and old[spec] != values:
            changed = sorted(k for k in values if old[spec].get(k) != values[k])
            raise ValueError(
                f"the skill '{spec}' has changed since the study in {out_dir} began ({', '.join(changed)}); "
                f"finish it with the old values as a spec, or start a new study with another --out")


def write_study_json(trials: Sequence[SimTrial], out_dir: Path, parameters: dict | None) -> None:
    study = {"format": STUDY_FORMAT, "parameters": study_parameters(trials) | (parameters or {}),
             "trials": [asdict(t) | {"name": t.name} for t in trials]}
    (out_dir / STUDY_JSON).write_text(json.dumps(study, indent=1) + "\n")


def _read_timings(path: Path) -> dict[str, dict[str, str]]:
    try:
        with open(path, newline="") as f:
            return {row["trial"]: row for row in csv.DictReader(f) if row.get("trial")}
    except (OSError, KeyError, csv.Error):
        return {}


def write_outputs(trials: Sequence[SimTrial], rows: dict[str, dict[str, Any]], out_dir: Path,
                  timings: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """summary.csv (planned trials that have a row, by name, without volatile fields) and
    timings.csv (earlier runs' timings kept, this run's replacing them). Returns the summary rows."""
    names = {t.name for t in trials}
    summary = [{k: v for k, v in rows[name].items() if k not in VOLATILE_FIELDS}
               for name in sorted(names & rows.keys())]
    if summary:
        write_metrics_csv(summary, out_dir / SUMMARY_CSV)
    old = _read_timings(out_dir / TIMINGS_CSV)
    merged = {**{k: v for k, v in old.items() if k in names}, **timings}
    if merged:
        with open(out_dir / TIMINGS_CSV, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=["trial", "status", *VOLATILE_FIELDS], restval="",
                                    extrasaction="ignore")
            writer.writeheader()
            writer.writerows(merged[name] for name in sorted(merged))
    return summary


def _import_ray():
    try:
        import ray
    except ImportError as e:
        raise RuntimeError(f"running the study on Ray needs Ray: {RAY_INSTALL_HINT} ({e})") from None
    return ray


def run_study(trials: Sequence[SimTrial], out_dir: str | os.PathLike[str], workers: int = 1,
              trial_fn: TrialFn = run_sim_trial, progress: bool = True, ray_address: str | None = None,
              parameters: dict | None = None, shard: tuple[tuple[int, ...], int] | None = None,
              summary_only: bool = False) -> list[dict[str, Any]]:
    """Runs every trial of `trials` whose complete log is not in `out_dir` yet, and writes
    summary.csv, timings.csv and study.json (see the module docstring).

    `trial_fn(trial, out_dir) -> dict` runs one trial and leaves its complete log at
    ``trial.log_path(out_dir)``; it must be a module-level function (it is pickled to the workers).
    Summary rows are computed from the logs (``trial_row``), so resumed and fresh trials give the
    same rows; only the returned volatile fields (wall_s) are kept from it. A trial that raises is
    reported (its name and the error's last line), recorded with an ``error`` and no metrics, and
    run again on the next resume; the study goes on. Ctrl-C stops it after writing what is done.

    `workers`: 1 runs the trials in this process; more run them in a spawned process pool.
    `ray_address`: run them as Ray tasks instead (one CPU each): "auto" or an address joins a
    cluster (`out_dir` should be shared with its nodes; if it is not, logs are sent back), "local"
    starts a Ray instance here with `workers` CPUs (all of them for workers=1). An already
    initialised Ray is used as it is. `parameters`: what else defines the study, for study.json.
    `shard` (ks, n): run only the pending trials whose place in the plan modulo n is one of ks, so
    that n machines (or fewer, taking several ks each) can share a study, each into its own
    `out_dir` (the logs put together in one `out_dir` and the same command run there make the whole
    study's summary). `summary_only`: run nothing, only write the summary of the trials done so
    far, and study.json (safe beside a runner at work on `out_dir`: it reads only complete logs, and
    leaves timings.csv and .partial/ alone).

    Returns the summary rows (sorted by trial name), with wall_s for the trials run now.
    """
    out_dir = Path(out_dir)
    trials = list(trials)
    names = [t.name for t in trials]
    if len(set(names)) != len(names):
        raise ValueError("the plan names some trials twice")
    out_dir.mkdir(parents=True, exist_ok=True)
    check_resumable(trials, out_dir)
    if summary_only:
        rows = {t.name: trial_row(t, out_dir) for t in trials if is_done(t, out_dir)}
        names = sorted(rows)
        if names:
            write_metrics_csv([rows[name] for name in names], out_dir / SUMMARY_CSV)
        write_study_json(trials, out_dir, parameters)
        return [rows[name] for name in names]
    write_study_json(trials, out_dir, parameters)  # at the start too: an interrupted study keeps its plan

    rows: dict[str, dict[str, Any]] = {}
    pending = []
    for place, trial in enumerate(trials):
        if is_done(trial, out_dir):
            rows[trial.name] = trial_row(trial, out_dir)
        elif shard is None or place % shard[1] in shard[0]:
            pending.append(trial)
    timings: dict[str, dict[str, Any]] = {}
    bar = _Progress(len(rows) + len(pending), len(rows), progress)

    def finished(trial: SimTrial, result: dict[str, Any] | None, error: BaseException | str | None):
        wall_s = None if result is None else result.get("wall_s")
        if error is None:
            if is_done(trial, out_dir):
                rows[trial.name] = trial_row(trial, out_dir) | {k: result[k] for k in VOLATILE_FIELDS
                                                                if k in result}
            else:
                error = f"the trial function left no complete log at {trial.log_path(out_dir)}"
        if error is not None:
            message = error if isinstance(error, str) else _error_line(error)
            rows[trial.name] = error_row(trial, message)
        timings[trial.name] = {"trial": trial.name, "status": "ok" if error is None else "error",
                               "wall_s": "" if wall_s is None else f"{wall_s:.3f}"}
        bar.update(trial.name, rows[trial.name]["error"], wall_s)

    try:
        if not pending:
            pass
        elif ray_address is not None:
            _run_on_ray(pending, out_dir, trial_fn, workers, ray_address, finished)
        elif workers <= 1:
            for trial in pending:
                try:
                    result = _timed_call(trial_fn, trial, out_dir)
                except (Exception, SystemExit) as e:  # KeyboardInterrupt stops the study
                    finished(trial, None, e)
                else:
                    finished(trial, result, None)
        else:
            _run_in_pool(pending, out_dir, trial_fn, workers, finished)
    finally:
        bar.close()
        summary = write_outputs(trials, rows, out_dir, timings)
        write_study_json(trials, out_dir, parameters)
        try:
            (out_dir / PARTIAL_DIR).rmdir()  # only when empty: nothing left in progress
        except OSError:
            pass
    return [row | {k: rows[row["trial"]][k] for k in VOLATILE_FIELDS if k in rows[row["trial"]]}
            for row in summary]


def die_with_parent(parent: int) -> None:
    """Asks Linux to kill this process when its parent (pid `parent`) dies (prctl PR_SET_PDEATHSIG,
    SIGKILL); does nothing elsewhere. A pool worker whose runner was killed would otherwise finish
    its trial and move its log into place while a restarted runner runs that trial again in the
    same directory."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    pr_set_pdeathsig = 1
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    if os.getppid() != parent:  # it died before the request: nobody would send the signal
        os._exit(1)


def _run_in_pool(pending: list[SimTrial], out_dir: Path, trial_fn: TrialFn, workers: int, finished) -> None:
    context = multiprocessing.get_context("spawn")  # Drake and Warp are not fork-safe
    with ProcessPoolExecutor(max_workers=workers, mp_context=context,
                             initializer=die_with_parent, initargs=(os.getpid(),)) as pool:
        futures = {pool.submit(_timed_call, trial_fn, trial, out_dir): (k, trial)
                   for k, trial in enumerate(pending)}
        try:
            remaining = set(futures)
            while remaining:
                done, remaining = wait(remaining, return_when=FIRST_COMPLETED)
                for future in sorted(done, key=lambda f: futures[f][0]):
                    trial = futures[future][1]
                    try:
                        result = future.result()
                    except BaseException as e:  # a worker's error, even its SystemExit
                        finished(trial, None, e)
                    else:
                        finished(trial, result, None)
        except KeyboardInterrupt:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def _run_on_ray(pending: list[SimTrial], out_dir: Path, trial_fn: TrialFn, workers: int,
                ray_address: str, finished) -> None:
    ray = _import_ray()
    started = False
    if not ray.is_initialized():
        if ray_address == "local":
            ray.init(num_cpus=workers if workers > 1 else None)
        else:
            ray.init(address=ray_address)
        started = True
    try:
        task = ray.remote(num_cpus=1)(_ray_task)
        # Absolute: a Ray worker's working directory need not be ours.
        refs = {task.remote(trial_fn, trial, str(out_dir.resolve())): trial for trial in pending}
        try:
            while refs:
                done, _ = ray.wait(list(refs), num_returns=1)
                for ref in done:
                    trial = refs.pop(ref)
                    try:
                        result, data = ray.get(ref)
                    except Exception as e:  # RayTaskError, a lost worker...
                        finished(trial, None, e)
                        continue
                    path = trial.log_path(out_dir)
                    if data is not None and not (path.is_file() and path.read_bytes() == data):
                        _write_atomically(path, data)  # out_dir not shared with that node
                    finished(trial, result, None)
        except KeyboardInterrupt:
            for ref in refs:
                ray.cancel(ref, force=True)
            raise
    finally:
        if started:
            ray.shutdown()


# The command ----------------------------------------------------------------------------------------
def _comma_list(text: str) -> list[str]:
    values = [v.strip() for v in text.split(",") if v.strip()]
    if not values:
        raise argparse.ArgumentTypeError("expected a comma-separated list")
    return values


DESCRIPTION = ("A synthetic user study: the synthetic operator does the stacking task headless. By default "
               "--participants simulated participants each do every condition once, condition order "
               "from a Williams design and configuration order from a Latin square; --trials N runs N "
               "trials of every condition x configuration x skill cell instead. --controls adds the "
               "negative (exp with the collision filter off) and positive (noise-free operator) "
               "controls. Run the same command again to resume.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `teleop-drake simstudy` (its subcommand and this module's `main`)."""
    design = parser.add_mutually_exclusive_group()
    design.add_argument("--participants", type=int, default=None,
                        help="simulated participants, each doing every condition once (the default "
                        "design; default 20)")
    design.add_argument("--trials", type=int, default=None,
                        help="instead of participants: trials per condition x configuration x skill cell")
    parser.add_argument("--conditions", type=_comma_list, default=list(DEFAULT_CONDITIONS),
                        help=f"comma list of {', '.join(CONDITIONS)} (default con,imp,exp)")
    parser.add_argument("--configs", type=_comma_list, default=list(DEFAULT_CONFIGS),
                        help="comma list of clutter configurations 1, 2, 3, random (default 1,2,3; "
                        "with --participants as many as conditions)")
    parser.add_argument("--skill", dest="skills", action="append", default=None, metavar="SPEC",
                        help="the synthetic operator's skill spec, passed on as it is: a name and "
                        "comma-separated overrides, e.g. calibrated,patience=2.0 (default "
                        f"{DEFAULT_SKILL}); repeat it for several skills with --trials")
    parser.add_argument("--controls", action="store_true",
                        help=f"add the controls: each exp trial again as {NEGATIVE_CONTROL} (collision "
                        f"filter off), and skill {POSITIVE_CONTROL_SKILL} in "
                        f"{' and '.join(POSITIVE_CONTROL_CONDITIONS)} on each configuration")
    parser.add_argument("--workers", type=int, default=1,
                        help="parallel trials (processes, or local Ray CPUs; default 1: in this process)")
    parser.add_argument("--out", default="simstudy", help="study directory (default ./simstudy)")
    parser.add_argument("--time-limit", type=float, default=420.0,
                        help="simulated seconds per trial (default 420)")
    parser.add_argument("--seed", type=int, default=0, help="base seed of the simulated people (default 0)")
    parser.add_argument("--scenario", default="default", help="scenario name or YAML path")
    parser.add_argument("--device", choices=("cpu", "auto", "cuda"), default="cpu",
                        help="collision kernels' device in each trial (default cpu)")
    parser.add_argument("--ray", dest="ray_address", default=None, metavar="auto|ADDRESS|local",
                        help="run the trials as Ray tasks: join a cluster (auto or an address) or "
                        f"start one here (local); needs {RAY_INSTALL_HINT}")
    parser.add_argument("--shard", type=parse_shard, default=None, metavar="K[,K...]/N",
                        help="run only the trials whose place in the plan is K modulo N (0 <= K < N; "
                        "several Ks take several shards), to share a study between machines; put "
                        "their trial logs together and run the command without --shard for the "
                        "whole summary")
    parser.add_argument("--summary-only", action="store_true",
                        help="run nothing: write summary.csv of the trials done so far (also while "
                        "another run of the study is at work in --out)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")


def parse_shard(text: str) -> tuple[tuple[int, ...], int]:
    """"K/N" or "K1,K2/N" as ((K1, K2), N), for --shard; an ArgumentTypeError names the form
    otherwise."""
    ks, sep, n = text.partition("/")
    try:
        shard = (tuple(int(k) for k in ks.split(",")), int(n))
    except ValueError:
        shard = None
    if not sep or shard is None or not all(0 <= k < shard[1] for k in shard[0]):
        raise argparse.ArgumentTypeError(
            f"'{text}' is not K/N or K1,K2/N with 0 <= K < N, e.g. 0/4 or 0,3/4")
    return shard


def check_arguments(args) -> None:
    """Raises UsageError naming the first bad option: a count out of range, an unknown condition
    or configuration, a participant design whose configurations do not match its conditions, or
    several skills for one, controls without exp, or a missing synthetic operator or Ray. Skill
    specs are the operator's to check (a bad one fails its trials, each with the operator's
    message)."""
    if args.participants is not None and args.participants < 1:
        raise UsageError("--participants must be at least 1")
    if args.trials is not None and args.trials < 1:
        raise UsageError("--trials must be at least 1")
    if args.workers < 1:
        raise UsageError("--workers must be at least 1")
    if args.time_limit <= 0:
        raise UsageError("--time-limit must be positive")
    bad = [c for c in args.conditions if c not in CONDITIONS]
    if bad:
        raise UsageError(f"unknown condition(s) {', '.join(bad)}; choose from {', '.join(CONDITIONS)}")
    bad = [c for c in args.configs if c not in (*DEFAULT_CONFIGS, "random")]
    if bad:
        raise UsageError(f"unknown configuration(s) {', '.join(bad)}; choose from 1, 2, 3, random")
    for what, values in (("--conditions", args.conditions), ("--configs", args.configs),
                         ("--skill", args.skills or [])):
        if len(set(values)) != len(values):
            raise UsageError(f"{what} repeats a value: {', '.join(values)}")
    if args.trials is None:
        if len(args.configs) != len(args.conditions):
            raise UsageError(f"each participant meets one configuration per condition: give as many "
                             f"--configs as --conditions (got {len(args.configs)} for "
                             f"{len(args.conditions)}), or use --trials")
        if args.skills is not None and len(args.skills) > 1:
            raise UsageError("the participant design takes one --skill; give several with --trials")
    if args.controls and "exp" not in args.conditions:
        raise UsageError("--controls repeats the exp trials with the filter off: add exp to --conditions")
    try:
        import teleop_drake.operators.synthetic  # noqa: F401
    except ImportError as e:
        raise UsageError(f"the synthetic operator (teleop_drake.operators.synthetic) is not available: "
                         f"{e}; reinstall teleop_drake") from None
    if args.ray_address is not None:
        try:
            _import_ray()
        except RuntimeError as e:
            raise UsageError(str(e)) from None


def plan_from_arguments(args) -> tuple[list[SimTrial], dict[str, Any]]:
    """The plan of checked `args` and the design as study.json records it."""
    skills = args.skills or [DEFAULT_SKILL]
    if args.trials is None:
        n = 20 if args.participants is None else args.participants
        trials = plan_participants(n, args.conditions, args.configs, skills[0], args.seed,
                                   args.time_limit, args.scenario)
        design = {"kind": "participants", "n_participants": n, "conditions": args.conditions,
                  "configs": args.configs, "skill": skills[0],
                  "condition_orders": "Williams design, order p mod its length",
                  "config_orders": "cyclic Latin square, row (p // Williams orders) mod its length"}
    else:
        trials = plan_trials(args.trials, args.conditions, args.configs, skills, args.seed,
                             args.time_limit, args.scenario)
        design = {"kind": "cells", "trials_per_cell": args.trials, "conditions": args.conditions,
                  "configs": args.configs, "skills": skills}
    controls = None
    if args.controls:
        extra = plan_controls(trials, base_seed=args.seed)
        controls = {"negative": {"condition": NEGATIVE_CONTROL, "repeats": "exp",
                                 "settings": CONDITIONS[NEGATIVE_CONTROL],
                                 "n_trials": sum(t.condition == NEGATIVE_CONTROL for t in extra)},
                    "positive": {"skill": POSITIVE_CONTROL_SKILL,
                                 "conditions": list(POSITIVE_CONTROL_CONDITIONS),
                                 "n_trials": sum(t.condition != NEGATIVE_CONTROL for t in extra)}}
        trials += extra
    return trials, {"design": design, "controls": controls, "base_seed": args.seed,
                    "time_limit": args.time_limit, "scenario": args.scenario, "device": args.device}


def run(args) -> int:
    """`teleop-drake simstudy` with parsed `args`: exit status 0 when every trial is done, 1 when
    some failed. Raises UsageError for bad arguments or a missing synthetic operator or Ray."""
    check_arguments(args)
    trials, parameters = plan_from_arguments(args)
    out = Path(args.out)
    trial_fn = run_sim_trial if args.device == "cpu" else _DEVICE_TRIAL_FNS[args.device]
    print(f"teleop-drake simstudy: {len(trials)} trials into {out}", file=sys.stderr)
    rows = run_study(trials, out, workers=args.workers, trial_fn=trial_fn, progress=not args.quiet,
                     ray_address=args.ray_address, parameters=parameters, shard=args.shard,
                     summary_only=args.summary_only)
    table_rows = [{"completion": None, "completion_time": None, "pick_failures": None,
                   "place_failures": None, "assist_engagements": None, "assist_time": None, **row}
                  for row in rows]
    print(format_metrics_table(table_rows))
    failed = [row for row in rows if row.get("error")]
    for row in failed:
        print(f"failed: {row['trial']}: {row['error']}", file=sys.stderr)
    print(f"teleop-drake simstudy: {len(rows) - len(failed)}/{len(trials)} trials done; "
          f"summary in {out / SUMMARY_CSV}", file=sys.stderr)
    return 1 if failed else 0


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m teleop_drake.study.runtime.simstudy`, as `teleop-drake simstudy`; a bad argument
    exits with status 2 and the usage."""
    return run_script("teleop-drake simstudy", DESCRIPTION, add_arguments, run, argv)


def run_sim_trial_auto(trial: SimTrial, out_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """run_sim_trial with the collision kernels on "auto" (picklable, for the workers)."""
    return run_sim_trial(trial, out_dir, device="auto")


def run_sim_trial_cuda(trial: SimTrial, out_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """run_sim_trial with the collision kernels on "cuda" (picklable, for the workers)."""
    return run_sim_trial(trial, out_dir, device="cuda")


_DEVICE_TRIAL_FNS = {"auto": run_sim_trial_auto, "cuda": run_sim_trial_cuda}


if __name__ == "__main__":
    sys.exit(main())
