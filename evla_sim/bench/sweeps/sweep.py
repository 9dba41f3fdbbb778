"""The sweep runner behind ``evla-bench run``: task x condition x policy x variant x fixed
configuration x seed, one episode per job, on an in-process, local-process-pool or Ray executor.

Results stream to ``OUT/results.jsonl``, one line per finished episode, flushed and fsynced, so
a killed run loses at most the episodes in flight; ``--resume`` skips every job already in the
file (a torn last line from a kill is discarded and that episode rerun). An episode that raises
(or whose worker dies) is retried ``retries`` times, then recorded with ``status: "failed"`` and
its error: never silently dropped. Physics, rendering and the sensor are seeded per episode, so
the same jobs give the same results on every executor.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path

from evla_sim.bench.sweeps.presets import Condition, Preset, Variant

EXECUTORS = ("inprocess", "pool", "ray")


@dataclass(frozen=True)
class Job:
    """One episode of a sweep. All fields are JSON values (a job crosses process boundaries)."""

    task: str
    condition: Condition
    policy: str
    variant: Variant
    config: int | None
    seed: int
    env_kwargs: dict = field(default_factory=dict)

    @property
    def key(self) -> str:
        """Stable identity of the job in the results file."""
        where = f"config={self.config}" if self.config is not None else "random"
        return f"{self.task}|{self.condition.label}|{self.policy}|{self.variant.label}|{where}|seed={self.seed}"

    @property
    def full_env_kwargs(self) -> dict:
        """The env's kwargs: the sweep's, the condition's light, and the variant's camera fields."""
        kwargs = {**self.env_kwargs, "lux": self.condition.lux, "exposure_s": self.condition.exposure_s}
        if self.variant.sensor:
            kwargs["sensor_overrides"] = self.variant.sensor_overrides(self.env_kwargs.get("sensor_overrides"))
        return kwargs

    def to_dict(self) -> dict:
        """The job as JSON values, its variant as :meth:`~evla_sim.bench.sweeps.presets.Variant.to_dict`
        gives it (the records of sweeps run before variants had a ``sensor`` are the same)."""
        return {**dataclasses.asdict(self), "variant": self.variant.to_dict()}


def plan_jobs(
    preset: Preset,
    policies: Iterable[str],
    tasks: Iterable[str] | None = None,
    configs: Iterable[int] | None = None,
    seeds: Iterable[int] = (0,),
    random_spawns: int = 0,
    env_kwargs: dict | None = None,
) -> list[Job]:
    """Every job of a sweep, in table order. ``configs=None`` means all 10 fixed configurations;
    ``random_spawns=N`` adds N random spawns (seeds 0..N-1) per cell instead."""
    jobs = []
    for task in tasks or preset.tasks:
        for policy in policies:
            for variant in preset.variants:
                for condition in preset.conditions:
                    if random_spawns:
                        places = [(None, s) for s in range(random_spawns)]
                    else:
                        places = [(c, s) for c in (range(10) if configs is None else configs) for s in seeds]
                    for config, seed in places:
                        jobs.append(
                            Job(
                                task,
                                condition,
                                policy,
                                variant,
                                None if config is None else int(config),
                                int(seed),
                                dict(env_kwargs or {}),
                            )
                        )
    keys = [j.key for j in jobs]
    if len(set(keys)) != len(keys):
        raise ValueError("the sweep plans the same episode twice (repeated configs or seeds?)")
    return jobs


def execution_order(jobs: list[Job]) -> list[Job]:
    """The order a sweep runs ``jobs`` in: round r holds the r-th episode of every cell (task x
    policy x variant x condition), in table order, so a sweep stopped part-way has every cell at
    nearly the same count (the same configurations and seeds) instead of some cells complete and
    others empty. Results files and tables keep the table order of :func:`plan_jobs`."""
    seen: dict[tuple, int] = {}
    rounds = []
    for job in jobs:
        cell = (job.task, job.policy, job.variant.label, job.condition.label)
        rounds.append(seen.get(cell, 0))
        seen[cell] = rounds[-1] + 1
    order = sorted(range(len(jobs)), key=lambda i: rounds[i])  # stable: table order within a round
    return [jobs[i] for i in order]


def rerun_path(rerun_dir: str | Path, job: Job) -> Path:
    """Where ``--rerun DIR`` saves a job's recording: one .rrd per episode, named by its key."""
    name = "".join(c if c.isalnum() or c in "-_=." else "_" for c in job.key)
    return Path(rerun_dir) / f"{name}.rrd"


