"""The Parquet lake: atomic, idempotent writes of canonical channels, raw topics and per-log metadata."""

from __future__ import annotations

import contextlib
import json
import os
import re
import tempfile
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .location import Folder, folder, is_local

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "Folder",
    "TableWriter",
    "WriteError",
    "arrow_table",
    "channel_path",
    "derived_path",
    "folder_name",
    "log_folder",
    "log_id_of",
    "meta_path",
    "parquet_options",
    "read_channel",
    "read_column",
    "read_meta",
    "resolve_log_id",
    "write_atomic",
    "write_json_atomic",
    "write_table",
    "write_text_atomic",
]


def log_id_of(sha256: str) -> str:
    """The lake's log id: the first 16 hex digits of the file's sha256."""
    return sha256[:16]


def channel_path(
    lake: str | os.PathLike | Folder, group: str, aircraft_id: str, log_id: str, raw: bool = False, part: str = "0"
) -> Folder:
    """``<lake>/channels|raw/<group>/aircraft_id=<id>/log_id=<id>/part-<part>.parquet`` (Hive partitions).

    A log's own channels are ``part-0``; streams added to it later (a paired mocap log) get their own part.
    """
    root = _group_folder(lake, group, raw)
    return root / f"aircraft_id={aircraft_id}" / f"log_id={log_id}" / f"part-{part}.parquet"


def folder_name(name: str) -> str:
    """A name that comes from the data (a ULog topic, a DataFlash message) as one folder inside the lake.

    Characters other than letters, digits, ``_``, ``.`` and ``-`` become ``_``, and a leading dot
    gets a ``_`` before it, so no name climbs out (``..``), lands elsewhere (``/tmp``) or hides.

    Examples
    --------
    >>> [folder_name(n) for n in ("vehicle_attitude", "IMU_1", "/tmp", "..", "a b")]
    ['vehicle_attitude', 'IMU_1', '_tmp', '_..', 'a_b']
    """
    safe = re.sub(r"[^A-Za-z0-9_.-]", "_", name) or "_"
    return f"_{safe}" if safe.startswith(".") else safe


_LOGS = "logs"  # the lake's folder of per-log folders


def log_folder(log_id: str) -> str:
    """A log's folder inside the lake (its meta.json and derived files), relative to the lake's root."""
    return f"{_LOGS}/{log_id}"


def meta_path(lake: str | os.PathLike | Folder, log_id: str) -> Folder:
    return folder(lake) / log_folder(log_id) / "meta.json"


def derived_path(lake: str | os.PathLike | Folder, log_id: str, name: str) -> Folder:
    """A file derived from a log (a cache that can be rebuilt), kept beside its meta.json."""
    return folder(lake) / log_folder(log_id) / name


class WriteError(OSError):
    """A file could not be written (the disk full, no permission, the bucket gone); nothing of it is visible."""


@contextlib.contextmanager
def _writing(path: Folder):
    """Turn an OSError while writing ``path`` into one :class:`WriteError` naming the file and the reason."""
    try:
        yield
    except WriteError:
        raise
    except OSError as exc:
        reason = os.strerror(exc.errno) if exc.errno else str(exc)  # pyarrow's own wording wraps the errno's
        error = WriteError(f"cannot write {path}: {reason}")
        error.errno = exc.errno
        raise error from exc


def write_atomic(path: Folder, write) -> None:
    """``write(tmp)`` fills a temporary local file; then it becomes ``path`` whole: readers see all or nothing.

    On a local disk the temporary file is hidden in ``path``'s folder, fsynced and renamed. In
    object storage (a ``UPath``) it is a local file put in one request: an object store shows an
    object only once its upload (multipart included) completes. An OSError of the temporary file or
    of making it ``path`` is a :class:`WriteError` naming ``path``; ``write``'s own errors stay its
    own (a download's are a download's), except where this module writes the content itself.
    """
    with _writing(path):
        tmp = _temporary(path)
    try:
        write(tmp)
        with _writing(path):
            _commit(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _write_own(path: Folder, write) -> None:
    """:func:`write_atomic` of content this module writes: any OSError of it (the disk full) is a WriteError."""
    with _writing(path):
        write_atomic(path, write)


def _temporary(path: Folder) -> str:
    """A new empty local file to become ``path``: beside it (its folder made, hidden by a leading dot) on a
    local disk, in the system's temporary folder for object storage."""
    local = is_local(path)
    if local:
        path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent if local else None)
    os.close(fd)
    return tmp


