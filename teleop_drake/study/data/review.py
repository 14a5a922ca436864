"""`teleop-drake metrics`, `teleop-drake replay` and `teleop-drake labels`: looking back at trial
logs, and coding their events by hand."""

from __future__ import annotations

import sys
from pathlib import Path

from teleop_drake.errors import UsageError


def write_metrics(logs: list[str], csv: str | None = None) -> Path:
    """Prints the per-trial metrics of `logs` (trial logs or directories of them) as a table and
    writes them as CSV to `csv` (default: metrics.csv in the first directory given, or beside the
    first log); returns the CSV's path. UsageError when a path is missing or holds no logs."""
    from teleop_drake.study.data.metrics import format_metrics_table, metrics_for_logs, write_metrics_csv
    from teleop_drake.study.data.trial_log import TrialLogError

    for path in logs:
        if not Path(path).exists():
            raise UsageError(f"{path} does not exist.")
    try:
        rows = metrics_for_logs(logs)
    except TrialLogError as e:
        raise UsageError(str(e)) from None
    if not rows:
        raise UsageError(f"no trial logs (*.arrows) found in {' '.join(logs)}.")
    first = Path(logs[0])
    csv_path = Path(csv) if csv else (first if first.is_dir() else first.parent) / "metrics.csv"
    write_metrics_csv(rows, csv_path)
    print(format_metrics_table(rows))
    print(f"wrote {csv_path}", file=sys.stderr)
    return csv_path


def replay_log(log_path: str, html: str | None = None, stride: int | None = None,
               port: int | None = None) -> None:
    """Replays a trial log in Meshcat (on `port`, default 7000) from the study's workspace camera:
    with `html`, an animation of every `stride`-th row (default: 10 frames per second) written as
    a self-contained page; else served until Ctrl-C inside the coding page (`labels.page`, on the
    next port), where a coder scrubs, plays, and codes the events. UsageError for a bad stride,
    an unreadable log or a busy port."""
    from teleop_drake.run import busy_port_message, port_is_free, start_meshcat
    from teleop_drake.study.data.labels.codes import automatic_labels
    from teleop_drake.study.data.labels.page import CodingPage
    from teleop_drake.study.data.replay import Replay
    from teleop_drake.study.data.trial_log import TrialLogError, read_trial_log

    if stride is not None and stride < 1:
        raise UsageError("--stride must be at least 1.")
    base = port or 7000
    wanted = {base: "the replay's Meshcat", **({} if html else {base + 1: "the coding page"})}
    for busy, what in wanted.items():  # all before the Meshcat takes its port
        if not port_is_free("localhost", busy):
            raise UsageError(busy_port_message("localhost", base, busy, what, wanted))
    try:
        log = read_trial_log(log_path)
        if log.truncated:
            print(f"teleop-drake: {log_path} ends early (the run was killed?); replaying "
                  f"{log.table.num_rows} rows.", file=sys.stderr)
        meshcat = start_meshcat("localhost", base, what=wanted[base], wanted=wanted)
        replay = Replay(log, meshcat)
    except TrialLogError as e:
        raise UsageError(str(e)) from None
    if html:
        replay.record(stride or max(1, round(0.1 / log.metadata.get("log_period", 0.05))))
        Path(html).write_text(meshcat.StaticHtml())
        print(f"wrote {html}: open it in a browser, play or scrub under Animations.")
        return
    page = CodingPage(log_path, meshcat.web_url(), float(replay.t[-1]), automatic_labels(log),
                      port=base + 1).start()
    print(f"teleop-drake: coding page of {log_path} at {page.url} (the scene alone at "
          f"{meshcat.web_url()}). Ctrl-C ends.", file=sys.stderr)
    replay.show(0)
    try:
        while True:  # poses on this thread, the Meshcat's: the page only asks for a time
            t = page.take_seek(timeout=1.0)
            if t is not None:
                replay.show(replay.row_at(t))
    finally:
        page.stop()


def export_labels(log_path: str, out: str) -> Path:
    """Writes the automatic labels of the trial log `log_path` as the ELAN file `out` (one tier per
    code family, see `labels.files`); returns its path. UsageError for an unreadable log or a
    destination that is not an .eaf."""
    from teleop_drake.study.data.labels.codes import automatic_labels
    from teleop_drake.study.data.labels.files import write_eaf
    from teleop_drake.study.data.trial_log import TrialLogError, read_trial_log

    if Path(out).suffix.lower() != ".eaf":
        raise UsageError(f"{out}: ELAN files end in .eaf; name the output e.g. {Path(out).stem}.eaf.")
    try:
        log = read_trial_log(log_path)
    except TrialLogError as e:
        raise UsageError(str(e)) from None
    labels = automatic_labels(log)
    path = write_eaf(out, labels, Path(log_path).name)
    print(f"wrote {path}: {len(labels)} labels of {log_path}", file=sys.stderr)
    return path


def print_agreement(logs: list[str], coders: list[str], tolerance: float) -> None:
    """Prints the agreement of the automatic labels of `logs` with each coder and between coders
    (`labels.agreement`). UsageError for a missing log or coder file, or a bad tolerance."""
    from teleop_drake.study.data.labels.agreement import agreement, format_agreement
    from teleop_drake.study.data.labels.files import LabelsError
    from teleop_drake.study.data.trial_log import TrialLogError

    try:
        comparisons = agreement(logs, coders, tolerance)
    except (LabelsError, TrialLogError) as e:
        raise UsageError(str(e)) from None
    print(format_agreement(comparisons))