POLICY_THREADS = 1
"""torch intra-op threads of every episode's policy, whatever the number of workers or cores.
torch's CPU kernels may sum in a thread-count-dependent order, and the closed loop amplifies the
last-bit difference: the CNN adapter's Pick-Place episode (configuration 0, 75 lux) ends in
another arm pose under 2 threads than under 1 (1.3e-3 rad), where image only's is identical; with
``OMP_NUM_THREADS = cpus // workers`` a sweep's adapter episodes depended on ``--workers``."""


def run_job(job: Job, rerun_dir: str | None = None, rerun_failed_only: bool = False) -> dict:
    """Run one episode (:func:`evla_sim.rollout.run_episode`), its policy on
    :data:`POLICY_THREADS` torch threads; returns its results row: the env's partial credit,
    stages and counters, and the event frame the policy read.

    With ``rerun_dir`` the episode is logged to ``rerun_dir/<key>.rrd`` (see
    :mod:`evla_sim.viz`); with ``rerun_failed_only`` the file is kept only if the episode did not
    succeed.
    """
    import gymnasium as gym

    import evla_sim  # noqa: F401  (registers the ids in fresh workers)
    from evla_sim.policies import load_recipe, make_policy
    from evla_sim.robot import CONTROL_HZ
    from evla_sim.rollout import run_episode

    start = time.perf_counter()
    recipe = load_recipe(job.policy)
    env = gym.make(job.task, **job.full_env_kwargs)
    log = None
    try:
        policy = make_policy(recipe, env, job.variant.event_frame)
        if "torch" in sys.modules:  # a learned policy: its results must not depend on the worker count
            sys.modules["torch"].set_num_threads(POLICY_THREADS)
        options = {} if job.config is None else {"config": job.config}
        observers = []
        if rerun_dir is not None:
            from evla_sim.viz import RolloutLogger

            log = RolloutLogger.to_file(
                rerun_path(rerun_dir, job), env, spec=job.to_dict(), event_frame=policy.event_frame
            )
            observers.append(log)
        shown = None if log is None else log.event_frame  # the logger shows the policy's frame, or the default
        outcome = run_episode(env, policy, seed=job.seed, options=options, observers=observers, event_frame=shown)
        recording = None
        if log is not None:
            log.close()
            log = None
            recording = str(rerun_path(rerun_dir, job))
            if rerun_failed_only and outcome.is_success:
                Path(recording).unlink()
                recording = None
        return {
            "key": job.key,
            "status": "ok",
            "job": job.to_dict(),
            "env_id": job.task,
            "env_kwargs": job.full_env_kwargs,
            "seed": job.seed,
            "options": options,
            "recipe_sha256": recipe.sha256,
            "event_frame": None if outcome.event_frame is None else outcome.event_frame.to_dict(),
            "score": outcome.score,
            "is_success": outcome.is_success,
            "stages": outcome.stages,
            "steps": outcome.steps,
            "sim_time_s": outcome.steps / CONTROL_HZ,
            "events": outcome.events,
            "episode": env.unwrapped.episode,
            "wall_s": time.perf_counter() - start,
            "worker_pid": os.getpid(),
            "rerun_recording": recording,
        }
    finally:
        if log is not None:
            log.close()
        env.close()


def _failure(job: Job, error: BaseException | str, attempts: int) -> dict:
    text = error if isinstance(error, str) else "".join(traceback.format_exception_only(type(error), error)).strip()
    return {
        "key": job.key,
        "status": "failed",
        "job": job.to_dict(),
        "env_id": job.task,
        "env_kwargs": job.full_env_kwargs,
        "error": text,
        "attempts": attempts,
    }


def execute(
    jobs: list[Job],
    executor: str,
    on_result: Callable[[dict], None],
    workers: int | None = None,
    address: str | None = None,
    retries: int = 1,
    runner: Callable[[Job], dict] = run_job,
) -> None:
    """Run ``jobs`` on ``executor``, calling ``on_result(record)`` in the driver as each ends."""
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; available: {', '.join(EXECUTORS)}")
    if retries < 0:
        raise ValueError(f"retries must be >= 0; got {retries!r}")
    if executor == "inprocess":
        for job in jobs:
            for attempt in range(1, retries + 2):
                try:
                    on_result(runner(job))
                    break
                except Exception as err:  # noqa: BLE001  (recorded, never dropped)
                    if attempt == retries + 1:
                        on_result(_failure(job, err, attempt))
    elif executor == "pool":
        _execute_pool(jobs, on_result, workers or os.cpu_count() or 1, retries, runner)
    else:
        _execute_ray(jobs, on_result, workers, address, retries, runner)


