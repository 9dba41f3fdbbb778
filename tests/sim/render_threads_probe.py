"""Run one job in the sweep's process pool and print the worker's LP_NUM_THREADS (for a test)."""

import os

from evla_sim.bench.sweeps.sweep import _execute_pool


class _Job:
    key = "probe"


def _probe(job) -> str:
    return os.environ.get("LP_NUM_THREADS", "unset")


def main() -> None:
    rows = []
    _execute_pool([_Job()], rows.append, 2, 0, _probe)
    print(rows[0])
