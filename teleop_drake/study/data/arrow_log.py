"""A crash-safe, appendable Arrow IPC stream file: the one storage format of trial logs
(:mod:`trial_log`) and questionnaire answers (:mod:`teleop_drake.study.questionnaires.items`).

The file is a plain Arrow IPC stream, byte for byte what ``pyarrow.ipc.new_stream`` writes: a
schema message, record batches, and the end-of-stream marker after a clean close. Any Arrow reader
opens it (``pyarrow.ipc.open_stream``, ``polars.read_ipc_stream``).

Why not write it with pyarrow's stream writer: that writer always begins with the schema message, so
opening one on an existing file to append puts a second schema mid-stream, which readers refuse
("Header-type of flatbuffer-encoded Message is not RecordBatch"). Here pyarrow serialises each
message (``Schema.serialize``, ``RecordBatch.serialize``: the bytes its writer would emit) and this
module only writes them in order, so a reopened file simply continues its stream.

Crash safety: each batch is written and flushed to the OS at once, so a killed process (SIGKILL, an
exception that skips ``close``) leaves every batch appended before the kill on disk; at worst the
last message is torn. :func:`read_stream` returns every complete batch and says whether the stream
was cut short. Reopening for append cuts the torn message (or the end-of-stream marker of a clean
close) and continues after the last complete batch. ``fsync``, for power loss, only on close: it
costs milliseconds.

Metadata: a JSON object under the schema metadata key ``teleop_drake``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

METADATA_KEY = b"teleop_drake"
# End-of-stream marker: continuation token 0xFFFFFFFF then a zero length.
EOS = b"\xff\xff\xff\xff\x00\x00\x00\x00"
# A reader also accepts the pre-0.15 marker (a bare zero length) as a clean end.
_EOS_MARKERS = (EOS, b"\x00\x00\x00\x00")
# What pyarrow raises on a message it cannot read (a torn or foreign one).
_READ_ERRORS = (pa.ArrowException, OSError, ValueError)


class ArrowLogError(Exception):
    """An Arrow log that is missing, holds no readable stream, or does not have the columns it is
    reopened with."""


def json_default(value: Any) -> Any:
    """``json.dumps`` default: configs often hold numpy scalars/arrays and paths; store them as plain
    JSON values."""
    if isinstance(value, np.generic | np.ndarray):
        return value.tolist()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"metadata value {value!r} of type {type(value).__name__} is not JSON-serialisable")


def encode_metadata(metadata: dict[str, Any]) -> dict[bytes, bytes]:
    """Schema metadata holding `metadata` as JSON. Raises TypeError for a value JSON cannot hold."""
    return {METADATA_KEY: json.dumps(metadata, default=json_default).encode()}


@dataclass
class StreamContents:
    """An Arrow log as read back. `complete_length` is the bytes of its schema and complete batches
    (where an append continues); `truncated` is set when no end-of-stream marker follows them (a
    killed writer, or a torn last message)."""

    path: Path
    schema: pa.Schema
    metadata: dict[str, Any]
    batches: list[pa.RecordBatch] = field(repr=False)
    complete_length: int
    truncated: bool


def read_stream(path: str | os.PathLike[str]) -> StreamContents:
    """Read an Arrow log, tolerating a stream cut anywhere after its schema: every complete batch is
    returned. Raises ArrowLogError for a missing file, one without a complete schema message, or
    metadata that is not JSON."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ArrowLogError(f"{path} does not exist; check the path") from None
    except OSError as e:
        raise ArrowLogError(f"{path} cannot be read: {e}") from e
    source = pa.BufferReader(pa.py_buffer(data))
    try:
        reader = pa.ipc.open_stream(source)
    except _READ_ERRORS as e:
        raise ArrowLogError(f"{path} holds no readable data (no complete Arrow schema in its {len(data)} "
                            f"bytes: not an Arrow IPC stream, or its writer was killed before it "
                            f"wrote anything); remove it or use another file: {e}") from e
    batches = []
    # The reader reads one message at a time, so the source's position is the end of the last one.
    complete_length = source.tell()
    while True:
        try:
            batches.append(reader.read_next_batch())
        except StopIteration:
            # pyarrow also stops quietly at a cut between batches; only the marker means a clean close.
            truncated = data[complete_length:] not in _EOS_MARKERS
            break
        except _READ_ERRORS:
            truncated = True  # a partial message at the end
            break
        complete_length = source.tell()
    raw = (reader.schema.metadata or {}).get(METADATA_KEY)
    try:
        metadata = json.loads(raw) if raw is not None else {}
    except json.JSONDecodeError as e:
        raise ArrowLogError(f"{path}: metadata key 'teleop_drake' is not valid JSON ({e}); the file "
                            f"was not written by teleop_drake") from e
    return StreamContents(path, reader.schema, metadata, batches, complete_length, truncated)


