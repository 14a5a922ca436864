"""The batch runner of a synthetic user study: many headless trials of the synthetic operator, one
per (condition, clutter configuration, skill, repetition), in parallel, resumable.

Layout of a study directory::

    study.json          the plan (every trial) and the parameters that define the study
    trials/*.arrows     one complete trial log per finished trial (``SimTrial.log_path``)
    .partial/           trials in progress (a killed run leaves its debris here, never in trials/)
    summary.csv         one metrics row per planned trial, sorted by trial name; failed trials carry
                        an ``error`` and no metrics. Nothing in it depends on the machine or the
                        clock, so a study interrupted and resumed gives the same file as one that ran
                        straight through
    timings.csv         the volatile part: wall-clock seconds per trial run

The design is paired: the same simulated person (skill, seed) meets every condition on the same
clutter, so conditions are compared within subjects. Seeds depend on (base seed, config, skill,
repetition) only, so raising ``--trials`` later extends a study without changing its first trials.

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
import shutil
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from teleop_drake.errors import UsageError, run_script
from teleop_drake.study.data.metrics import format_metrics_table, metrics_for_logs, write_metrics_csv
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
RAY_INSTALL_HINT = "pip install 'teleop_drake[ray]'"

TrialFn = Callable[["SimTrial", Path], dict]


@dataclass(frozen=True)
class SimTrial:
    """One trial of the synthetic study: a simulated person (skill, seed) doing the stacking task
    on clutter `config` under `condition`; `index` is the repetition within its cell."""

    condition: str
    config: str
    skill: str
    seed: int
    index: int
    time_limit: float = 420.0  # simulated seconds
    scenario: str = "default"  # scenario name or path (load_scenario)

    @property
    def name(self) -> str:
        """A stable file stem, unique within a study."""
        return f"sim_{self.condition}_c{self.config}_{self.skill}_r{self.index:03d}_s{self.seed}"

    def log_path(self, out_dir: str | os.PathLike[str]) -> Path:
        return Path(out_dir) / TRIALS_DIR / f"{self.name}{LOG_SUFFIX}"


def trial_seed(base_seed: int, config: str, skill: str, index: int) -> int:
    """The simulated person's seed for repetition `index` of (config, skill): independent of the
    condition (the paired design), stable across runs and Python processes (no `hash()`), in
    [0, 2**31), and distinct across indices of the same (config, skill) (an odd stride modulo 2**31
    is a bijection)."""
    digest = hashlib.sha256(f"{int(base_seed)}|{config}|{skill}".encode()).digest()
    base = int.from_bytes(digest[:4], "big")
    return (base + int(index) * 0x9E3779B1) % 2**31


def plan_trials(trials_per_cell: int, conditions: Iterable[str] = DEFAULT_CONDITIONS,
                configs: Iterable[str] = DEFAULT_CONFIGS, skills: Iterable[str] = ("intermediate",),
                base_seed: int = 0, time_limit: float = 420.0, scenario: str = "default") -> list[SimTrial]:
    """`trials_per_cell` trials for every (condition, config, skill) cell.

    Index-major order (repetition, then skill, config, condition), so that a study stopped half way
    has covered every cell about equally, and each simulated person meets the conditions one after
    the other."""
    conditions, configs, skills = list(conditions), [str(c) for c in configs], list(skills)
    if trials_per_cell < 0:
        raise ValueError(f"trials_per_cell must be >= 0, got {trials_per_cell}")
    for what, values in (("conditions", conditions), ("configs", configs), ("skills", skills)):
        if not values:
            raise ValueError(f"no {what} given")
        if len(set(values)) != len(values):
            raise ValueError(f"repeated {what}: {values}")
    return [SimTrial(condition, config, skill, trial_seed(base_seed, config, skill, index), index,
                     float(time_limit), scenario)
            for index in range(trials_per_cell)
            for skill in skills
            for config in configs
            for condition in conditions]


# One trial ------------------------------------------------------------------------------------------
def trial_row(trial: SimTrial, out_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The summary row of a finished trial, computed from its log: the metrics (``file`` relative
    to `out_dir`, so that rows do not depend on where the study lives), with skill, index and an
    empty error."""
    out_dir = Path(out_dir)
    path = trial.log_path(out_dir)
    (metrics,) = metrics_for_logs([path])
    metrics["file"] = path.relative_to(out_dir).as_posix()
    # The study's own fields first, so that the CSV's extra columns keep one order whatever rows exist.
    row: dict[str, Any] = {"skill": trial.skill, "index": trial.index, "error": None, **metrics}
    for key, value in _identity(trial).items():
        row.setdefault(key, value)
    return row


def error_row(trial: SimTrial, error: str) -> dict[str, Any]:
    """The summary row of a failed trial: who and what, the error, no metrics."""
    return {"skill": trial.skill, "index": trial.index, "error": error, **_identity(trial)}


def _identity(trial: SimTrial) -> dict[str, Any]:
    return {"participant": f"sim-{trial.skill}", "condition": trial.condition, "config": trial.config,
            "seed": trial.seed, "trial": trial.name}