def _commit(tmp: str, path: Folder) -> None:
    """Make the written ``tmp`` durable, then ``path``: one rename, or one upload."""
    if not is_local(path):
        path.fs.put_file(tmp, path.path)
        os.unlink(tmp)
        return
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)


def arrow_table(columns: dict[str, np.ndarray]) -> pa.Table:
    """A table of 1-D numpy columns (numbers, or strings as objects) without going through pandas.

    ``pa.table`` of numpy arrays imports pandas whenever it is installed (≈ 0.4 s of a command's
    start-up); numeric arrays are handed over as buffers instead (a strided view is copied once),
    string columns as Arrow's offsets and bytes.
    """
    return pa.Table.from_arrays([_arrow_array(v) for v in columns.values()], names=list(columns))


def _arrow_array(values: np.ndarray) -> pa.Array:
    a = np.asarray(values)
    if a.ndim == 1 and a.dtype.kind in "iuf":
        a = np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("="))
        return pa.Array.from_buffers(pa.from_numpy_dtype(a.dtype), len(a), [None, pa.py_buffer(a)])
    if a.ndim == 1 and a.dtype.kind == "O" and all(isinstance(v, str) for v in a):
        encoded = [v.encode() for v in a]
        offsets = np.zeros(len(a) + 1, np.int32)
        np.cumsum([len(b) for b in encoded], out=offsets[1:])
        return pa.Array.from_buffers(
            pa.string(), len(a), [None, pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))]
        )
    return pa.array(a)


def parquet_options(schema: pa.Schema) -> dict[str, object]:
    """The lake's Parquet settings, chosen by measurement (benchmarks/README.md, "Parquet settings").

    zstd level 1; no dictionary (flight data rarely repeats, and trying a dictionary per column
    was two thirds of the write time); floats ``BYTE_STREAM_SPLIT`` (their exponent bytes compress
    together) and integers ``DELTA_BINARY_PACKED`` (timestamps and counters step evenly). On the
    143 MB benchmark log: 34 MB of Parquet written in 0.49 s, against pyarrow's defaults' 141 MB
    in 1.68 s; DuckDB and pyarrow read both encodings.
    """
    encodings = {}
    for f in schema:
        if pa.types.is_floating(f.type):
            encodings[f.name] = "BYTE_STREAM_SPLIT"
        elif pa.types.is_integer(f.type):
            encodings[f.name] = "DELTA_BINARY_PACKED"
    return {"compression": "zstd", "compression_level": 1, "use_dictionary": False, "column_encoding": encodings}


def write_table(path: Folder, table: pa.Table) -> None:
    """Atomically write one Parquet file (:func:`parquet_options`)."""
    _write_own(path, lambda tmp: pq.write_table(table, tmp, **parquet_options(table.schema)))