def init_worker(workers: int) -> None:
    """Set up one of ``workers`` episode processes sharing this machine's CPUs, before its first
    render or torch import: llvmpipe threads (:func:`evla_sim.sim.render_threads.default_render_threads`)
    and, unless the user set it, ``OMP_NUM_THREADS`` = ``max(1, cpus // workers)``, the
    intra-op threads torch starts with (https://pytorch.org/docs/stable/notes/cpu_threading_torchscript_inference.html),
    so that W workers do not run W x C threads on C cores (the policy itself then runs on
    :data:`POLICY_THREADS`)."""
    from evla_sim.sim.render_threads import default_render_threads

    default_render_threads(workers)
    os.environ.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // workers)))
    _exit_with_parent()


_watching_parent = False
PARENT_POLL_S = 1.0
"""How often a pool worker checks that the sweep that started it is still alive (s)."""


def _exit_with_parent() -> None:
    """End this worker process when its parent (the sweep) is gone: a daemon thread polls the
    parent's pid every :data:`PARENT_POLL_S` seconds. Without it, killing ``evla-bench run``
    leaves its spawn-pool workers running their episodes to the end, orphaned."""
    import threading

    global _watching_parent
    if _watching_parent:  # once per process (Ray reuses its workers for many tasks)
        return
    _watching_parent = True
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="evla-exit-with-parent", daemon=True).start()


def _execute_pool(jobs, on_result, workers, retries, runner) -> None:
    """A spawn-context process pool. When a worker dies the pool breaks and every job in flight
    fails with it: each of those is charged one attempt (the culprit cannot be told apart), the
    pool is rebuilt, and the jobs not yet finished run again."""
    import multiprocessing

    attempts = {job.key: 0 for job in jobs}
    queue = list(jobs)
    while queue:
        pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=init_worker,  # llvmpipe and torch threads per worker
            initargs=(workers,),
        )
        futures = {pool.submit(runner, job): job for job in queue}
        queue = []
        handled: set = set()
        broken = False
        try:
            pending = set(futures)
            while pending and not broken:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    job = futures[future]
                    handled.add(future)
                    try:
                        on_result(future.result())
                        continue
                    except BrokenProcessPool as err:
                        broken = True
                        error = f"worker process died: {err}"
                    except Exception as err:  # noqa: BLE001
                        error = err
                    attempts[job.key] += 1
                    if attempts[job.key] > retries:
                        on_result(_failure(job, error, attempts[job.key]))
                    else:
                        queue.append(job)
        finally:
            if broken:  # every unhandled job goes round again (it may have been the one running)
                for future, job in futures.items():
                    if future not in handled:
                        handled.add(future)
                        if future.done() and future.exception() is None:
                            on_result(future.result())
                        else:
                            queue.append(job)
            pool.shutdown(wait=not broken, cancel_futures=True)


def _call(runner: Callable[[Job], dict], job: Job) -> dict:
    """A plain function for Ray to wrap (``runner`` may be a ``functools.partial``). Ray runs one
    task per CPU, so each worker process rasterises in its rendering thread unless the user set
    ``LP_NUM_THREADS`` (see :mod:`evla_sim.sim.render_threads`), with one torch thread
    (:func:`init_worker`)."""
    init_worker(os.cpu_count() or 1)
    return runner(job)


def _execute_ray(jobs, on_result, workers, address, retries, runner) -> None:
    try:
        import ray
    except ImportError as err:
        raise ValueError("the ray executor needs the 'ray' extra: pip install 'evla-sim[ray]'") from err
    started_here = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
        else:
            ray.init(
                num_cpus=workers or os.cpu_count(),
                ignore_reinit_error=True,
                log_to_driver=False,
                include_dashboard=False,
            )
        started_here = True
    try:
        # Ray retries a crashed worker (max_retries) and an exception (retry_exceptions) itself
        remote = ray.remote(max_retries=retries, retry_exceptions=True)(_call)
        refs = {remote.remote(runner, job): job for job in jobs}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                job = refs[ref]
                try:
                    on_result(ray.get(ref))
                except Exception as err:  # noqa: BLE001  (RayTaskError, WorkerCrashedError)
                    on_result(_failure(job, err, retries + 1))
    finally:
        if started_here:
            ray.shutdown()
