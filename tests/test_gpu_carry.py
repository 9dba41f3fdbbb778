"""benchmarks/gpu_carry.py: the trim takes the committed checkpoints out of what a device call
copies, without touching a file on disk, and the restore gives back the index as it was."""

from __future__ import annotations

import importlib.util
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("gpu_carry", ROOT / "benchmarks" / "gpu_carry.py")
gpu_carry = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(gpu_carry)


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, check=True).stdout


@pytest.fixture
def repo(tmp_path):
    """A repository with code, a 1 MiB checkpoint, a result, a local edit and an untracked file."""
    repo = tmp_path / "repo"
    (repo / "policies" / "checkpoints" / "a").mkdir(parents=True)
    (repo / "benchmarks" / "results").mkdir(parents=True)
    (repo / "pkg.py").write_text("x = 1\n")
    (repo / "policies" / "checkpoints" / "a" / "model.safetensors").write_bytes(b"\1" * 2**20)
    (repo / "benchmarks" / "results" / "r.json").write_text("{}\n")
    _git(repo.parent, "init", "-q", str(repo))
    _git(repo, "add", ".")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "init")
    (repo / "benchmarks" / "results" / "r.json").write_text('{"edited": true}\n')  # unstaged, must survive
    (repo / "notes.txt").write_text("untracked, not ignored: travels\n")
    (repo / ".git" / "info").mkdir(exist_ok=True)
    (repo / ".git" / "info" / "exclude").write_text("# the clone's own ignores\n*.swp\n")
    return repo


def test_trim_untracks_only_the_index_entries_and_restore_gives_the_index_back(repo):
    status, exclude = _git(repo, "status", "--porcelain"), (repo / ".git" / "info" / "exclude").read_text()
    before = gpu_carry.travelling_bytes(repo)
    assert before > 2**20

    assert gpu_carry.trim(repo, ("policies/checkpoints", "benchmarks/results")) == 2
    assert gpu_carry.trimmed(repo) == ["policies/checkpoints", "benchmarks/results"]
    assert set(_git(repo, "ls-files").split()) == {"pkg.py"}
    assert not _git(repo, "ls-files", "--others", "--exclude-standard", "policies", "benchmarks")  # ignored now
    after = gpu_carry.travelling_bytes(repo)
    assert after == len("x = 1\n") + len("untracked, not ignored: travels\n")
    assert gpu_carry.travelling_bytes(repo, ("policies/checkpoints",)) == after + 2**20
    assert (repo / "policies" / "checkpoints" / "a" / "model.safetensors").stat().st_size == 2**20
    with pytest.raises(gpu_carry.CarryError, match="a trim is pending"):
        gpu_carry.trim(repo)

    assert gpu_carry.restore(repo) == ["policies/checkpoints", "benchmarks/results"]
    assert _git(repo, "status", "--porcelain") == status  # the unstaged edit is still unstaged
    assert (repo / "benchmarks" / "results" / "r.json").read_text() == '{"edited": true}\n'
    assert (repo / ".git" / "info" / "exclude").read_text() == exclude
    assert gpu_carry.travelling_bytes(repo) == before
    with pytest.raises(gpu_carry.CarryError, match="no trim is pending"):
        gpu_carry.restore(repo)


def test_trim_refuses_what_would_lose_staged_changes_or_names_nothing_tracked(repo):
    _git(repo, "add", "benchmarks/results/r.json")
    with pytest.raises(gpu_carry.CarryError, match="staged changes.*r.json"):
        gpu_carry.trim(repo, ("benchmarks/results",))
    with pytest.raises(gpu_carry.CarryError, match="nothing tracked under 'no/such'"):
        gpu_carry.trim(repo, ("no/such",))
    assert gpu_carry.trimmed(repo) == []
    with pytest.raises(gpu_carry.CarryError, match="carry path 'runs/gpu_bundle' does not exist"):
        gpu_carry.travelling_bytes(repo, ("runs/gpu_bundle",))
