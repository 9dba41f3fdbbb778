"""Provenance: the run context that every benchmark result, dataset and checkpoint records
(commit, package versions, Python, CPU, GPU, MuJoCo's GL backend), so a number can be traced to
the code and the machine that produced it."""

from __future__ import annotations

import datetime
import importlib.metadata
import os
import platform
import subprocess
from pathlib import Path

PACKAGES = (
    "evla-sim",
    "numpy",
    "numba",
    "mujoco",
    "gymnasium",
    "opencv-python-headless",
    "lerobot",
    "torch",
    "rerun-sdk",
    "dv-processing",
    "ray",
)


# Results are what a run writes, not what it runs: a sweep resumed over its own committed
# benchmarks/results/ folder is still the commit's code, so those changes do not mark it dirty.
OUTPUT_PATHSPEC = ":(top,exclude)benchmarks/results"


def git_commit(path: str | Path | None = None) -> str | None:
    """The commit of the git checkout holding ``path`` (default: the one evla_sim was imported
    from), with ``-dirty`` appended when tracked files other than ``benchmarks/results/`` differ
    from it; None outside git."""
    here = Path(path).resolve() if path is not None else Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5, check=False
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ":(top)", OUTPUT_PATHSPEC],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def package_versions() -> dict[str, str | None]:
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def gpu_name() -> str | None:
    """The CUDA device torch would use (its name), or None: torch not installed (the core
    install has none), no CUDA build, or no GPU. Importing torch only to ask is avoided when
    it is not installed at all."""
    import importlib.util

    if importlib.util.find_spec("torch") is None:
        return None
    try:
        import torch

        if torch.cuda.is_available():
            return str(torch.cuda.get_device_name(torch.cuda.current_device()))
    except Exception:  # noqa: BLE001  (a broken driver is "no GPU" for the record, not a crash)
        return None
    return None


VECTOR_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512_vnni", "avx512_bf16")
"""The x86 vector extensions that change which kernels numba and torch run (``/proc/cpuinfo`` names)."""


def cpu_vector_extensions() -> list[str]:
    """Which of :data:`VECTOR_FLAGS` the CPU has (empty where ``/proc/cpuinfo`` is not there)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                have = set(line.split(":", 1)[1].split())
                return [f for f in VECTOR_FLAGS if f in have]
    except OSError:
        pass
    return []


def numba_cpu_target() -> str:
    """The CPU numba compiles the sensor kernels for: ``NUMBA_CPU_NAME`` when set (e.g.
    "haswell": AVX2 code on any machine), else the host's, as LLVM names it (e.g. "znver3")."""
    import numba
    from llvmlite import binding

    return numba.config.CPU_NAME or binding.get_host_cpu_name()


def torch_cpu_capability() -> str | None:
    """torch's CPU kernel level (``torch.backends.cpu.get_cpu_capability()``: "AVX2", "AVX512",
    "DEFAULT", ...; ``ATEN_CPU_CAPABILITY`` lowers it), which decides how its CPU kernels round;
    None without torch."""
    import importlib.util

    if importlib.util.find_spec("torch") is None:
        return None
    import torch

    return str(torch.backends.cpu.get_cpu_capability())


def run_context() -> dict:
    """Commit, package versions, Python, CPU (its vector extensions, numba's target and torch's
    kernel level), core count, GPU and the MuJoCo GL backend."""
    return {
        "time_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "git_commit": git_commit(),
        "packages": package_versions(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu": cpu_name(),
        "cpu_vector_extensions": cpu_vector_extensions(),
        "numba_cpu_target": numba_cpu_target(),
        "torch_cpu_capability": torch_cpu_capability(),
        "cpu_count": os.cpu_count(),
        "gpu": gpu_name(),
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
    }