def run_sim_trial(trial: SimTrial, out_dir: str | os.PathLike[str], device: str = "cpu") -> dict[str, Any]:
    """Runs one trial of the synthetic operator headless and returns its summary row plus wall_s.

    The log is written under ``out_dir/.partial/<name>/`` and moved to ``trial.log_path(out_dir)``
    only once the trial has ended normally, so a crash or a kill never leaves a finished-looking
    log. `device`: where the assist's collision kernels run ("cpu" keeps parallel workers off the
    GPU)."""
    # Imported here: Drake and Warp load only in the processes that simulate.
    from teleop_drake.diagram import make_blocks
    from teleop_drake.operators.registry import InputChoice, make_source_factory
    from teleop_drake.scenario import load_scenario
    from teleop_drake.study.runtime.events import STACKING
    from teleop_drake.study.runtime.trial import TrialSpec, run_trial

    start = time.perf_counter()
    out_dir = Path(out_dir)
    scenario = load_scenario(trial.scenario).with_assist(device=device, condition=trial.condition)
    # The seed only matters for config "random"; the fixed configurations have their own.
    blocks = make_blocks(scenario, trial.config, trial.seed)
    factory = make_source_factory(InputChoice("synthetic", skill=trial.skill), blocks, trial.seed)
    spec = TrialSpec(trial.condition, trial.config, seed=trial.seed, participant=f"sim-{trial.skill}",
                     trial=trial.name, task=STACKING, time_limit=trial.time_limit)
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
    """What defines the study, as far as the plan tells it (no workers, no paths)."""
    return {"n_trials": len(trials),
            "conditions": _unique(t.condition for t in trials),
            "configs": _unique(t.config for t in trials),
            "skills": _unique(t.skill for t in trials),
            "time_limits": _unique(t.time_limit for t in trials),
            "scenarios": _unique(t.scenario for t in trials)}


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
              parameters: dict | None = None) -> list[dict[str, Any]]:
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

    Returns the summary rows (sorted by trial name), with wall_s for the trials run now.
    """
    out_dir = Path(out_dir)
    trials = list(trials)
    names = [t.name for t in trials]
    if len(set(names)) != len(names):
        raise ValueError("the plan names some trials twice")
    out_dir.mkdir(parents=True, exist_ok=True)
    write_study_json(trials, out_dir, parameters)  # at the start too: an interrupted study keeps its plan

    rows: dict[str, dict[str, Any]] = {}
    pending = []
    for trial in trials:
        if is_done(trial, out_dir):
            rows[trial.name] = trial_row(trial, out_dir)
        else:
            pending.append(trial)
    timings: dict[str, dict[str, Any]] = {}
    bar = _Progress(len(trials), len(trials) - len(pending), progress)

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


def _run_in_pool(pending: list[SimTrial], out_dir: Path, trial_fn: TrialFn, workers: int, finished) -> None:
    context = multiprocessing.get_context("spawn")  # Drake and Warp are not fork-safe
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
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


DESCRIPTION = ("A synthetic user study: the synthetic operator does the stacking task headless, every "
               "condition x configuration x skill, --trials times each (paired: the same simulated "
               "person meets every condition). Run the same command again to resume.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `teleop-drake simstudy` (its subcommand and this module's `main`)."""
    parser.add_argument("--trials", type=int, default=1, help="trials per cell (default 1)")
    parser.add_argument("--conditions", type=_comma_list, default=list(DEFAULT_CONDITIONS),
                        help="comma list of con, imp, exp (default all)")
    parser.add_argument("--configs", type=_comma_list, default=list(DEFAULT_CONFIGS),
                        help="comma list of clutter configurations 1, 2, 3, random (default 1,2,3)")
    parser.add_argument("--skill", "--skills", dest="skills", type=_comma_list, default=["intermediate"],
                        help="comma list of synthetic skill levels (default intermediate)")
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
    parser.add_argument("--quiet", action="store_true", help="no progress output")


def check_arguments(args) -> None:
    """Raises UsageError naming the first bad option: a count out of range, an unknown condition,
    configuration or skill, or a missing synthetic operator or Ray."""
    if args.trials < 1:
        raise UsageError("--trials must be at least 1")
    if args.workers < 1:
        raise UsageError("--workers must be at least 1")
    if args.time_limit <= 0:
        raise UsageError("--time-limit must be positive")
    bad = [c for c in args.conditions if c not in DEFAULT_CONDITIONS]
    if bad:
        raise UsageError(f"unknown condition(s) {', '.join(bad)}; "
                         f"choose from {', '.join(DEFAULT_CONDITIONS)}")
    bad = [c for c in args.configs if c not in (*DEFAULT_CONFIGS, "random")]
    if bad:
        raise UsageError(f"unknown configuration(s) {', '.join(bad)}; choose from 1, 2, 3, random")
    try:
        from teleop_drake.operators.synthetic import SKILLS
    except ImportError as e:
        raise UsageError(f"the synthetic operator (teleop_drake.operators.synthetic) is not available: "
                         f"{e}; reinstall teleop_drake") from None
    bad = [s for s in args.skills if s not in SKILLS]
    if bad:
        raise UsageError(f"unknown skill(s) {', '.join(bad)}; choose from {', '.join(SKILLS)}")
    if args.ray_address is not None:
        try:
            _import_ray()
        except RuntimeError as e:
            raise UsageError(str(e)) from None


def run(args) -> int:
    """`teleop-drake simstudy` with parsed `args`: exit status 0 when every trial is done, 1 when
    some failed. Raises UsageError for bad arguments or a missing synthetic operator or Ray."""
    check_arguments(args)
    trials = plan_trials(args.trials, args.conditions, args.configs, args.skills, args.seed,
                         args.time_limit, args.scenario)
    parameters = {"trials_per_cell": args.trials, "conditions": args.conditions, "configs": args.configs,
                  "skills": args.skills, "base_seed": args.seed, "time_limit": args.time_limit,
                  "scenario": args.scenario, "device": args.device}
    out = Path(args.out)
    trial_fn = run_sim_trial if args.device == "cpu" else _DEVICE_TRIAL_FNS[args.device]
    print(f"teleop-drake simstudy: {len(trials)} trials into {out}", file=sys.stderr)
    rows = run_study(trials, out, workers=args.workers, trial_fn=trial_fn, progress=not args.quiet,
                     ray_address=args.ray_address, parameters=parameters)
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