class TableWriter:
    """Writes Parquet files on a background thread while the caller builds the next table.

    A file may be written a row group at a time: ``put(path, table, more=True)`` until its last
    table. Each file is written under a temporary name in its folder and renamed once whole and
    fsynced, so readers see all of it or nothing. pyarrow's encoder and fsync release the GIL, so
    on two cores writing overlaps decoding. At most ``pending`` tables wait, which bounds the
    memory they hold. A writer holds one log's files: leaving the ``with`` block waits for every
    write, and on an error (its own, a write's, or the block's: the disk full while writing the
    meta.json after :meth:`wait`) removes every file it wrote or began, so a log whose ingest
    failed leaves nothing in the lake. A write error is a :class:`WriteError` naming the file.
    """

    def __init__(self, pending: int = 1) -> None:
        self._pending = pending
        self._futures: deque[Future] = deque()
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="ddtune-parquet")
        self._open: dict[Folder, tuple[pq.ParquetWriter, str]] = {}  # touched by the pool's thread only
        self._written: list[Folder] = []  # committed files, removed again if the log fails

    def put(self, path: Folder, table: pa.Table, more: bool = False) -> None:
        """Write ``table`` to ``path`` (after the tables put there before); ``more``: others follow."""
        while len(self._futures) > self._pending:
            self._futures.popleft().result()
        self._futures.append(self._pool.submit(self._write, path, table, more))

    def wait(self) -> None:
        """Wait until every table put so far is written; raise the first error."""
        while self._futures:
            self._futures.popleft().result()

    def _write(self, path: Folder, table: pa.Table, more: bool) -> None:
        if path not in self._open:
            if not more:
                write_table(path, table)
                self._written.append(path)
                return
            with _writing(path):
                tmp = _temporary(path)
                try:
                    self._open[path] = (pq.ParquetWriter(tmp, table.schema, **parquet_options(table.schema)), tmp)
                except BaseException:
                    Path(tmp).unlink(missing_ok=True)
                    raise
        writer, tmp = self._open[path]
        with _writing(path):
            writer.write_table(table)
            if not more:
                writer.close()
                _commit(tmp, path)
                self._written.append(path)
                del self._open[path]  # only now: a failed commit is discarded on exit, with the others

    def _discard(self, written: bool) -> None:
        for writer, tmp in self._open.values():
            with contextlib.suppress(Exception):
                writer.close()
            Path(tmp).unlink(missing_ok=True)
        self._open.clear()
        for path in self._written if written else ():
            with contextlib.suppress(OSError):
                path.unlink(missing_ok=True)
        self._written.clear()

    def __enter__(self) -> TableWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        failed = exc_type is not None
        try:
            if not failed:  # else the block's error is the one raised, and what is pending is dropped
                self.wait()
        except BaseException:
            failed = True
            raise
        finally:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._discard(written=failed)  # unfinished files always; on an error the finished ones too


