"""The package layers (README "Architecture", pyproject's [tool.importlinter]) hold, and the
contract would catch an import against the data flow."""

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LINT = Path(sys.executable).with_name("lint-imports")


def lint(cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(LINT), "--config", str(cwd / "pyproject.toml"), "--no-cache"],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_the_layer_contracts_are_kept():
    out = lint(ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "4 kept, 0 broken" in out.stdout


def test_an_upward_import_breaks_the_contract(tmp_path):
    shutil.copytree(ROOT / "evla_sim", tmp_path / "evla_sim", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    (tmp_path / "evla_sim" / "events" / "upward.py").write_text("from evla_sim.bench.sweeps import sweep  # noqa\n")
    (tmp_path / "evla_sim" / "sim" / "heavy.py").write_text("import torch  # noqa\n")
    out = lint(tmp_path)
    assert out.returncode != 0
    assert "evla_sim.events.upward -> evla_sim.bench.sweeps.sweep" in out.stdout
    assert "evla_sim.sim.heavy -> torch" in out.stdout
