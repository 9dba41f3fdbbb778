"""Crash-safe files: an append-only JSONL record log and whole-file atomic writes.

Used by the sweep runner (``results.jsonl``) and the dataset recorder (its episode journal): a
process killed at any instant leaves either the old or the new content, plus at most one torn
last JSONL line, which :meth:`ResultsFile.load` drops (and :meth:`ResultsFile.append` removes
before it writes; a complete last line without its newline gets one there).
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO


class ResultsFile:
    """An append-only JSONL file of records, each with a unique ``"key"`` and a ``"status"`` of
    ``"ok"`` or ``"failed"`` (a sweep: one per finished job; a recording: one per episode attempt).
    Each :meth:`append` is flushed and fsynced before it returns."""

    def __init__(self, path: Path):
        self.path = Path(path)

    def load(self, repair: bool = False) -> dict[str, dict]:
        """Records by job key. A torn last line (a kill mid-write) is dropped, and with
        ``repair`` removed from the file; any other unreadable line is an error naming it."""
        if not self.path.exists():
            return {}
        raw = self.path.read_bytes()
        lines = raw.split(b"\n")
        records: dict[str, dict] = {}
        torn = False
        for number, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            try:
                record = _parse(line)
            except _UNREADABLE as err:
                if number == len(lines) and not raw.endswith(b"\n"):
                    torn = True
                    continue
                raise ValueError(f"malformed results file {self.path}, line {number}: {err!r}") from err
            key, status = record["key"], record["status"]
            if status not in ("ok", "failed"):
                raise ValueError(f"malformed results file {self.path}, line {number}: status {status!r}")
            if key in records:
                raise ValueError(f"results file {self.path} has job {key!r} twice (line {number})")
            records[key] = record
        if torn and repair:
            write_atomic(self.path, raw[: raw.rfind(b"\n") + 1])
        return records

    def drop_failed(self) -> int:
        """Remove the ``"failed"`` records (atomically), so that a resumed sweep runs those jobs
        again; returns how many were removed."""
        records = self.load(repair=True)
        kept = [r for r in records.values() if r["status"] == "ok"]
        if len(kept) < len(records):
            write_atomic(self.path, "".join(json.dumps(r) + "\n" for r in kept).encode())
        return len(records) - len(kept)

    def append(self, record: dict) -> None:
        """Add one record as a line of its own (see :meth:`_end_last_line`), flushed and fsynced;
        the file and its folder are made if missing."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._end_last_line()
        with open(self.path, "a") as f:
            f.write(json.dumps(record) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def _end_last_line(self) -> None:
        """Make the file end in a newline before a record is appended, so that two records never
        share a line: a complete last record without its newline gets one; a torn last line (a
        kill mid-write), which :meth:`load` drops, is removed (atomically), as ``load(repair=True)``
        does."""
        if not self.path.is_file() or self.path.stat().st_size == 0:
            return
        with open(self.path, "rb") as f:
            f.seek(-1, os.SEEK_END)
            if f.read(1) == b"\n":
                return
        raw = self.path.read_bytes()
        start = raw.rfind(b"\n") + 1
        try:
            _parse(raw[start:])
        except _UNREADABLE:
            write_atomic(self.path, raw[:start])
            return
        with open(self.path, "ab") as f:
            f.write(b"\n")
            f.flush()
            os.fsync(f.fileno())


_UNREADABLE = (ValueError, KeyError, TypeError)
"""What :func:`_parse` raises for a line that is not a record (JSONDecodeError, a torn UTF-8
character: ValueError)."""


def _parse(line: bytes) -> dict:
    """One JSONL line as a record; one of :data:`_UNREADABLE` unless it is a JSON object with a
    ``"key"`` and a ``"status"``."""
    record = json.loads(line)
    _ = record["key"], record["status"]  # KeyError / TypeError where missing
    return record


@contextlib.contextmanager
def atomic_file(path: Path) -> Iterator[BinaryIO]:
    """A binary file to write ``path`` through: readers see the old or the new content, never a
    torn one. The data goes to a hidden temporary file beside ``path``, is fsynced, and replaces
    ``path`` when the block ends without an error (after an error the temporary is removed)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_atomic(path: Path, data: bytes) -> None:
    """Write a whole file so that readers see the old or the new one, never a torn one."""
    with atomic_file(path) as f:
        f.write(data)