def _columns(schema: pa.Schema) -> str:
    return ", ".join(f"{f.name}: {f.type}" for f in schema)


def _has_dictionary(type_: pa.DataType) -> bool:
    return pa.types.is_dictionary(type_) or any(_has_dictionary(type_.field(i).type)
                                                for i in range(type_.num_fields))


class ArrowAppendLog:
    """Append record batches to an Arrow IPC stream file, each handed to the OS at once.

    A missing or empty file starts a new stream with `schema` (its metadata included). A file that
    holds a stream is appended to: it must have `schema`'s columns (names and types, in order);
    its metadata may differ and is kept, since the schema message is never rewritten. `existing`
    then holds what the file held (None for a new stream), and `schema` is the file's.

    Not thread-safe: a caller shared between threads serialises its calls (AnswerStore's lock).
    """

    def __init__(self, path: str | os.PathLike[str], schema: pa.Schema):
        if any(_has_dictionary(f.type) for f in schema):
            # RecordBatch.serialize writes the indices only: the dictionaries need messages of their own.
            raise ValueError(f"{path}: dictionary-encoded columns ({_columns(schema)}) are not supported; "
                             "decode them (Array.dictionary_decode) before logging")
        self.path = Path(path)
        self.existing: StreamContents | None = None
        if self.path.exists() and self.path.stat().st_size > 0:
            self.existing = read_stream(self.path)
            _check_columns(self.existing, schema)
            self.schema = self.existing.schema
            # Continue after the last complete batch: cut a torn last message or the end marker.
            os.truncate(self.path, self.existing.complete_length)
            self._file = open(self.path, "ab")  # closed in close()
        else:
            self.schema = schema
            self._file = open(self.path, "wb")  # closed in close()
            self._write(schema.serialize())
        self._closed = False

    def _write(self, message: pa.Buffer) -> None:
        self._file.write(message)
        # Hand the bytes to the OS: they then survive a kill of this process.
        self._file.flush()

    def append(self, batch: pa.RecordBatch) -> None:
        """Write `batch` (of this log's columns) and hand it to the OS."""
        if self._closed:
            raise ValueError(f"Arrow log {self.path} is closed; open it again to append more")
        if not batch.schema.equals(self.schema, check_metadata=False):
            # A batch message carries no schema: written anyway, it would corrupt the stream.
            raise ValueError(f"a batch of columns ({_columns(batch.schema)}) cannot go into {self.path}, "
                             f"whose columns are ({_columns(self.schema)})")
        self._write(batch.serialize())

    def close(self) -> None:
        """Write the end-of-stream marker, fsync and close the file. Closing twice does nothing."""
        if self._closed:
            return
        self._closed = True
        try:
            self._write(EOS)
            os.fsync(self._file.fileno())
        finally:
            self._file.close()

    def __enter__(self) -> ArrowAppendLog:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _check_columns(existing: StreamContents, schema: pa.Schema) -> None:
    if existing.schema.equals(schema, check_metadata=False):
        return
    found = {f.name: f for f in existing.schema}
    wanted = {f.name: f for f in schema}
    parts = []
    if missing := [n for n in wanted if n not in found]:
        parts.append(f"it lacks {missing}")
    if extra := [n for n in found if n not in wanted]:
        parts.append(f"it has {extra} besides")
    if changed := [f"{n} ({found[n].type}, not {wanted[n].type})" for n in wanted
                   if n in found and found[n].type != wanted[n].type]:
        parts.append(f"of another type: {', '.join(changed)}")
    if not parts:
        parts.append("the same columns in another order, or of other nullability")
    raise ArrowLogError(f"{existing.path} cannot be appended to: its columns ({_columns(existing.schema)}) "
                        f"are not the ones written here ({_columns(schema)}): {'; '.join(parts)}. "
                        f"Write to another file, or move {existing.path} away")
