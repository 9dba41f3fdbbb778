"""The child processes of ``evla-bench pipeline`` (recordings and trainings): a small scheduler
that runs them a few at a time, each after the ones it depends on, logging to a file each."""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path


class PipelineError(RuntimeError):
    """A stage cannot run (missing input, a failed child process, a busy checkout)."""


@dataclass
class Child:
    name: str
    argv: list[str]
    log: Path
    env: dict
    on_success: Callable[[float], None]
    after: tuple[str, ...] = ()
    """Names of children that must finish successfully before this one starts."""
    process: subprocess.Popen | None = None
    started: float = 0.0


def run_children(children: list[Child], jobs: int, progress: bool = True, keep_fds: tuple[int, ...] = ()) -> None:
    """Run ``children`` ``jobs`` at a time, in order, each once the children it comes ``after``
    have succeeded; each one's ``on_success(seconds)`` after it exits 0. The children inherit
    ``keep_fds`` (the pipeline's lock, so it stays held while any child runs) and are terminated
    if this function is left by an exception (Ctrl-C, SIGTERM). Raises PipelineError naming the
    failed ones (and the tail of their logs) and those skipped because of them; the others finish."""
    pending, running, failed, succeeded = list(children), [], [], set()
    failed_names: set[str] = set()
    try:
        while pending or running:
            for child in [c for c in pending if failed_names & set(c.after)]:
                pending.remove(child)
                failed_names.add(child.name)
                failed.append(f"{child.name} skipped: {', '.join(sorted(failed_names & set(child.after)))} failed")
            ready = [c for c in pending if set(c.after) <= succeeded]
            while ready and len(running) < jobs:
                child = ready.pop(0)
                pending.remove(child)
                child.log.parent.mkdir(parents=True, exist_ok=True)
                with open(child.log, "ab") as log:
                    log.write(f"\n# {time.strftime('%F %T')} {' '.join(child.argv)}\n".encode())
                    child.process = subprocess.Popen(
                        child.argv, stdout=log, stderr=subprocess.STDOUT, env=child.env, pass_fds=keep_fds
                    )
                child.started = time.perf_counter()
                running.append(child)
                if progress:
                    print(f"evla-bench pipeline: started {child.name} (log {child.log})", flush=True)
            if not running:
                if pending and not any(failed_names & set(c.after) for c in pending):
                    names = [c.name for c in pending]
                    raise PipelineError(f"{names} wait on children that are not in this schedule")
                continue  # what is left waits on a failed child: reported on the next pass
            time.sleep(1.0)
            for child in list(running):
                code = child.process.poll()
                if code is None:
                    continue
                running.remove(child)
                seconds = time.perf_counter() - child.started
                if code == 0:
                    child.on_success(seconds)
                    succeeded.add(child.name)
                    if progress:
                        print(f"evla-bench pipeline: {child.name} finished in {seconds / 60:.1f} min", flush=True)
                else:
                    failed_names.add(child.name)
                    tail = child.log.read_text(errors="replace").splitlines()[-15:]
                    failed.append(f"{child.name} exited with {code}; the end of {child.log}:\n" + "\n".join(tail))
    finally:
        for child in running:  # only when leaving by an exception: stop what still runs
            child.process.terminate()
        for child in running:
            child.process.wait()
    if failed:
        raise PipelineError("\n\n".join(failed))


def child_env(threads: int | None) -> dict:
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    env.setdefault("HF_HUB_OFFLINE", "1")
    if threads:
        env["OMP_NUM_THREADS"] = str(threads)
        env.setdefault("LP_NUM_THREADS", str(threads))
    return env
