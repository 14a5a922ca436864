"""Trial logs and the Arrow append log under them: round trip, tolerance of cut files (a killed
writer), reopening to append, and input errors."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pyarrow as pa
import pytest

from teleop_drake.study.data.arrow_log import ArrowAppendLog, ArrowLogError, encode_metadata, read_stream
from teleop_drake.study.data.trial_log import TrialLogError, TrialLogWriter, encode_events, read_trial_log

METADATA = {"participant": "P03", "condition": "EXP", "config": "2", "seed": 7,
            "versions": {"drake": "1.51.1"}}


def _row(i: int) -> dict:
    return {
        "t": 0.1 * i,
        "q": np.linspace(0.0, 1.0, 7) + i,
        "step": i,
        "grasped": i % 3 == 0,
        "mode": "assist" if i % 2 else "free",
        "events": encode_events([{"code": "pickt", "block": "blue_1"}] if i == 4 else [], t=0.1 * i),
    }


def _write(path, n: int, flush_period: float = 0.25) -> None:
    with TrialLogWriter(path, METADATA, flush_period=flush_period) as writer:
        for i in range(n):
            writer.write_row(_row(i))


def test_round_trip(tmp_path):
    path = tmp_path / "trial.arrows"
    _write(path, 20)
    log = read_trial_log(path)
    assert not log.truncated
    assert log.metadata == METADATA
    assert log.table.num_rows == 20
    schema = log.table.schema
    assert schema.field("t").type == pa.float64()
    assert schema.field("q").type == pa.list_(pa.float32(), 7)
    assert schema.field("step").type == pa.int64()
    assert schema.field("grasped").type == pa.bool_()
    assert schema.field("mode").type == pa.string()
    assert schema.field("events").type == pa.list_(pa.string())
    np.testing.assert_allclose(log.column("t"), 0.1 * np.arange(20))
    q = log.column("q")
    assert q.shape == (20, 7) and q.dtype == np.float32
    np.testing.assert_allclose(q, np.linspace(0.0, 1.0, 7)[None, :] + np.arange(20)[:, None], rtol=1e-6)
    assert log.column("step").tolist() == list(range(20))
    assert log.column("grasped").tolist() == [i % 3 == 0 for i in range(20)]
    assert log.column("mode")[1] == "assist"
    assert log.events == [{"t": pytest.approx(0.4), "code": "pickt", "block": "blue_1"}]
    # Rows were written in several batches (flush_period 0.25 s of t, rows every 0.1 s).
    assert len(log.table.to_batches()) > 3
    with pytest.raises(KeyError, match="no column 'nope'"):
        log.column("nope")


def test_empty_trial_keeps_metadata(tmp_path):
    path = tmp_path / "empty.arrows"
    TrialLogWriter(path, METADATA).close()
    log = read_trial_log(path)
    assert log.metadata == METADATA and log.table.num_rows == 0 and not log.truncated
    assert log.events == []


def test_truncation_anywhere_yields_a_prefix(tmp_path):
    path = tmp_path / "trial.arrows"
    _write(path, 12, flush_period=0.15)
    data = path.read_bytes()
    full = read_trial_log(path).table
    # The stream opens with the schema message: 0xFFFFFFFF, its int32 length, then the message.
    schema_end = 8 + int.from_bytes(data[4:8], "little")
    cut_path = tmp_path / "cut.arrows"
    previous_rows = 0
    for cut in range(len(data)):  # every byte offset (a few thousand)
        cut_path.write_bytes(data[:cut])
        if cut < schema_end:
            with pytest.raises(TrialLogError, match=f"{cut_path} holds no readable data"):
                read_trial_log(cut_path)
            continue
        log = read_trial_log(cut_path)
        assert log.truncated
        assert log.metadata == METADATA
        assert log.table.equals(full.slice(0, log.table.num_rows))
        assert log.table.num_rows >= previous_rows
        previous_rows = log.table.num_rows
    assert previous_rows == 12  # a cut inside the end marker keeps every row
    # A cut exactly between batches reads cleanly in pyarrow; without the end marker it is truncated.
    cut_path.write_bytes(data[:-8])
    log = read_trial_log(cut_path)
    assert log.truncated and log.table.equals(full)


def test_killed_writer_leaves_a_readable_log(tmp_path):
    path = tmp_path / "killed.arrows"
    flush_period = 0.2
    # Rows carry t = wall seconds since the child's start, which it also stores in the metadata.
    script = textwrap.dedent(f"""
        import sys, time
        import numpy as np
        from teleop_drake.study.data.trial_log import TrialLogWriter
        start = time.time()
        writer = TrialLogWriter({str(path)!r}, {{"start": start}}, flush_period={flush_period})
        i = 0
        while True:
            t = time.time() - start
            writer.write_row({{"t": t, "q": np.full(7, i, dtype=float), "events": []}})
            if i == 0:
                print("ready", flush=True)
            i += 1
            time.sleep(0.005)
    """)
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "ready"
        time.sleep(1.5)
        child.send_signal(signal.SIGKILL)
        kill_time = time.time()
    finally:
        child.kill()
        child.wait()
    log = read_trial_log(path)
    assert log.truncated
    t = log.column("t")
    assert len(t) > 0 and np.all(np.diff(t) > 0)
    np.testing.assert_array_equal(log.column("q")[:, 0], np.arange(len(t)))
    kill_t = kill_time - log.metadata["start"]
    # At most the last unflushed batch (flush_period of t) is lost; 0.5 s of slack for scheduling.
    assert kill_t - flush_period - 0.5 < t[-1] <= kill_t


def test_mismatched_keys(tmp_path):
    writer = TrialLogWriter(tmp_path / "bad.arrows", {})
    writer.write_row({"t": 0.0, "x": 1.0})
    with pytest.raises(ValueError, match=r"missing key\(s\) \['x'\]"):
        writer.write_row({"t": 0.1})
    with pytest.raises(ValueError, match=r"extra key\(s\) \['y'\]"):
        writer.write_row({"t": 0.1, "x": 1.0, "y": 2})
    with pytest.raises(TypeError, match="column 'x'"):
        writer.write_row({"t": 0.1, "x": "one"})
    writer.write_row({"t": 0.2, "x": 2.0})  # a rejected row leaves the columns aligned
    writer.close()
    assert read_trial_log(tmp_path / "bad.arrows").column("x").tolist() == [1.0, 2.0]


def test_bad_inputs(tmp_path):
    with pytest.raises(ValueError, match="time column 't'"):
        TrialLogWriter(tmp_path / "a.arrows", {}).write_row({"x": 1.0})
    writer = TrialLogWriter(tmp_path / "b.arrows", {})
    writer.write_row({"t": 0.0, "q": np.zeros(3)})
    with pytest.raises(ValueError, match=r"column 'q'.*shape \(3,\)"):
        writer.write_row({"t": 0.1, "q": np.zeros(4)})
    with pytest.raises(TypeError, match="column 'm'"):
        TrialLogWriter(tmp_path / "c.arrows", {}).write_row({"t": 0.0, "m": np.zeros((2, 2))})
    with pytest.raises(TypeError, match="not JSON"):
        TrialLogWriter(tmp_path / "d.arrows", {"f": object()})
    with pytest.raises(ValueError, match="no 'code'"):
        encode_events([{"t": 1.0}])
    with pytest.raises(ValueError, match="no 't'"):
        encode_events([{"code": "drop"}])


def test_unreadable_files(tmp_path):
    missing = tmp_path / "missing.arrows"
    with pytest.raises(TrialLogError, match=f"{missing}.*does not exist"):
        read_trial_log(missing)
    junk = tmp_path / "junk.arrows"
    junk.write_bytes(b"not an arrow stream at all")
    with pytest.raises(TrialLogError, match=f"{junk} holds no readable data"):
        read_trial_log(junk)
    empty = tmp_path / "empty.arrows"
    empty.write_bytes(b"")
    with pytest.raises(TrialLogError, match="holds no readable data"):
        read_trial_log(empty)


# -- the Arrow append log ---------------------------------------------------------------------

LOG_SCHEMA = pa.schema(
    [("t", pa.float64()), ("q", pa.list_(pa.float32(), 3)), ("tags", pa.list_(pa.string()))],
    metadata=encode_metadata({"participant": "P03"}))


def _batch(i: int, rows: int = 3) -> pa.RecordBatch:
    q = pa.FixedSizeListArray.from_arrays(pa.array(np.full(3 * rows, i, dtype=np.float32)), 3)
    return pa.record_batch([pa.array([i + k / rows for k in range(rows)]), q,
                            pa.array([[f"b{i}"]] * rows, type=pa.list_(pa.string()))], schema=LOG_SCHEMA)


def _batch_ends(n: int) -> list[int]:
    """Byte offsets at which the schema and each of n batches end."""
    ends = [len(LOG_SCHEMA.serialize())]
    for i in range(n):
        ends.append(ends[-1] + len(_batch(i).serialize()))
    return ends


def test_the_log_is_pyarrows_own_stream(tmp_path):
    path = tmp_path / "log.arrows"
    with ArrowAppendLog(path, LOG_SCHEMA) as log:
        for i in range(3):
            log.append(_batch(i))
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, LOG_SCHEMA) as writer:
        for i in range(3):
            writer.write_batch(_batch(i))
    assert path.read_bytes() == sink.getvalue().to_pybytes()
    assert pa.ipc.open_stream(path).read_all().equals(pa.Table.from_batches([_batch(i) for i in range(3)]))


def test_a_killed_log_reads_back_every_complete_batch(tmp_path):
    path = tmp_path / "log.arrows"
    log = ArrowAppendLog(path, LOG_SCHEMA)
    for i in range(4):
        log.append(_batch(i))
    # Not closed (a killed writer): every batch is already with the OS, no end-of-stream marker.
    contents = read_stream(path)
    assert contents.truncated and contents.metadata == {"participant": "P03"}
    assert [b.equals(_batch(i)) for i, b in enumerate(contents.batches)] == [True] * 4
    log.close()
    data = path.read_bytes()
    ends = _batch_ends(4)
    assert len(data) == ends[-1] + 8  # then the end-of-stream marker
    cut_path = tmp_path / "cut.arrows"
    for cut in range(ends[0], len(data)):  # bytes cut off the end, down to the bare schema
        cut_path.write_bytes(data[:cut])
        contents = read_stream(cut_path)
        complete = sum(end <= cut for end in ends[1:])
        assert len(contents.batches) == complete and contents.complete_length == ends[complete]
        assert contents.truncated
    assert not read_stream(path).truncated


@pytest.mark.parametrize("cut", [0, 3, 8, 20, 100])  # bytes cut off the end of a closed log
def test_reopening_appends_after_the_earlier_batches(tmp_path, cut):
    path = tmp_path / "log.arrows"
    with ArrowAppendLog(path, LOG_SCHEMA) as log:
        for i in range(3):
            log.append(_batch(i))
    data = path.read_bytes()
    path.write_bytes(data[:len(data) - cut])
    kept = 3 if cut <= 8 else 2  # up to 8 bytes: the end marker only; more: the last batch is torn
    # Reopened with other metadata: the file's, in its schema message, is kept.
    schema = LOG_SCHEMA.with_metadata(encode_metadata({"participant": "someone else"}))
    with ArrowAppendLog(path, schema) as log:
        assert len(log.existing.batches) == kept and log.existing.truncated == (cut > 0)
        assert log.existing.metadata == {"participant": "P03"}
        log.append(_batch(7))
    contents = read_stream(path)
    assert not contents.truncated and contents.metadata == {"participant": "P03"}
    expected = [_batch(i) for i in range(kept)] + [_batch(7)]
    assert pa.ipc.open_stream(path).read_all().equals(pa.Table.from_batches(expected))


def test_reopening_a_stream_written_by_pyarrow_appends_to_it(tmp_path):
    """Logs written before the append log (by pyarrow's stream writer), closed or killed, read and reopen."""
    for closed in (True, False):
        path = tmp_path / f"old_{closed}.arrows"
        with open(path, "wb") as file:
            writer = pa.ipc.new_stream(file, LOG_SCHEMA)
            writer.write_batch(_batch(0))
            if closed:
                writer.close()
        assert read_stream(path).truncated != closed
        with ArrowAppendLog(path, LOG_SCHEMA) as log:
            log.append(_batch(1))
        assert pa.ipc.open_stream(path).read_all().equals(pa.Table.from_batches([_batch(0), _batch(1)]))


def test_reopening_with_other_columns_is_refused_and_leaves_the_file(tmp_path):
    path = tmp_path / "log.arrows"
    with ArrowAppendLog(path, LOG_SCHEMA) as log:
        log.append(_batch(0))
    data = path.read_bytes()
    other = pa.schema([("t", pa.int64()), ("q", pa.list_(pa.float32(), 3)), ("mode", pa.string())])
    with pytest.raises(ArrowLogError) as error:
        ArrowAppendLog(path, other)
    message = str(error.value)
    assert str(path) in message and "move" in message
    assert "lacks ['mode']" in message and "['tags'] besides" in message
    assert "t (double, not int64)" in message
    reordered = pa.schema([LOG_SCHEMA.field("q"), LOG_SCHEMA.field("t"), LOG_SCHEMA.field("tags")])
    with pytest.raises(ArrowLogError, match="the same columns in another order"):
        ArrowAppendLog(path, reordered)
    assert path.read_bytes() == data  # nothing cut
    path.write_bytes(data[:10])  # a torn schema: nothing to append to
    with pytest.raises(ArrowLogError, match=f"{path} holds no readable data.*remove it"):
        ArrowAppendLog(path, LOG_SCHEMA)


def test_bad_batches_and_columns_are_refused(tmp_path):
    path = tmp_path / "log.arrows"
    log = ArrowAppendLog(path, LOG_SCHEMA)
    with pytest.raises(ValueError, match=f"cannot go into {path}"):
        log.append(pa.record_batch([pa.array([1.0])], names=["t"]))
    log.close()
    log.close()  # a second close does nothing
    with pytest.raises(ValueError, match=f"{path} is closed; open it again"):
        log.append(_batch(0))
    assert read_stream(path).batches == []
    dictionary = pa.schema([("mode", pa.list_(pa.dictionary(pa.int8(), pa.string())))])
    with pytest.raises(ValueError, match="dictionary-encoded columns.*dictionary_decode"):
        ArrowAppendLog(tmp_path / "dictionary.arrows", dictionary)


def test_a_trial_log_starts_afresh_over_an_earlier_one(tmp_path):
    """A trial run again (its first run killed) overwrites the old log rather than appending to it."""
    path = tmp_path / "trial.arrows"
    _write(path, 12)
    path.write_bytes(path.read_bytes()[:-30])
    _write(path, 5)
    log = read_trial_log(path)
    assert log.table.num_rows == 5 and not log.truncated
