"""The default number of llvmpipe rasteriser threads per env process."""

import os
import subprocess
import sys

import pytest

from evla_sim.sim.render_threads import VARIABLE, default_render_threads, llvmpipe_threads


@pytest.mark.parametrize(
    ("workers", "cpus", "threads"),
    [(1, 2, 2), (2, 2, 0), (1, 1, 0), (3, 2, 0), (2, 16, 8), (4, 16, 4), (16, 16, 0)],
)
def test_threads_per_worker_share_the_cpus(workers, cpus, threads):
    assert llvmpipe_threads(workers, cpus) == threads


@pytest.mark.parametrize("workers", [0, -1, 1.5, True, "2"])
def test_bad_worker_counts_are_refused_by_name(workers):
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        llvmpipe_threads(workers)


def test_a_users_setting_wins(monkeypatch):
    monkeypatch.setenv(VARIABLE, "3")
    default_render_threads(2)
    assert os.environ[VARIABLE] == "3"
    monkeypatch.delenv(VARIABLE)
    default_render_threads(os.cpu_count() or 1)
    assert os.environ[VARIABLE] == "0"


def test_pool_workers_get_the_default_before_they_render():
    """The sweep's spawn pool sets the variable in each worker's initialiser."""
    env = {k: v for k, v in os.environ.items() if k != VARIABLE}
    out = subprocess.run(
        [sys.executable, "-c", "from tests.sim.render_threads_probe import main; main()"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))),
    )
    assert out.stdout.strip() == str(llvmpipe_threads(2))


def test_sweep_workers_share_the_cores_with_torch(monkeypatch):
    """The sweep's worker initialiser gives torch cpus // workers threads (at least 1) unless
    the user set OMP_NUM_THREADS."""
    from evla_sim.bench.sweeps.sweep import init_worker

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.delenv(VARIABLE, raising=False)
    init_worker(os.cpu_count() or 1)
    assert os.environ["OMP_NUM_THREADS"] == "1" and os.environ[VARIABLE] == "0"
    monkeypatch.delenv("OMP_NUM_THREADS")
    init_worker(1)
    assert os.environ["OMP_NUM_THREADS"] == str(os.cpu_count() or 1)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    init_worker(1)
    assert os.environ["OMP_NUM_THREADS"] == "3"
