"""Per-trial logs: one Arrow IPC *stream* file (``.arrows``) per trial.

Why the Arrow IPC stream format:

- Standard and self-describing: the file carries a typed schema plus key/value metadata, so a log is
  readable without this package by pyarrow (``pyarrow.ipc.open_stream``), pandas (through pyarrow's
  ``Table.to_pandas``) or polars (``pl.read_ipc_stream``).
- Columnar and compact: fixed-size float32 lists for poses/joints, no text parsing.
- Crash tolerant: a stream is a schema message followed by self-contained record batches, and a
  reader needs nothing from the end of the file. A writer killed mid-trial (SIGKILL, power cut after
  the page cache reached disk) leaves every complete record batch readable. Parquet, by contrast,
  keeps its metadata in a footer written on close, so a killed writer leaves an unreadable file.

The file is written by :class:`arrow_log.ArrowAppendLog`, the questionnaire answers' format too.

Rows are buffered and written as one batch each time the simulated time ``t`` advances
``flush_period``, so a kill loses at most the last ``flush_period`` of simulated time.

Events (picks, drops, assist on/off...) are not written to a separate file: each row may carry an
``events`` column, a list of JSON strings (usually empty), built with :func:`encode_events`.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from teleop_drake.study.data.arrow_log import (
    ArrowAppendLog,
    ArrowLogError,
    encode_metadata,
    json_default,
    read_stream,
)

TIME_COLUMN = "t"
EVENTS_COLUMN = "events"
_ARRAY_TYPES = {"f": pa.float32(), "i": pa.int64(), "u": pa.int64(), "b": pa.bool_()}

# A trial log that is missing or holds no readable data: the errors of the Arrow log it is. One class,
# so that callers catching TrialLogError (cli, metrics, report) also catch the answer store's.
TrialLogError = ArrowLogError


def encode_events(events: list[dict[str, Any]], t: float | None = None) -> list[str]:
    """JSON strings for a row's ``events`` column. Each event needs a "code"; a missing "t" is filled
    in from ``t`` (the row's time) so that every stored event carries its time."""
    encoded = []
    for event in events:
        if "code" not in event:
            raise ValueError(f"event {event!r} has no 'code'")
        if "t" not in event:
            if t is None:
                raise ValueError(f"event {event!r} has no 't' and no row time was given")
            event = {"t": float(t), **event}
        encoded.append(json.dumps(event, default=json_default, separators=(",", ":")))
    return encoded


def _infer_type(name: str, value: Any) -> pa.DataType:
    if name == TIME_COLUMN:
        if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
            raise TypeError(f"column 't' must be a number, got {type(value).__name__}")
        return pa.float64()
    if isinstance(value, np.ndarray):
        if value.ndim != 1 or value.dtype.kind not in _ARRAY_TYPES:
            raise TypeError(f"column {name!r}: only 1-D numeric/bool arrays are supported, got "
                            f"shape {value.shape} dtype {value.dtype}")
        return pa.list_(_ARRAY_TYPES[value.dtype.kind], len(value))
    if isinstance(value, np.generic):
        value = value.item()
    # bool before int: bool is a subclass of int.
    if isinstance(value, bool):
        return pa.bool_()
    if isinstance(value, int):
        return pa.int64()
    if isinstance(value, float):
        return pa.float64()
    if isinstance(value, str):
        return pa.string()
    if isinstance(value, list | tuple) and all(isinstance(v, str) for v in value):
        return pa.list_(pa.string())
    raise TypeError(f"column {name!r}: unsupported value of type {type(value).__name__}")


class TrialLogWriter:
    """Append rows (dicts of column -> value) to an Arrow IPC stream file.

    The schema is inferred from the first row, which must hold the time column ``t`` (seconds of
    simulated time). Values: python/numpy float, int, bool, str; a list of str; a 1-D numpy array
    (float -> fixed-size list of float32, int -> of int64, bool -> of bool). ``metadata`` is stored as
    JSON under the schema metadata key ``teleop_drake``.
    """

    def __init__(self, path: str | os.PathLike[str], metadata: dict[str, Any], flush_period: float = 0.5):
        self.path = Path(path)
        self.flush_period = float(flush_period)
        # Serialise now so that a bad metadata value fails before the trial starts, not at its end.
        self._metadata = encode_metadata(metadata)
        # Empty the file now: a bad path fails before the trial starts, and the log, opened on the
        # first row (whose columns give the schema), starts a new stream instead of appending to the
        # log of an earlier (killed) run of this trial.
        self.path.write_bytes(b"")
        self._schema: pa.Schema | None = None
        self._log: ArrowAppendLog | None = None
        self._columns: dict[str, list[Any]] = {}
        self._last_batch_t = 0.0
        self._closed = False

    def write_row(self, row: dict[str, Any]) -> None:
        if self._closed:
            raise ValueError(f"trial log {self.path} is closed")
        if self._schema is None:
            self._start(row)
        else:
            self._check_keys(row)
        # Check every value before appending any, so that a bad row leaves the columns aligned.
        values = [self._check_value(name, row[name]) for name in self._columns]
        for column, value in zip(self._columns.values(), values):
            column.append(value)
        t = float(row[TIME_COLUMN])
        if t - self._last_batch_t >= self.flush_period:
            self._write_batch()
            self._last_batch_t = t

    def _start(self, row: dict[str, Any]) -> None:
        if TIME_COLUMN not in row:
            raise ValueError(f"the first row must hold the time column {TIME_COLUMN!r}; "
                             f"got keys {sorted(row)}")
        fields = [pa.field(name, _infer_type(name, value)) for name, value in row.items()]
        self._schema = pa.schema(fields, metadata=self._metadata)
        self._columns = {name: [] for name in row}
        self._last_batch_t = float(row[TIME_COLUMN])
        self._log = ArrowAppendLog(self.path, self._schema)

    def _check_keys(self, row: dict[str, Any]) -> None:
        if row.keys() == self._columns.keys():
            return
        missing = [k for k in self._columns if k not in row]
        extra = [k for k in row if k not in self._columns]
        parts = [f"missing key(s) {missing}"] if missing else []
        parts += [f"extra key(s) {extra}"] if extra else []
        raise ValueError(f"row for {self.path} does not match the first row's columns: {'; '.join(parts)}")

    def _check_value(self, name: str, value: Any) -> Any:
        # Checked on append so that a bad value names its column here, rather than failing later in
        # pyarrow when the whole buffered batch is converted (and would be lost).
        type_ = self._schema.field(name).type
        if pa.types.is_fixed_size_list(type_):
            value = np.asarray(value)
            if value.shape != (type_.list_size,):
                raise ValueError(f"column {name!r}: expected an array of shape ({type_.list_size},), "
                                 f"got {value.shape}")
            return value
        if isinstance(value, np.generic):
            value = value.item()
        if pa.types.is_string(type_):
            ok = isinstance(value, str)
        elif pa.types.is_list(type_):
            ok = isinstance(value, list | tuple) and all(isinstance(v, str) for v in value)
        elif pa.types.is_boolean(type_):
            ok = isinstance(value, bool)
        elif pa.types.is_integer(type_):
            ok = isinstance(value, int) and not isinstance(value, bool)
        else:  # float64
            ok = isinstance(value, int | float) and not isinstance(value, bool)
        if not ok:
            raise TypeError(f"column {name!r} has type {type_}; got {value!r}")
        return value

    def _write_batch(self) -> None:
        if not self._columns or not self._columns[TIME_COLUMN]:
            return
        arrays = []
        for field_ in self._schema:
            values = self._columns[field_.name]
            if pa.types.is_fixed_size_list(field_.type):
                flat = np.stack(values).astype(field_.type.value_type.to_pandas_dtype()).ravel()
                arrays.append(pa.FixedSizeListArray.from_arrays(pa.array(flat), field_.type.list_size))
            else:
                arrays.append(pa.array(values, type=field_.type))
            values.clear()
        self._log.append(pa.record_batch(arrays, schema=self._schema))

    def close(self) -> None:
        """Write the buffered rows and the end-of-stream marker, and close the file."""
        if self._closed:
            return
        self._closed = True
        if self._log is None:
            # No rows: still leave a readable log that carries the metadata.
            self._log = ArrowAppendLog(self.path, pa.schema([], metadata=self._metadata))
        try:
            self._write_batch()
        finally:
            self._log.close()

    def __enter__(self) -> TrialLogWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


@dataclass
class TrialLog:
    """A trial log as read back: every complete record batch, and whether the stream was cut short."""

    path: Path
    metadata: dict[str, Any]
    table: pa.Table = field(repr=False)
    truncated: bool = field(default=False)

    def column(self, name: str) -> np.ndarray:
        """A column as numpy: fixed-size list columns as 2-D arrays (rows x size)."""
        if name not in self.table.column_names:
            raise KeyError(f"{self.path} has no column {name!r}; columns: {self.table.column_names}")
        array = self.table.column(name).combine_chunks()
        if pa.types.is_fixed_size_list(array.type):
            return array.flatten().to_numpy(zero_copy_only=False).reshape(-1, array.type.list_size)
        return array.to_numpy(zero_copy_only=False)

    @cached_property
    def events(self) -> list[dict[str, Any]]:
        """Events of all rows, in row order, decoded from the ``events`` column."""
        if EVENTS_COLUMN not in self.table.column_names:
            return []
        times = self.table.column(TIME_COLUMN).to_pylist() if TIME_COLUMN in self.table.column_names else None
        decoded = []
        for i, row_events in enumerate(self.table.column(EVENTS_COLUMN).to_pylist()):
            for text in row_events or ():
                event = json.loads(text)
                if "t" not in event and times is not None:
                    event["t"] = times[i]
                decoded.append(event)
        return decoded


def read_trial_log(path: str | os.PathLike[str]) -> TrialLog:
    """Read a trial log, tolerating a stream cut anywhere (a killed writer): every complete batch is
    returned and ``truncated`` is set. Raises TrialLogError for a missing file or one whose schema is
    incomplete."""
    contents = read_stream(path)
    table = pa.Table.from_batches(contents.batches, schema=contents.schema)
    return TrialLog(contents.path, contents.metadata, table, contents.truncated)
