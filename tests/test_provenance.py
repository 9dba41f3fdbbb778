"""The run context names the machine a result came from, the GPU included."""

import shutil
import subprocess

import pytest

from evla_sim import provenance


def test_the_gpu_is_torch_cuda_device_when_there_is_one(monkeypatch):
    torch = pytest.importorskip("torch")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "current_device", lambda: 0)
    monkeypatch.setattr(torch.cuda, "get_device_name", lambda i: f"Test GPU {i}")
    assert provenance.run_context()["gpu"] == "Test GPU 0"


def test_no_gpu_is_none(monkeypatch):
    torch = pytest.importorskip("torch")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    context = provenance.run_context()
    assert context["gpu"] is None and context["cpu_count"] >= 1 and context["packages"]["numpy"]


def _git(repo, *args):
    subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True)


def test_a_changed_result_leaves_the_commit_clean_and_changed_code_marks_it_dirty(tmp_path):
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    repo = tmp_path / "checkout"
    (repo / "evla_sim").mkdir(parents=True)
    (repo / "benchmarks" / "results" / "lowlight").mkdir(parents=True)
    code = repo / "evla_sim" / "module.py"
    result = repo / "benchmarks" / "results" / "lowlight" / "results.jsonl"
    code.write_text("x = 1\n")
    result.write_text("{}\n")
    _git(repo, "init", "-q")
    _git(repo, "add", ".")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "init")
    head = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True, check=True
    ).stdout.strip()
    assert provenance.git_commit(repo / "evla_sim") == head

    result.write_text("{}\n{}\n")  # a resumed sweep appends to its committed results
    assert provenance.git_commit(repo / "evla_sim") == head

    code.write_text("x = 2\n")  # the code that ran is not the commit's
    assert provenance.git_commit(repo / "evla_sim") == head + "-dirty"


def test_outside_git_there_is_no_commit(tmp_path):
    assert provenance.git_commit(tmp_path) is None


def _provenance_call(function: str, **env_changes: str) -> str:
    """What ``evla_sim.provenance.<function>()`` prints in a fresh interpreter with ``env_changes``."""
    import os
    import sys

    done = subprocess.run(
        [sys.executable, "-c", f"from evla_sim.provenance import {function} as f; print(f())"],
        env={**os.environ, **env_changes},
        capture_output=True,
        text=True,
        check=True,
    )
    return done.stdout.strip()


def test_the_context_names_the_vector_extensions_and_the_kernel_level_torch_runs():
    pytest.importorskip("torch")
    context = provenance.run_context()
    assert set(context["cpu_vector_extensions"]) <= set(provenance.VECTOR_FLAGS)
    assert context["torch_cpu_capability"]
    lowered = _provenance_call("torch_cpu_capability", ATEN_CPU_CAPABILITY="default")
    assert lowered == "DEFAULT"  # what a result made under a lowered level records


def test_the_context_names_the_cpu_numba_compiles_for():
    import os

    from llvmlite import binding

    assert provenance.run_context()["numba_cpu_target"] == (
        os.environ.get("NUMBA_CPU_NAME") or binding.get_host_cpu_name()
    )
    forced = _provenance_call("numba_cpu_target", NUMBA_CPU_NAME="haswell")
    assert forced == "haswell"  # AVX2 code on any machine: the speed figures say so
