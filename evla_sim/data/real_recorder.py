"""Teleoperated demonstrations on the real arm (``evla-record --real``), written in exactly the
format of the sim's recordings: the same LeRobot features (APS video, event-frame PNGs, the
``[start, stop)`` raw-event index, state, action, task), the same raw-event side files, the same
``meta/evla_sim/`` metadata and journal, the same crash-safe commit. Sim and real datasets can
therefore be read, trained on and mixed by the same code.

    recorder = RealRecorder("data/real_demos", env, leader, RecordingSettings(max_episode_steps=900))
    recorder.record_episodes(10)

Each episode runs the one rollout loop with the leader arm as the policy
(:class:`evla_sim.real.teleop.LeaderArmPolicy`) on :class:`evla_sim.real.env.RealSo100Env`
for ``settings.max_episode_steps`` steps (or until the camera stream ends). A real scene has no
success detector, so every completed episode is saved; Ctrl-C drops the episode in progress
(and releases the arm). In the journal a real episode has ``"source": "real"``, the arm's port
and the camera; ``recording.json`` has ``"sensor"``: the camera's width, height, colour filter,
exposure and source.
"""

from __future__ import annotations

import json
import time

from evla_sim.data import event_files
from evla_sim.data.metadata import RecordingError
from evla_sim.data.recorder import Recorder
from evla_sim.data.report import RecordingReport, TaskTally, dataset_bytes
from evla_sim.data.settings import RecordingSettings
from evla_sim.data.writer import FrameWriter, scheduling_kept
from evla_sim.rollout import run_episode

REAL_TASK = "real"
"""The ``task`` of real episodes in the journal and the report (the instruction is separate)."""


class RealRecorder(Recorder):
    """Records real-arm episodes into an evla-sim dataset (see the module docstring).

    Args:
        root, settings, repo_id, resume, image_writer_threads: as :class:`Recorder`. The
            settings' ``width``, ``height``, ``bayer`` and ``exposure_s`` must be the camera's.
        env: a :class:`~evla_sim.real.env.RealSo100Env` (not closed here).
        policy: what drives the arm, normally the leader arm's
            :class:`~evla_sim.real.teleop.LeaderArmPolicy`.
    """

    def __init__(
        self,
        root,
        env,
        policy,
        settings: RecordingSettings | None = None,
        repo_id: str = "evla-sim/real-demos",
        resume: bool = False,
        image_writer_threads: int = 2,
    ):
        settings = settings or RecordingSettings()
        cam = env.unwrapped.sensor_config
        mine = (settings.width, settings.height, settings.bayer, round(settings.exposure_s * 1e6))
        theirs = (cam.width, cam.height, cam.bayer, round(cam.exposure_s * 1e6))
        if mine != theirs:
            raise RecordingError(
                f"the recording settings (width, height, bayer, exposure_us) {mine} are not the camera's {theirs}"
            )
        super().__init__(root, settings, repo_id, resume, image_writer_threads, policy_factory=lambda env: policy)
        self._env, self._policy = env, policy
        self._metadata.setdefault("source", REAL_TASK)
        self._note_camera(cam.to_dict())

    def _note_camera(self, sensor: dict) -> None:
        if self._metadata.get("sensor") is None:
            self._metadata["sensor"] = sensor
            self._write_metadata()
        elif self._metadata["sensor"] != sensor:
            raise RecordingError(f"{self.root}: this camera {sensor} is not the dataset's {self._metadata['sensor']}")

    def _note_env_spec(self, task: str) -> None:
        if REAL_TASK not in self._metadata["env_specs"]:
            arm = self._env.unwrapped.arm.config
            self._metadata["env_specs"][REAL_TASK] = {
                "id": "evla_sim.real.env:RealSo100Env",
                "robot_type": "so100_follower",
                "max_relative_target": arm.max_relative_target,
                "max_episode_steps": self.settings.max_episode_steps,
            }
            self._write_metadata()

    def _close_env(self) -> None:
        pass  # the env is the caller's

    def record_episodes(self, episodes: int, progress: bool = True) -> RecordingReport:
        """Record ``episodes`` more episodes (appended after the saved ones)."""
        if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
            raise ValueError(f"episodes must be an integer >= 1; got {episodes!r}")
        start = time.perf_counter()
        tally = TaskTally()
        next_index = len(self._saved_records())
        try:
            for _ in range(episodes):
                t0 = time.perf_counter()
                with scheduling_kept():
                    record = self._real_attempt(next_index)
                tally.seconds += time.perf_counter() - t0
                tally.frames += record["frames"]
                tally.saved += 1
                tally.events += record["events"]
                next_index += 1
                if progress:
                    print(f"evla-record: saved real episode {record['episode_index']} ({record['frames']} frames)")
        finally:
            self._discard_open_episode()
        info = json.loads((self.root / "meta" / "info.json").read_text())
        return RecordingReport(
            root=str(self.root),
            tasks={REAL_TASK: tally},
            skipped_done=0,
            rolled_back=self.rolled_back,
            total_episodes=info["total_episodes"],
            total_frames=info["total_frames"],
            bytes_by_part=dataset_bytes(self.root),
            wall_s=time.perf_counter() - start,
        )

    def _real_attempt(self, episode_index: int) -> dict:
        from evla_sim.real.camera import CameraStreamError

        dataset = self._writable_dataset()
        writer = FrameWriter(dataset)
        end = None
        try:
            outcome = run_episode(
                self._env,
                self._policy,
                observers=[writer],
                event_frame=self.settings.event_frame,
                max_steps=self.settings.max_episode_steps,
            )
            end = outcome.end
        except CameraStreamError as err:  # a replay's end (or a dropped stream): keep what came
            if writer.frames == 0:
                raise
            end = f"camera stream ended: {err}"
        env = self._env.unwrapped
        record = {
            "key": f"real|episode={episode_index}",
            "slot": f"real|episode={episode_index}",
            "attempt": 0,
            "task": REAL_TASK,
            "source": "real",
            "port": env.arm.port,
            "camera": env.sensor_config.source,
            "instruction": env.task,
            "frames": writer.frames,
            "end": end,
            "status": "ok",
            "episode_index": episode_index,
            "events": int(writer.events().size),
            "events_file": str(event_files.episode_events_path(".", episode_index)),
        }
        self._commit(dataset, episode_index, writer.events(), record)
        return record