def write_text_atomic(path: Folder, text: str) -> None:
    """Atomically write a text file (UTF-8): a report, an ``--out`` file."""
    _write_own(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def write_json_atomic(path: Folder, document: dict) -> None:
    """Atomically write a JSON document (sorted keys, UTF-8)."""

    def write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(document, f, indent=2, sort_keys=True, default=str)

    _write_own(path, write)


def resolve_log_id(lake: str | os.PathLike | Folder, ref: str) -> str | None:
    """The log id ``ref`` names: a whole id, or a prefix of exactly one (as git takes commit ids).

    None when no log matches; ValueError naming the candidates when several do.
    """
    if not ref or not all(c in "0123456789abcdef" for c in ref.lower()):
        return None
    if meta_path(lake, ref).is_file():
        return ref
    logs = folder(lake) / _LOGS
    if len(ref) < 4 or not logs.is_dir():
        return None
    matches = sorted(p.name for p in logs.glob(f"{ref.lower()}*") if (p / "meta.json").is_file())
    if len(matches) > 1:
        shown = ", ".join(matches[:5]) + (" …" if len(matches) > 5 else "")
        raise ValueError(f"log id prefix {ref!r} is ambiguous: {len(matches)} logs match ({shown}); give more digits")
    return matches[0] if matches else None


def read_meta(lake: str | os.PathLike | Folder, log_id: str) -> dict | None:
    """A log's meta.json, or None when the lake does not have the log."""
    p = meta_path(lake, log_id)
    return json.loads(p.read_text(encoding="utf-8")) if p.is_file() else None


def read_channel(
    lake: str | os.PathLike | Folder, group: str, log_id: str | None = None, raw: bool = False
) -> pd.DataFrame:
    """A canonical group (or with ``raw`` a raw topic) as a DataFrame (all logs, or one), with the partition columns."""
    import pandas as pd  # here: writing a log into the lake needs no pandas

    root = _group_folder(lake, group, raw)
    if not root.is_dir():
        raise FileNotFoundError(f"the lake at {lake} has no {'raw topic' if raw else 'channel group'} {group!r}")
    if log_id is None:
        if is_local(root):
            return pq.read_table(root, partitioning="hive").to_pandas()
        return pq.read_table(root.path, partitioning="hive", filesystem=root.fs).to_pandas()
    # one log: read its partition folder only, not the whole group
    parts = _log_parts(root, log_id)
    if not parts and not any(root.glob(f"aircraft_id=*/log_id={log_id}")):
        raise FileNotFoundError(f"the lake at {lake} has no {group!r} for log {log_id}")
    frames = []
    for part in parts:
        with _parquet_file(part) as file:
            aircraft_id = part.parent.parent.name.removeprefix("aircraft_id=")
            frames.append(file.read().to_pandas().assign(aircraft_id=aircraft_id, log_id=log_id))
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def _group_folder(lake: str | os.PathLike | Folder, group: str, raw: bool) -> Folder:
    return folder(lake) / ("raw" if raw else "channels") / folder_name(group)


def _log_parts(root: Folder, log_id: str) -> list[Folder]:
    """A log's Parquet parts of one group (its own and those added later, a paired mocap stream's), in order."""
    folders = sorted(root.glob(f"aircraft_id=*/log_id={log_id}"), key=str)  # a UPath has no order of its own
    return [part for found in folders for part in sorted(found.glob("part-*.parquet"), key=str)]


def read_column(
    lake: str | os.PathLike | Folder, group: str, log_id: str, column: str, raw: bool = False, keep_nan: bool = False
) -> tuple[np.ndarray, np.ndarray] | None:
    """``(t, values)`` of a numeric column of a log's group as float64, in logged order, null or NaN rows dropped.

    With ``keep_nan`` only rows without a time are dropped and a missing value reads NaN. None when
    the log has no such group or column. Reads the two columns only, without pandas (what a tune
    needs of the lake costs no DataFrame).
    """
    t, values = [], []
    for part in _log_parts(_group_folder(lake, group, raw), log_id):
        with _parquet_file(part) as file:  # not pq.read_table: pyarrow.dataset imports pandas
            if "t" not in file.schema_arrow.names or column not in file.schema_arrow.names:
                continue
            table = file.read(columns=["t", column]).combine_chunks()
        t.append(_float64(table, "t"))
        values.append(_float64(table, column))  # per part: a later part may store another type
    if not t:
        return None
    t, values = np.concatenate(t), np.concatenate(values)
    keep = ~np.isnan(t) if keep_nan else ~(np.isnan(t) | np.isnan(values))
    return t[keep], values[keep]


@contextlib.contextmanager
def _parquet_file(path: Folder):
    """A Parquet file opened to read: by its path on a local disk, else through its filesystem's file object."""
    if is_local(path):
        with pq.ParquetFile(path) as file:
            yield file
        return
    with path.open("rb") as raw, pq.ParquetFile(raw) as file:
        yield file


def _float64(table: pa.Table, name: str) -> np.ndarray:
    # read from the Arrow buffers (validity bitmap, values): pyarrow's own conversions of an array
    # with nulls (to_numpy, fill_null's scalar) import pandas, ≈ 0.2 s of a 2 s tune
    column = table.column(name)
    if not column.num_chunks:
        return np.empty(0)
    array = column.chunk(0).cast(pa.float64())
    n, offset = len(array), array.offset
    validity, data = array.buffers()
    values = np.frombuffer(data, np.float64, count=n, offset=8 * offset).copy()
    if validity is not None and array.null_count:
        bits = np.unpackbits(np.frombuffer(validity, np.uint8), bitorder="little")[offset : offset + n]
        values[bits == 0] = np.nan
    return values


def channel_views(lake: str | os.PathLike | Folder) -> dict[str, str]:
    """{group: Parquet glob} of every canonical group in the lake that holds data (for analyst SQL views)."""
    channels = folder(lake) / "channels"
    if not channels.is_dir():
        return {}
    return {
        group.name: str(group / "**" / "*.parquet")
        for group in sorted((p for p in channels.iterdir() if p.is_dir()), key=str)
        if any(group.rglob("*.parquet"))
    }
