"""Record demonstrations into a LeRobot dataset (v3.0), crash-safe and resumable.

    from evla_sim.data import Recorder, RecordingSettings, paper_mix

    recorder = Recorder("data/evla_pick_place", settings=RecordingSettings(), resume=False)
    report = recorder.record(paper_mix(["EVLA/PickPlace-v0"], episodes_per_lux=4, recovery_episodes=2))

Each slot of the plan (:mod:`evla_sim.data.plan`) runs a policy (by default the task's scripted
expert; any :class:`~evla_sim.rollout.Policy` through ``policy_factory``) through the full env
(rendering, DAVIS346) from a seed derived from the slot, in the one rollout loop
(:func:`evla_sim.rollout.run_episode`); an episode is saved only when the env reports success.
A failed attempt is discarded, logged in the journal and retried with the next seed, up to
``max_attempts`` per slot.

Frames (:class:`~evla_sim.data.writer.FrameWriter`): frame ``i`` is the observation the policy
acted on at control step ``i`` and the action it took (LeRobot's convention); the episode ends
at the step that reached success. The event frame is the settings'
:class:`~evla_sim.events.EventFrameSpec` built by the rollout, exactly what a policy with that
spec receives online (default: the paper's count frame of the newest 2000 events, Eq. 3,
demosaicked for the colour sensor).

On disk, under ``root``: the LeRobot dataset (``meta/``, ``data/``, ``videos/``), the raw events
(``events/``, see :mod:`evla_sim.data.event_files`) and evla-sim's metadata in
``meta/evla_sim/``: ``recording.json`` (settings, the event-frame spec, the env spec of every
task, the sensor configuration the envs used) and ``episodes.jsonl`` (one line per attempt:
slot, seed, env kwargs and reset options, initial object poses, outcome, and for saved episodes
the episode index, frames and events).

Crash safety: each saved episode is finalized (LeRobot's writers closed) and then committed in
the journal; :class:`~evla_sim.data.commit.EpisodeCommit` rolls back a save that a kill
interrupted. A killed recording loses at most the episode in progress, and ``resume=True``
continues it (done slots are skipped, new slots appended).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from collections.abc import Callable
from pathlib import Path

from evla_sim.data import event_files
from evla_sim.data.commit import STAGING_DIR, STATE_DIR, EpisodeCommit
from evla_sim.data.dagger import DaggerRollout
from evla_sim.data.dart import ActionNoise, noise_description
from evla_sim.data.features import (
    FPS,
    ROBOT_TYPE,
    dataset_features,
)
from evla_sim.data.metadata import (
    RecordingError,
    check_new_root,
    load_for_resume,
    metadata_path,
    recording_metadata,
)
from evla_sim.data.plan import EpisodeSlot
from evla_sim.data.report import RecordingReport, TaskTally, dataset_bytes
from evla_sim.data.settings import RecordingSettings
from evla_sim.data.writer import FrameWriter, drop_episode, import_lerobot_dataset, scheduling_kept, video_backend
from evla_sim.records import ResultsFile, write_atomic
from evla_sim.rollout import run_episode

GRACE_STEPS_AFTER_EXPERT_DONE = 45
"""Control steps (1.5 s) the env may still take to report success after the policy is done
(the scripted expert went home)."""
END_REASONS = {
    "time limit": "time limit",
    "policy done": "the policy finished without success",
    "terminated": "the env terminated without success",
}


class Recorder:
    """Writes demonstrations into the dataset at ``root`` (see the module docstring).

    Args:
        root: the dataset folder. It must not exist (or be empty), unless ``resume``.
        settings: :class:`RecordingSettings`; on resume they must equal the stored ones.
        repo_id: the LeRobot repo id stored in the dataset (``user/name``); on resume the
            dataset's own repo id is kept.
        resume: append to the evla-sim dataset at ``root``.
        image_writer_threads: threads that write the frames' PNGs while the env steps
            (LeRobot's asynchronous image writer; 0 writes them in the recording thread).
        policy_factory: ``env -> Policy`` for each env the recorder makes (default: the task's
            scripted expert of ``settings.expert``, :func:`evla_sim.experts.for_env`).

    Raises:
        RecordingError: ``root`` is a file, a non-empty folder that is not a dataset, holds a
            dataset while ``resume`` is False, holds none while ``resume`` is True, cannot be
            created, or was recorded with other settings.
    """

    def __init__(
        self,
        root: str | Path,
        settings: RecordingSettings | None = None,
        repo_id: str = "evla-sim/demos",
        resume: bool = False,
        image_writer_threads: int = 2,
        policy_factory: Callable | None = None,
    ):
        if (
            isinstance(image_writer_threads, bool)
            or not isinstance(image_writer_threads, int)
            or image_writer_threads < 0
        ):
            raise ValueError(f"image_writer_threads must be an integer >= 0; got {image_writer_threads!r}")
        self.image_writer_threads = image_writer_threads
        self.root = Path(root).expanduser()
        self.settings = settings or RecordingSettings()
        self.repo_id = repo_id
        self.state_dir = self.root / STATE_DIR
        self.journal = ResultsFile(self.state_dir / "episodes.jsonl")
        self.commit = EpisodeCommit(self.root)
        self._dataset = None
        if policy_factory is None:
            from evla_sim.experts import for_env

            def policy_factory(env):
                expert = for_env(env, kind=self.settings.expert)
                if self.settings.dagger_policy is None:
                    return expert
                from evla_sim.policies.recipes import load_recipe, make_policy

                recipe = load_recipe(self.settings.dagger_policy)
                identity = {"name": recipe.name, "path": recipe.path, "sha256": recipe.sha256}
                return DaggerRollout(make_policy(recipe, env), expert, self.settings.dagger_beta, identity)

        self.policy_factory = policy_factory
        self._env = None
        self._env_key = None
        self._policy = None
        self.rolled_back: int | None = None
        if resume:
            self._open_existing()
        else:
            check_new_root(self.root)
            self._create()

    # --- opening ---------------------------------------------------------------------------
    def _create(self) -> None:
        LeRobotDataset = import_lerobot_dataset()
        s = self.settings
        self._dataset = LeRobotDataset.create(
            self.repo_id,
            FPS,
            dataset_features(s.width, s.height),
            root=self.root,
            robot_type=ROBOT_TYPE,
            use_videos=True,
            image_writer_threads=self.image_writer_threads,
            video_backend=video_backend(),
        )
        self.state_dir.mkdir(parents=True, exist_ok=True)
        self._metadata = recording_metadata(self.settings, self.repo_id)
        self._write_metadata()

    def _write_metadata(self) -> None:
        write_atomic(metadata_path(self.root), json.dumps(self._metadata, indent=1).encode())

    def _open_existing(self) -> None:
        stored = load_for_resume(self.root, self.settings)
        self.repo_id = stored["repo_id"]
        self._metadata = stored
        committed = {r["episode_index"] for r in self._saved_records()}
        self.rolled_back = self.commit.recover(committed)
        info = json.loads((self.root / "meta" / "info.json").read_text())
        if info["total_episodes"] != len(committed):
            raise RecordingError(
                f"{self.root}: LeRobot's meta/info.json counts {info['total_episodes']} episodes but the evla-sim "
                f"journal {self.journal.path} has {len(committed)}; the dataset was changed by another tool"
            )

    def _saved_records(self) -> list[dict]:
        return [r for r in self.journal.load(repair=True).values() if r["status"] == "ok"]

    # --- recording -------------------------------------------------------------------------
    def record(self, slots: list[EpisodeSlot], progress: bool = True) -> RecordingReport:
        """Record every slot not already in the dataset; see the module docstring."""
        from tqdm.auto import tqdm

        keys = [s.key for s in slots]
        if len(set(keys)) != len(keys):
            twice = sorted({k for k in keys if keys.count(k) > 1})
            raise ValueError(f"the plan lists the same slot more than once: {twice[:3]}")
        start = time.perf_counter()
        records = self.journal.load(repair=True)
        done = {r["slot"] for r in records.values() if r["status"] == "ok"}
        todo = [s for s in slots if s.key not in done]
        tallies = {s.task: TaskTally() for s in slots}
        next_index = sum(1 for r in records.values() if r["status"] == "ok")
        bar = tqdm(total=len(todo), desc="evla-record", unit="ep", disable=not progress, dynamic_ncols=True)
        try:
            for slot in todo:
                tally = tallies[slot.task]
                for attempt in range(self.settings.max_attempts):
                    key = f"{slot.key}|attempt={attempt}"
                    if key in records:  # a failed attempt before the resume: its seed is spent
                        continue
                    t0 = time.perf_counter()
                    with scheduling_kept():  # the AV1 encoder would leave this thread real-time
                        record = self._attempt(slot, attempt, next_index)
                    tally.seconds += time.perf_counter() - t0
                    tally.frames += record["frames"]
                    if record["status"] == "ok":
                        tally.saved += 1
                        tally.events += record["events"]
                        next_index += 1
                        break
                    tally.failed_attempts += 1
                else:
                    tally.given_up_slots += 1
                bar.update(1)
                frames = sum(t.frames for t in tallies.values())
                secs = sum(t.seconds for t in tallies.values())
                bar.set_postfix(
                    saved=sum(t.saved for t in tallies.values()),
                    failed=sum(t.failed_attempts for t in tallies.values()),
                    fps=f"{frames / secs:.1f}" if secs else "-",
                )
        finally:
            bar.close()
            self._discard_open_episode()
            self._close_env()
        info = json.loads((self.root / "meta" / "info.json").read_text())
        return RecordingReport(
            root=str(self.root),
            tasks=tallies,
            skipped_done=len(slots) - len(todo),
            rolled_back=self.rolled_back,
            total_episodes=info["total_episodes"],
            total_frames=info["total_frames"],
            bytes_by_part=dataset_bytes(self.root),
            wall_s=time.perf_counter() - start,
        )

    def _attempt(self, slot: EpisodeSlot, attempt: int, episode_index: int) -> dict:
        env = self._env_for(slot)
        seed = slot.seed(attempt, self.settings.base_seed)
        options = {"random_arm_pose": slot.arm_pose == "random"}
        dataset = self._writable_dataset()
        rollout = self._rollout(env, dataset, seed, options)
        record = {
            "key": f"{slot.key}|attempt={attempt}",
            "slot": slot.key,
            "attempt": attempt,
            "task": slot.task,
            "lux": slot.lux,
            "arm_pose": slot.arm_pose,
            "kind": slot.kind,
            "seed": seed,
            "reset_options": options,
            "env_kwargs": self.settings.env_kwargs_for(slot),
            "episode": env.unwrapped.episode,
            "instruction": env.unwrapped.task,
            "frames": rollout["frames"],
            "made_by": self._made_by(),
            "score": rollout["score"],
            "stages": rollout["stages"],
        }
        if isinstance(self._policy, DaggerRollout):  # a learner's failures are kept: DAgger's data
            record.update(
                success=rollout["success"],
                learner_steps=self._policy.learner_steps,
                oracle_steps=self._policy.oracle_steps,
            )
        elif not rollout["success"]:
            drop_episode(dataset)
            self.journal.append({**record, "status": "failed", "reason": rollout["reason"]})
            return {**record, "status": "failed"}
        record.update(
            status="ok",
            episode_index=episode_index,
            events=int(rollout["events"].size),
            events_file=str(event_files.episode_events_path(".", episode_index)),
        )
        self._commit(dataset, episode_index, rollout["events"], record)
        return record

    def _made_by(self) -> dict:
        """How an episode was made, for the journal: the policy, and the noise injected into
        what the env executed (DART; the stored actions are the policy's own)."""
        made = {"policy": getattr(self._policy, "name", type(self._policy).__name__)}
        if isinstance(self._policy, DaggerRollout):
            made.update(self._policy.made_by())
        if self.settings.action_noise_deg:
            noise = noise_description(self.settings.action_noise_deg, self.settings.action_noise_correlation_s)
            made["executed"] = made.get("executed", "policy action") + noise
        return made

    def _rollout(self, env, dataset, seed: int, options: dict) -> dict:
        """One episode through :func:`evla_sim.rollout.run_episode`, its frames added to ``dataset``."""
        writer = FrameWriter(dataset)
        noise = self.settings.action_noise_deg
        execute = ActionNoise.for_episode(noise, seed, self.settings.action_noise_correlation_s) if noise else None
        if isinstance(self._policy, DaggerRollout):
            self._policy.start_episode(seed)
            acted, noisy = self._policy.execute, execute
            execute = acted if noisy is None else (lambda label: noisy(acted(label)))
        outcome = run_episode(
            env,
            self._policy,
            seed=seed,
            options=options,
            observers=[writer],
            event_frame=self.settings.event_frame,
            done_grace_steps=GRACE_STEPS_AFTER_EXPERT_DONE,
            execute=execute,
        )
        return {
            "success": outcome.is_success,
            "score": outcome.score,
            "stages": outcome.stages,
            "frames": writer.frames,
            "reason": None if outcome.is_success else END_REASONS[outcome.end],
            "events": writer.events(),
        }

    def _commit(self, dataset, episode_index: int, events, record: dict) -> None:
        self.commit.begin(episode_index)
        try:
            event_files.write_episode_events(self.root, episode_index, events)
            dataset.save_episode()
            dataset.finalize()  # closes LeRobot's parquet writers: the files are complete on disk
            self._dataset = None
            self._note_env_spec(record["task"])
            self.journal.append(record)  # the commit point
        except BaseException:
            self._dataset = None
            self.commit.recover(committed=set())
            raise
        self.commit.done()

    def _writable_dataset(self):
        if self._dataset is None:
            self._dataset = import_lerobot_dataset().resume(
                self.repo_id,
                root=self.root,
                image_writer_threads=self.image_writer_threads,
                video_backend=video_backend(),
            )
        return self._dataset

    def _discard_open_episode(self) -> None:
        """Drop a half-recorded episode (an interrupt during a rollout) and its staged frames,
        and close the dataset's writer."""
        if self._dataset is not None:
            if self._dataset.has_pending_frames():
                drop_episode(self._dataset)
            self._dataset.finalize()  # nothing unsaved is left; stops the image-writer threads
            self._dataset = None
        shutil.rmtree(self.root / STAGING_DIR, ignore_errors=True)

    # --- envs ------------------------------------------------------------------------------
    def _env_for(self, slot: EpisodeSlot):
        """The env of a slot's settings (reused while they stay the same) and its policy."""
        import gymnasium as gym

        import evla_sim  # noqa: F401  (registers EVLA/*)

        kwargs = self.settings.env_kwargs_for(slot)
        key = (slot.task, json.dumps(kwargs, sort_keys=True))
        if key != self._env_key:
            self._close_env()
            limit = (
                {}
                if self.settings.max_episode_steps is None
                else {"max_episode_steps": self.settings.max_episode_steps}
            )
            self._env = gym.make(slot.task, **limit, **kwargs)
            self._env_key = key
            self._policy = self.policy_factory(self._env)
            self._note_sensor(self._env.unwrapped.sensor_config)
        return self._env

    def _note_sensor(self, config) -> None:
        """Store the sensor configuration the env actually uses (noise switches included); every
        env of one dataset must use the same one (lux is not part of it)."""
        sensor = json.loads(json.dumps(dataclasses.asdict(config)))
        if self._metadata.get("sensor") is None:
            self._metadata["sensor"] = sensor
            self._write_metadata()
        elif self._metadata["sensor"] != sensor:
            raise RecordingError(
                f"{self.root}: this env's sensor configuration differs from the dataset's "
                f"({self._metadata['sensor']} vs {sensor})"
            )

    def _close_env(self) -> None:
        if self._env is not None:
            self._env.close()
        self._env, self._env_key, self._policy = None, None, None

    def _note_env_spec(self, task: str) -> None:
        """Keep each task's env spec (id, entry point, time limit; per-episode kwargs are in the
        journal) in ``recording.json``."""
        if task in self._metadata["env_specs"]:
            return
        spec = json.loads(self._env.spec.to_json())
        spec["kwargs"] = {k: v for k, v in spec["kwargs"].items() if k != "lux"}
        self._metadata["env_specs"][task] = spec
        self._write_metadata()
