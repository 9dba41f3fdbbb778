"""The GPU machine's carry bundle (benchmarks/gpu_bundle.py): it fits its size limit, and it
installs with ``pip --no-index`` into a venv made like a bare CUDA machine's Python (PyTorch and
the rest of that image's packages, none of this project's other requirements), where the GPU
check then runs end to end (on the CPU, with a tiny SmolVLA)."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load_bundle_module():
    spec = importlib.util.spec_from_file_location("gpu_bundle", ROOT / "benchmarks" / "gpu_bundle.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


gpu_bundle = _load_bundle_module()


def test_the_plan_carries_what_the_image_lacks_and_says_why_it_leaves_the_rest_out():
    have = gpu_bundle.read_image_packages()
    assert {"torch", "timm", "transformers", "numba", "opencv-python-headless", "pytest"} <= have
    wheels, left = gpu_bundle.plan(have)
    assert {"mujoco", "mujoco-core", "gymnasium", "lerobot", "pyopengl", "av"} <= set(wheels)
    assert not set(wheels) & have, "a package the image has is carried again"
    assert "evla-sim" not in wheels, "the project runs from the checkout, it is not carried as a wheel"
    assert set(left) == {"mujoco-studio", "mujoco-studio-wasm", "websockets", "torchcodec", "kornia", "kornia-rs"}
    assert all(reason for reason in left.values())
    assert wheels["mujoco"] == metadata.version("mujoco") == "4.1.0"  # the pinned version, as installed


def test_an_uninstalled_requirement_is_named():
    with pytest.raises(LookupError, match="no-such-dist"):
        gpu_bundle.requirement_closure("no-such-dist", (), set())


def _image_like_venv(tmp_path: Path, have: set[str]) -> Path:
    """A fresh venv whose only packages beyond pip are this interpreter's distributions of the
    image's names and their own requirements (as an installed image holds them), linked in
    through a .pth file: torch, timm, transformers, numba, ..."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    image = tmp_path / "image_site"
    image.mkdir()
    names = set()
    for distribution in metadata.distributions():
        name = gpu_bundle.canonical(distribution.metadata["Name"])
        if name in have and name not in names:
            names |= set(gpu_bundle.requirement_closure(name, (), set()))
    for distribution in metadata.distributions():
        if gpu_bundle.canonical(distribution.metadata["Name"]) not in names:
            continue
        tops = {Path(str(f)).parts[0] for f in distribution.files or () if not str(f).startswith("..")}
        for top in tops:
            source = Path(distribution.locate_file(top))
            if source.exists() and not (image / top).exists() and top != "__pycache__":
                (image / top).symlink_to(source)
    python = venv / "bin" / "python"
    site = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        capture_output=True,
        text=True,
        check=True,
    )
    Path(site.stdout.strip(), "image.pth").write_text(f"{image}\n")
    return python


@pytest.mark.slow
def test_the_bundle_installs_without_an_index_and_the_gpu_check_runs_from_it(tmp_path):
    have = gpu_bundle.read_image_packages()
    bundle = tmp_path / "bundle"
    manifest = gpu_bundle.build(bundle, have)  # pip's download cache keeps a rerun local
    assert manifest["total_mib"] <= 60
    assert json.loads((bundle / "manifest.json").read_text())["wheels"] == manifest["wheels"]
    assert manifest["total_mib"] == pytest.approx(sum(manifest["wheels"].values()) / 2**20, abs=0.01)

    python = _image_like_venv(tmp_path, have)
    probe = "import importlib.util as u; print(u.find_spec('mujoco') is None, u.find_spec('torch') is not None)"
    assert subprocess.run([python, "-c", probe], capture_output=True, text=True, check=True).stdout.split() == [
        "True",
        "True",
    ]

    site = tmp_path / "evla_gpu_site"
    install = [python, "-m", "pip", "install", "-q", "--no-index", "--no-deps", "--target", str(site)]
    subprocess.run([*install, *map(str, sorted(bundle.glob("*.whl")))], check=True)
    env = {
        **os.environ,
        "PYTHONPATH": f"{site}:{ROOT}",
        "MUJOCO_GL": "egl",
        "HF_HUB_OFFLINE": "1",
        "TRANSFORMERS_OFFLINE": "1",
    }
    where = "import lerobot, mujoco, gymnasium; print(lerobot.__file__); print(mujoco.__file__)"
    located = subprocess.run([python, "-c", where], env=env, capture_output=True, text=True, check=True).stdout
    assert all(line.startswith(str(site)) for line in located.split()), located

    out = tmp_path / "gpu_check.json"
    check = [python, str(ROOT / "benchmarks" / "smolvla_gpu_check.py"), "--device", "cpu", "--tiny", "--no-bf16"]
    check += ["--steps", "1", "--warmup", "0", "--batch-size", "2", "--env-steps", "10", "--processes", "1", "2"]
    run = subprocess.run(
        [*check, "--json", str(out)], env=env, capture_output=True, text=True, timeout=600, check=False
    )
    assert run.returncode == 0, run.stderr[-3000:]
    result = json.loads(out.read_text())
    assert result["train"]["steps_per_s"] > 0 and result["train"]["adapter_parameters"] > 0
    assert set(result["small_policies"]) == {"image_only", "adapter_events_stage", "adapter_joint_stage"}
    assert [e["processes"] for e in result["env"]] == [1, 2]
    assert [e["control_steps"] for e in result["env"]] == [10, 20]
