"""Crash-safe files: the JSONL record log drops and repairs a torn last line through the atomic
writer, and an atomic write that fails leaves the old file untouched."""

import json

import pytest

from evla_sim.records import ResultsFile, atomic_file, write_atomic


def test_a_torn_last_line_is_dropped_and_repaired(tmp_path):
    path = tmp_path / "results.jsonl"
    log = ResultsFile(path)
    log.append({"key": "a", "status": "ok"})
    with open(path, "a") as f:
        f.write('{"key": "b", "sta')  # a kill in the middle of a write
    assert list(log.load()) == ["a"] and path.read_text().endswith('"sta')  # load alone does not write
    assert list(log.load(repair=True)) == ["a"]
    assert path.read_text() == json.dumps({"key": "a", "status": "ok"}) + "\n"
    assert not list(tmp_path.glob(".*.tmp"))  # the repair went through the atomic writer
    log.append({"key": "b", "status": "failed"})
    assert list(log.load()) == ["a", "b"]


def test_a_failed_atomic_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "x.json"
    write_atomic(path, b"old")
    with pytest.raises(RuntimeError), atomic_file(path) as f:
        f.write(b"half of the new")
        raise RuntimeError("killed")
    assert path.read_bytes() == b"old" and not list(tmp_path.glob(".*.tmp"))


def test_a_malformed_line_in_the_middle_is_an_error_naming_it(tmp_path):
    path = tmp_path / "results.jsonl"
    path.write_text('{"key": "a", "status": "ok"}\nnot json\n{"key": "b", "status": "ok"}\n')
    with pytest.raises(ValueError, match="line 2"):
        ResultsFile(path).load()


def test_append_ends_a_complete_last_row_that_lacks_its_newline(tmp_path):
    """A complete last row without its final newline (an editor, a copy) gets one before the next
    row, instead of the two merging into one line ("line 2: Extra data" on the next load)."""
    path = tmp_path / "results.jsonl"
    path.write_text('{"key": "a", "status": "ok"}\n{"key": "b", "status": "ok"}')
    log = ResultsFile(path)
    log.append({"key": "c", "status": "failed"})
    assert list(log.load()) == ["a", "b", "c"]
    assert path.read_text().splitlines()[1:] == ['{"key": "b", "status": "ok"}', '{"key": "c", "status": "failed"}']


def test_append_drops_a_torn_last_row_as_load_does(tmp_path):
    """A torn last row (a kill mid-write), which load already drops, is removed before the next
    row instead of merging with it; the complete rows before it stay."""
    path = tmp_path / "results.jsonl"
    path.write_text('{"key": "a", "status": "ok"}\n{"key": "b", "sta')
    log = ResultsFile(path)
    log.append({"key": "c", "status": "ok"})
    assert list(log.load()) == ["a", "c"]
    assert path.read_text() == '{"key": "a", "status": "ok"}\n{"key": "c", "status": "ok"}\n'


def test_append_to_an_empty_or_missing_file(tmp_path):
    path = tmp_path / "results.jsonl"
    ResultsFile(path).append({"key": "a", "status": "ok"})
    empty = tmp_path / "empty.jsonl"
    empty.touch()
    ResultsFile(empty).append({"key": "a", "status": "ok"})
    assert path.read_text() == empty.read_text() == '{"key": "a", "status": "ok"}\n'
